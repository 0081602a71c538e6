"""Helpers for the link and agent tests: simulated vehicles in-process, free ports,
loopback Zenoh sessions, a stepping loop."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from swarm_bridge.agent.host import shutdown_agents
from swarm_bridge.config import Config, load_config
from swarm_bridge.share.params import ZenohConfig
from vehicle_sim.fleet import DEFAULT_HOME, Fleet
from vehicle_sim.testing import free_tcp_port, running_fleet

ORIGIN = [DEFAULT_HOME.lat, DEFAULT_HOME.lon, DEFAULT_HOME.alt]


@contextlib.contextmanager
def fleet(flavour: str = "ardupilot", count: int = 1, sysid_base: int = 1,
          positions: dict[int, tuple[float, float, float]] | None = None,
          **kw: Any) -> Iterator[Fleet]:
    """Simulated vehicles in this process (vehicle_sim's Fleet), stopped on exit."""
    with running_fleet(count, flavour, sysid_base, positions=positions or {}, **kw) as sim:
        yield sim


def agent_config(**overrides: Any) -> Config:
    """Defaults with the swarm origin at the simulator's home and quick link timeouts."""
    values: dict[str, Any] = {"swarm.origin": ORIGIN, "agent.command_timeout": 0.5,
                              "agent.connect_timeout": 20.0, "agent.takeoff_timeout": 40.0}
    values.update(overrides)
    return load_config(None, values)


def zenoh_pair() -> tuple[ZenohConfig, ZenohConfig]:
    """Two loopback peer configs: one listens, the other connects to it."""
    port = free_tcp_port()
    return (ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",)),
            ZenohConfig(connect=(f"tcp/127.0.0.1:{port}",)))


def drive(agents: Sequence[Any], until: Callable[[], bool], timeout: float,
          what: str = "condition") -> float:
    """Step ``agents`` (every 10 ms) until ``until()``; return the seconds it took."""
    start = time.monotonic()
    while not until():
        if time.monotonic() - start > timeout:
            states = "; ".join(a.status() for a in agents)
            raise AssertionError(f"{what} not reached within {timeout} s: {states}")
        for agent in agents:
            agent.step()
        time.sleep(0.01)
    return time.monotonic() - start


def wait_until(predicate: Callable[[], bool], timeout: float, what: str = "condition") -> float:
    start = time.monotonic()
    while not predicate():
        if time.monotonic() - start > timeout:
            raise AssertionError(f"{what} not reached within {timeout} s")
        time.sleep(0.005)
    return time.monotonic() - start


def close_proxied_flight(agents: Sequence[Any], proxies: Sequence[Any], bus: Any,
                         session: Any) -> None:
    """End a flight of agents behind fault proxies: the agents leave their vehicles safe,
    then the proxies, the bus and the Zenoh session close."""
    shutdown_agents(agents)
    for proxy in proxies:
        proxy.stop()
    bus.close()
    session.close()
