"""Rerun's own tools for the tests: its CLI with usage analytics off, a local receiver.

Every Rerun process here runs with ``CI`` set (rerun-sdk 0.41's ``re_analytics`` then
disables itself: "Analytics disabled on CI") and with private ``XDG_CONFIG_HOME`` /
``XDG_DATA_HOME``, so nothing is recorded in the user's settings and nothing reaches the
network; the receiver binds 127.0.0.1 only.
"""

from __future__ import annotations

import collections
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

CHUNK = re.compile(r"^Chunk\(\S+\) with (\d+) rows .* - (/\S+) - data columns")
FLOCK_ENTITIES = ("/swarm/agents", "/swarm/velocity", "/swarm/links", "/metrics/components",
                  "/metrics/min_separation", "/metrics/spacing", "/metrics/velocity_mismatch")
"""The per-sample entities of :class:`swarm_bridge.rerun_log.FlockLog`."""


def rerun_exe() -> str:
    exe = shutil.which("rerun", path=str(Path(sys.executable).parent))
    assert exe is not None, "rerun-sdk installs the rerun CLI"
    return exe


def rerun_env(home: Path) -> dict[str, str]:
    """This environment for a Rerun process: analytics off, settings under ``home``."""
    env = dict(os.environ)
    env.pop("FORCE_RERUN_ANALYTICS", None)
    env.update(CI="1", XDG_CONFIG_HOME=str(home / "config"), XDG_DATA_HOME=str(home / "data"))
    return env


def rerun_runner(home: Path) -> Callable[..., str]:
    """A function running ``rerun ARGS`` (analytics off) that returns its stdout."""
    exe, env = rerun_exe(), rerun_env(home)

    def run(*args: str) -> str:
        done = subprocess.run([exe, *args], capture_output=True, text=True, timeout=120,
                              env=env, check=False)
        assert done.returncode == 0, done.stderr
        return done.stdout

    return run


def entity_rows(run: Callable[..., str], recording: Path,
                verify: bool = True) -> collections.Counter[str]:
    """Rows per entity path of a recording, from ``rerun rrd print``; ``rrd verify`` first
    unless ``verify`` is false (a :func:`receiver`'s copy: the proxy stopped by SIGINT
    may end it without the footer that ``verify`` wants)."""
    if verify:
        run("rrd", "verify", str(recording))
    rows: collections.Counter[str] = collections.Counter()
    for line in run("rrd", "print", str(recording)).splitlines():
        match = CHUNK.match(line)
        if match:
            rows[match[2]] += int(match[1])
    return rows


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@contextmanager
def receiver(home: Path, saved: Path) -> Iterator[str]:
    """A viewer-less Rerun gRPC proxy on 127.0.0.1 that saves what it receives to ``saved``;
    yields its address ``127.0.0.1:PORT``. Stopped (SIGINT, as its log says) on exit.

    The ``rerun`` on the PATH is rerun-sdk's Python wrapper, which runs the real binary as
    its child: the receiver gets a process group of its own, and the signals go to the
    group, so that the binary gets them too and nothing is left running."""
    port = free_tcp_port()
    proc = subprocess.Popen([rerun_exe(), "--serve-grpc", "--bind", "127.0.0.1", "--port",
                             str(port), "--save", str(saved)], env=rerun_env(home),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 60.0
        while True:
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                    break
            except OSError:
                assert time.monotonic() < deadline, "the Rerun receiver did not listen"
                time.sleep(0.2)
        yield f"127.0.0.1:{port}"
        time.sleep(1.0)  # the last chunks in flight
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
