"""Helpers for the share tests: free ports, loopback Zenoh configs, polling."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable

from swarm_bridge.config import ZenohConfig
from swarm_bridge.share.codec import Flavour, StateRecord, StatusFlags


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
