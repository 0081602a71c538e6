"""Helpers for the share tests: free ports, loopback Zenoh configs, polling."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable

from swarm_bridge.share.codec import CentroidRecord, Flavour, StateRecord, StatusFlags
from swarm_bridge.share.params import ZenohConfig


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def listen_config(port: int, **kw: object) -> ZenohConfig:
    return ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",), **kw)  # type: ignore[arg-type]


def connect_config(port: int, **kw: object) -> ZenohConfig:
    return ZenohConfig(connect=(f"tcp/127.0.0.1:{port}",), **kw)  # type: ignore[arg-type]


def wait_until(predicate: Callable[[], bool], timeout: float, interval: float = 0.005) -> float:
    """Poll ``predicate`` until true; return the seconds it took, or raise AssertionError."""
    start = time.monotonic()
    while True:
        if predicate():
            return time.monotonic() - start
        if time.monotonic() - start > timeout:
            raise AssertionError(f"condition not met within {timeout} s")
        time.sleep(interval)


def record(sysid: int = 7, seq: int = 1, t: float | None = None, **kw: object) -> StateRecord:
    values: dict[str, object] = {
        "sysid": sysid, "seq": seq, "time": time.time() if t is None else t,
        "position": (10.0, -20.0, 5.0), "velocity": (1.0, 2.0, -0.5),
        "flags": StatusFlags.ARMED | StatusFlags.AIRBORNE, "flavour": Flavour.ARDUPILOT,
        "mode": "GUIDED",
    }
    values.update(kw)
    return StateRecord(**values)  # type: ignore[arg-type]


class Publishing:
    """Publish a member's state at ``rate`` Hz from a thread, as an agent would (ENU m, m/s).

    ``with Publishing(bus.member(3)):`` ...; the position moves at 1 m/s east. With
    ``centroid=(dx, dy, dz)`` each state carries an agreed-centroid record of that offset
    (ENU m) and degree 2.
    """

    def __init__(self, member: object, rate: float = 20.0, mode: str = "GUIDED",
                 centroid: tuple[float, float, float] | None = None) -> None:
        import threading

        self.member = member
        self.period = 1.0 / rate
        self.mode = mode
        self.centroid = centroid
        self.seq = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        t0 = time.time()
        while not self._stop.is_set():
            now = time.time()
            attached = None if self.centroid is None else CentroidRecord(
                self.seq, self.centroid, 2.0)
            self.member.publish(record(  # type: ignore[attr-defined]
                sysid=self.member.sysid, seq=self.seq, t=now,  # type: ignore[attr-defined]
                position=(now - t0, 2.0, 10.0), velocity=(1.0, 0.0, 0.0), mode=self.mode),
                attached)
            self.seq += 1
            self._stop.wait(self.period)

    def __enter__(self) -> Publishing:
        self._thread.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


def swarm_bridge_cmd(*args: str) -> list[str]:
    """``python -m swarm_bridge ARGS`` with this interpreter."""
    import sys

    return [sys.executable, "-m", "swarm_bridge", *args]


def subprocess_env() -> dict[str, str]:
    """The environment for a child ``python -m swarm_bridge``: this checkout first."""
    import os
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[1])
    return {**os.environ, "PYTHONPATH": root + os.pathsep + os.environ.get("PYTHONPATH", "")}
