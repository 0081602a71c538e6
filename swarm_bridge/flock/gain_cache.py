"""A disk cache of LQR gains, so that a process that builds a flock law need not import
python-control when the same gain was computed before.

Importing python-control (it loads scipy.signal) costs about 2 CPU-s per process on the
project's 2-core machine, more than the rest of a short simulation, and it is paid by
every process that builds a law: the simulator, each SITL worker, each standalone agent.
The gain itself is a few microseconds of Riccati algebra. So the gain python-control
computed is stored under a key made of everything it depends on (the exact bytes of A, B,
Q and R, and python-control's version), and read back instead of recomputed.

The cache lives in ``$SWARM_BRIDGE_CACHE``, else ``$XDG_CACHE_HOME/swarm-bridge``, else
``~/.cache/swarm-bridge``, one ``lqr-<key>.npy`` file per gain. It is best effort: an
unreadable, malformed or non-finite entry is ignored (and overwritten), and a cache that
cannot be written only costs the recomputation next time.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import logging
import os
import tempfile
from pathlib import Path

import numpy as np

log = logging.getLogger("swarm_bridge.flock")


def cache_dir() -> Path:
    """The directory of the cache (not created here)."""
    explicit = os.environ.get("SWARM_BRIDGE_CACHE")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "swarm-bridge"


def gain_key(*arrays: np.ndarray) -> str:
    """A key for the gain of ``arrays`` (A, B, Q, R): their shapes and float64 bytes, and
    the installed python-control's version."""
    digest = hashlib.sha256(importlib.metadata.version("control").encode())
    for array in arrays:
        data = np.ascontiguousarray(array, dtype=np.float64)
        digest.update(repr(data.shape).encode())
        digest.update(data.tobytes())
    return digest.hexdigest()[:32]


def read_gain(key: str, shape: tuple[int, int]) -> np.ndarray | None:
    """The cached gain of ``key`` if there is a readable, finite one of ``shape``."""
    path = cache_dir() / f"lqr-{key}.npy"
    try:
        gain = np.load(path, allow_pickle=False)
    except (OSError, ValueError):
        return None
    if gain.shape != shape or gain.dtype != np.float64 or not np.all(np.isfinite(gain)):
        log.debug("ignoring malformed LQR cache entry %s", path)
        return None
    return gain


def write_gain(key: str, gain: np.ndarray) -> None:
    """Store ``gain`` under ``key`` (atomically: a reader sees the old entry or the new)."""
    directory = cache_dir()
    try:
        directory.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=directory, suffix=".tmp")
    except OSError as exc:
        log.debug("LQR cache not written (%s)", exc)
        return
    try:
        with os.fdopen(fd, "wb") as out:
            np.save(out, np.asarray(gain, dtype=np.float64), allow_pickle=False)
        os.replace(tmp, directory / f"lqr-{key}.npy")
    except OSError as exc:
        log.debug("LQR cache not written (%s)", exc)
        Path(tmp).unlink(missing_ok=True)
