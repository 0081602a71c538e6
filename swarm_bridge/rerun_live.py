"""Live Rerun views of a flying swarm (``sitl`` and ``monitor``): where the stream goes.

The options (:func:`add_rerun_options`), any combination of them:

- ``--rerun``: spawn a Rerun viewer on this machine and stream to it. The viewer is the
  ``rerun`` executable of rerun-sdk, started detached (it stays open after the run, to
  scrub back in time) on a free port of 127.0.0.1 (``--bind 127.0.0.1``: not reachable
  from the network) with the environment variable ``CI`` set, which rerun-sdk 0.41's
  ``re_analytics`` reads as "Analytics disabled on CI" (seen in its trace log; the SDK
  has no other switch, and ``rerun analytics disable`` would change the user's own
  settings). The Python SDK itself sends no analytics (no ``re_analytics`` at all in its
  trace log while saving or streaming). Without a display (Linux: ``DISPLAY`` and
  ``WAYLAND_DISPLAY`` unset) it is refused at once.
- ``--rerun-connect ADDR``: stream to a viewer (or ``rerun --serve-grpc`` proxy) already
  running, ``HOST:PORT`` or a ``rerun+http://HOST:PORT/proxy`` URL. A TCP connection is
  tried first, so that an address where nothing listens fails at once with the reason,
  instead of the SDK buffering and retrying in the background.
- ``--rerun-save FILE.rrd``: write the same stream to a recording file.

The entities are :class:`swarm_bridge.rerun_log.FlockLog`'s, the same as ``sim --rerun``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np

from swarm_bridge.rerun_log import APPLICATION_ID, FlockLog

CONNECT_TIMEOUT = 3.0
"""s to wait for a TCP connection to a viewer (connect) or for a spawned one to listen."""
VIEWER_GRACE = 1.0
"""s a spawned viewer must stay up after it listens (its window opens after its server)."""
DEFAULT_PORT = 9876
"""Rerun's gRPC port when an address gives none."""


class RerunError(RuntimeError):
    """The live view cannot start; the message says why and what to do."""


@dataclass(frozen=True)
class RerunTarget:
    """Where a live stream goes: a spawned viewer, a running one (URL), a file."""

    spawn: bool = False
    connect: str | None = None
    save: Path | None = None

    @property
    def wanted(self) -> bool:
        """Any sink asked for."""
        return self.spawn or self.connect is not None or self.save is not None


def add_rerun_options(parser: argparse.ArgumentParser) -> None:
    """``--rerun``, ``--rerun-connect ADDR`` and ``--rerun-save FILE.rrd``."""
    parser.add_argument("--rerun", action="store_true",
                        help="stream positions, velocities, links, obstacles and metrics to a "
                             "Rerun viewer spawned on 127.0.0.1")
    parser.add_argument("--rerun-connect", metavar="ADDR",
                        help="stream to a running Rerun viewer: HOST:PORT or "
                             "rerun+http://HOST:PORT/proxy")
    parser.add_argument("--rerun-save", type=Path, metavar="FILE.rrd",
                        help="also write the live stream to a Rerun recording file")


def rerun_target(args: argparse.Namespace) -> RerunTarget:
    """The target of the parsed options (the address checked, see :func:`grpc_url`)."""
    return RerunTarget(spawn=bool(args.rerun),
                       connect=None if args.rerun_connect is None else grpc_url(args.rerun_connect),
                       save=args.rerun_save)


def grpc_url(address: str) -> str:
    """``HOST:PORT`` (or ``HOST``) as ``rerun+http://HOST:PORT/proxy``; a ``rerun://``,
    ``rerun+http://`` or ``rerun+https://`` URL is kept, with its path ``/proxy``.

    Raises
    ------
    RerunError
        For anything else, naming what was given.
    """
    text = address.strip()
    if "://" not in text:
        text = f"rerun+http://{text}/proxy"
    parts = urlsplit(text)
    try:
        port = parts.port
    except ValueError:
        port = None
        parts = parts._replace(netloc="")
    if (parts.scheme not in ("rerun", "rerun+http", "rerun+https") or not parts.hostname
            or parts.path not in ("/proxy", "") or (port is None and ":" in parts.netloc)):
        raise RerunError(f"--rerun-connect {address!r}: expected HOST:PORT or "
                         "rerun+http://HOST:PORT/proxy")
    return f"{parts.scheme}://{parts.netloc}/proxy"


def _endpoint(url: str) -> tuple[str, int]:
    parts = urlsplit(url)
    assert parts.hostname is not None
    return parts.hostname, parts.port or DEFAULT_PORT


def check_listening(url: str, timeout: float = CONNECT_TIMEOUT) -> None:
    """Raise :class:`RerunError` unless something accepts TCP connections at ``url``."""
    host, port = _endpoint(url)
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return
    except OSError as exc:
        raise RerunError(f"no Rerun viewer at {url} ({exc.strerror or exc}): start one "
                         f"(`rerun`, or `rerun --serve-grpc`), or use --rerun to spawn "
                         f"one") from None


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def viewer_environment() -> dict[str, str]:
    """The environment of a Rerun process started here: usage analytics off (``CI``)."""
    env = dict(os.environ)
    env.pop("FORCE_RERUN_ANALYTICS", None)
    env["CI"] = "1"
    return env


def spawn_viewer() -> str:
    """Start a detached Rerun viewer on a free 127.0.0.1 port; its gRPC URL.

    Raises
    ------
    RerunError
        No ``rerun`` executable, or the viewer exited or did not listen within
        :data:`CONNECT_TIMEOUT` (no display, for one).
    """
    if sys.platform.startswith("linux") and not any(
            os.environ.get(name) for name in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")):
        raise RerunError("no display for a Rerun viewer (DISPLAY and WAYLAND_DISPLAY unset): "
                         "use --rerun-save FILE.rrd, or --rerun-connect to a viewer elsewhere")
    exe = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    if exe is None:
        raise RerunError("no `rerun` executable (rerun-sdk installs it next to python)")
    port = _free_port()
    proc = subprocess.Popen([exe, "--bind", "127.0.0.1", "--port", str(port)],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=viewer_environment(),
                            start_new_session=True)
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    deadline = time.monotonic() + CONNECT_TIMEOUT
    listening = False
    while not listening:
        _check_alive(proc)
        try:
            check_listening(url, timeout=0.2)
            listening = True
        except RerunError:
            if time.monotonic() > deadline:
                raise RerunError(f"the Rerun viewer did not listen on {url} within "
                                 f"{CONNECT_TIMEOUT:g} s") from None
            time.sleep(0.1)
    time.sleep(VIEWER_GRACE)  # it listens before it opens its window, which may fail
    _check_alive(proc)
    return url


def _check_alive(proc: subprocess.Popen) -> None:
    code = proc.poll()
    if code is not None:
        raise RerunError(f"the Rerun viewer exited at once (code {code}; no display?): use "
                         "--rerun-save FILE.rrd, or --rerun-connect to a viewer elsewhere")


def open_flock_log(target: RerunTarget, *, c: float,
                   obstacles: tuple[tuple[float, float, float], ...] = (),
                   destination: np.ndarray | None = None) -> FlockLog:
    """A :class:`FlockLog` streaming to every sink of ``target`` (at least one).

    Raises
    ------
    RerunError
        A viewer that cannot be spawned or reached (see :func:`spawn_viewer`,
        :func:`check_listening`).
    """
    import rerun as rr

    sinks: list = []
    if target.spawn:
        sinks.append(rr.GrpcSink(spawn_viewer()))
    if target.connect is not None:
        check_listening(target.connect)
        sinks.append(rr.GrpcSink(target.connect))
    if target.save is not None:
        sinks.append(rr.FileSink(str(target.save)))
    if not sinks:
        raise RerunError("no Rerun sink asked for (--rerun, --rerun-connect, --rerun-save)")
    rec = rr.RecordingStream(APPLICATION_ID)
    rec.set_sinks(*sinks)
    return FlockLog(rec, c=c, obstacles=obstacles, destination=destination)
