"""The README's local recipe run as written, only the ports substituted: ``vehicle-sim``
with three PX4 vehicles, a ``swarm-bridge router``, one ``swarm-bridge agent`` per vehicle
on ``configs/aggregation.toml`` (no ``swarm.origin`` set: the shared default), ``monitor
--json`` and ``command start``. The agents take off and flock. Then the router is killed
mid-flight and restarted 3 s later: every agent brakes to a hover and flocks again."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from share_util import subprocess_env, swarm_bridge_cmd

from vehicle_sim.testing import free_tcp_port, free_udp_ports

pytestmark = pytest.mark.protocol

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "aggregation.toml"
COUNT = 3


class Processes:
    """Children in their own process groups, every group killed on :meth:`close`."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.children: list[subprocess.Popen[bytes]] = []
        self.names: list[str] = []

    def start(self, name: str, argv: list[str]) -> Path:
        """Start ``argv``; returns the file its stdout goes to (stderr beside it)."""
        out = self.folder / f"{name}.out"
        self.names.append(name)
        with out.open("wb") as fo, (self.folder / f"{name}.err").open("wb") as fe:
            self.children.append(subprocess.Popen(
                argv, stdout=fo, stderr=fe, stdin=subprocess.DEVNULL, env=subprocess_env(),
                start_new_session=True))
        return out

    def kill(self, name: str) -> None:
        """SIGKILL the group of the child whose output is ``name``."""
        child = self.children[self.names.index(name)]
        os.killpg(child.pid, signal.SIGKILL)
        child.wait(10)

    def close(self) -> None:
        for child in self.children:
            if child.poll() is None:
                os.killpg(child.pid, signal.SIGINT)
        for child in self.children:
            try:
                child.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(child.pid, signal.SIGKILL)
                child.wait(10)


def members(monitor: Path) -> dict[int, list[dict]]:
    """The monitor's JSON lines so far, by sysid."""
    rows: dict[int, list[dict]] = {}
    for line in monitor.read_text().splitlines():
        if line.startswith("{"):
            row = json.loads(line)
            rows.setdefault(row["sysid"], []).append(row)
    return rows


def wait_for(predicate, timeout: float, what: str, folder: Path) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.25)
    logs = "\n".join(f"--- {p.name}\n{p.read_text()[-1500:]}" for p in sorted(folder.glob("*")))
    raise AssertionError(f"{what} not within {timeout} s\n{logs}")


def fly_the_recipe(procs: Processes, folder: Path, config: Path = CONFIG) -> str:
    """The recipe up to three members flocking and moving; returns the Zenoh endpoint."""
    base, zport = free_udp_ports(COUNT), free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{zport}"
    sim = procs.start("vehicle-sim", [sys.executable, "-m", "vehicle_sim", "--count",
                                      str(COUNT), "--base-port", str(base), "--flavour", "px4"])
    wait_for(lambda: b"vehicle-sim ready" in sim.read_bytes(), 30, "vehicle-sim", folder)
    router = procs.start("router", swarm_bridge_cmd("router", "--listen", endpoint))
    wait_for(lambda: b"ready" in router.read_bytes(), 30, "the router", folder)
    for k in range(COUNT):
        procs.start(f"agent{k}", swarm_bridge_cmd(
            "agent", "--config", str(config), "--mavlink", f"udpout:127.0.0.1:{base + k}",
            "--zenoh-connect", endpoint))
    monitor = procs.start("monitor", swarm_bridge_cmd("monitor", "--json",
                                                      "--zenoh-connect", endpoint))
    sysids = set(range(1, COUNT + 1))

    def airborne() -> bool:
        rows = members(monitor)
        return sysids <= rows.keys() and all("airborne" in rows[s][-1]["flags"]
                                             for s in sysids)

    wait_for(airborne, 60, "three airborne members", folder)
    before = {s: rows[-1] for s, rows in members(monitor).items()}
    subprocess.run(swarm_bridge_cmd("command", "start", "--zenoh-connect", endpoint),
                   env=subprocess_env(), check=True, capture_output=True, timeout=30)

    def flocking_and_moved() -> bool:
        rows = members(monitor)
        return all("flocking" in rows[s][-1]["flags"]
                   and abs(rows[s][-1]["x"] - before[s]["x"])
                   + abs(rows[s][-1]["y"] - before[s]["y"]) > 1.0 for s in sysids)

    wait_for(flocking_and_moved, 30, "three flocking members moving apart", folder)
    return endpoint


def agent_logs(folder: Path) -> list[str]:
    return [(folder / f"agent{k}.err").read_text() for k in range(COUNT)]


def test_the_readme_recipe_flocks(tmp_path: Path) -> None:
    procs = Processes(tmp_path)
    try:
        fly_the_recipe(procs, tmp_path)
    finally:
        procs.close()
    for log in agent_logs(tmp_path):
        assert "Traceback" not in log


def test_a_router_restarted_mid_flight_brakes_the_flock_then_it_resumes(
        tmp_path: Path) -> None:
    # Zenoh clients, as on a field network: peers would also link to each other directly
    # (gossip) and never notice the router gone
    config = tmp_path / "clients.toml"
    config.write_text(CONFIG.read_text() + '\n[zenoh]\nmode = "client"\n')
    procs = Processes(tmp_path)
    try:
        endpoint = fly_the_recipe(procs, tmp_path, config)
        killed = time.monotonic()
        procs.kill("router")
        seen: dict[str, float] = {}

        def all_say(text: str) -> bool:
            if all(text in log for log in agent_logs(tmp_path)):
                seen.setdefault(text, time.monotonic() - killed)
            return text in seen

        wait_for(lambda: all_say("braking to a hover"), 10, "every agent braking", tmp_path)
        time.sleep(max(0.0, 3.0 - (time.monotonic() - killed)))
        restarted = time.monotonic() - killed
        procs.start("router2", swarm_bridge_cmd("router", "--listen", endpoint))
        wait_for(lambda: all_say("flocking resumed"), 30, "every agent flocking again",
                 tmp_path)
    finally:
        procs.close()
    print(f"router killed at 0 s; every agent braking by {seen['braking to a hover']:.2f} s; "
          f"router restarted at {restarted:.2f} s; every agent flocking again by "
          f"{seen['flocking resumed']:.2f} s")
    for log in agent_logs(tmp_path):
        assert "Traceback" not in log
