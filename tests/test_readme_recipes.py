"""The README's recipes, read from the README and run as written, with only the
substitutions each recipe names (free ports, 127.0.0.1 for the machines' addresses, a
``vehicle-sim`` vehicle for each autopilot's serial port):

- "The parts by hand, on one machine": ``vehicle-sim`` with three PX4 vehicles, a
  ``router``, three ``agent`` processes on ``configs/aggregation.toml``, ``monitor`` and
  ``command start``. The agents take off and flock. With that recipe's agents made Zenoh
  clients, the router killed mid-flight and restarted 3 s later: every agent brakes to a
  hover, then flocks again.
- "Flying real vehicles": ``field.toml`` as printed, a router, three agents, ``monitor``,
  ``command start`` and ``land``, against three ArduPilot-flavour vehicles at the field.
- "A simulated swarm over several machines": a router, two ``sitl --join`` parts of five
  vehicles and ``command start``; both parts fly as one swarm.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from collections.abc import Callable
from pathlib import Path

import pytest
from readme_recipes import (
    ROOT,
    argv,
    block_commands,
    code_blocks,
    inline_commands,
    numbered_steps,
    section,
    substitute,
)
from share_util import subprocess_env

from vehicle_sim.testing import free_tcp_port, free_udp_ports

pytestmark = pytest.mark.protocol

LOCAL = "The parts by hand, on one machine"
FIELD = "Flying real vehicles"
MACHINES = "A simulated swarm over several machines"


class Processes:
    """Children in their own process groups, started in ``cwd`` (with the checkout's
    ``configs/`` linked in, so the README's relative paths work), every group stopped on
    :meth:`close`."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        (folder / "configs").symlink_to(ROOT / "configs")
        self.children: list[subprocess.Popen[bytes]] = []
        self.names: list[str] = []

    def start(self, name: str, command: list[str]) -> Path:
        """Start ``command``; returns the file its stdout goes to (stderr beside it)."""
        out = self.folder / f"{name}.out"
        self.names.append(name)
        with out.open("wb") as fo, (self.folder / f"{name}.err").open("wb") as fe:
            self.children.append(subprocess.Popen(
                command, stdout=fo, stderr=fe, stdin=subprocess.DEVNULL, cwd=self.folder,
                env=subprocess_env(), start_new_session=True))
        return out

    def run(self, command: list[str]) -> None:
        """Run a short command to its end (``command start``); it must succeed."""
        subprocess.run(command, cwd=self.folder, env=subprocess_env(), check=True,
                       capture_output=True, timeout=60)

    def child(self, name: str) -> subprocess.Popen[bytes]:
        return self.children[self.names.index(name)]

    def kill(self, name: str) -> None:
        """SIGKILL the group of the child whose output is ``name``."""
        os.killpg(self.child(name).pid, signal.SIGKILL)
        self.child(name).wait(10)

    def interrupt(self, name: str, timeout: float = 60.0) -> int:
        """Ctrl-C (SIGINT) to the child ``name``; its exit code."""
        os.killpg(self.child(name).pid, signal.SIGINT)
        return self.child(name).wait(timeout)

    def close(self) -> None:
        for child in self.children:
            if child.poll() is None:
                os.killpg(child.pid, signal.SIGINT)
        for child in self.children:
            try:
                child.wait(30)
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


def wait_for(predicate: Callable[[], bool], timeout: float, what: str, folder: Path) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.25)
    logs = "\n".join(f"--- {p.name}\n{p.read_text()[-1500:]}"
                     for p in sorted(folder.glob("*.out")) + sorted(folder.glob("*.err")))
    raise AssertionError(f"{what} not within {timeout} s\n{logs}")


def all_flagged(monitor: Path, sysids: set[int], flag: str) -> bool:
    rows = members(monitor)
    return sysids <= rows.keys() and all(flag in rows[s][-1]["flags"] for s in sysids)


def moved_since(monitor: Path, before: dict[int, dict], metres: float) -> bool:
    rows = members(monitor)
    return all(abs(rows[s][-1]["x"] - b["x"]) + abs(rows[s][-1]["y"] - b["y"]) > metres
               for s, b in before.items())


def watch(procs: Processes, monitor_command: str) -> Path:
    """The test's own observer: the recipe's ``monitor`` line with ``--json``."""
    return procs.start("observer", [*argv(monitor_command), "--json"])


def wait_ready(path: Path, text: bytes, what: str, folder: Path) -> None:
    wait_for(lambda: text in path.read_bytes(), 90, what, folder)


# ------------------------------------------------------------------ one machine
def local_recipe(config: str | None = None) -> tuple[list[str], dict[str, str]]:
    """The local recipe's commands with free ports in place of the README's (and
    ``config`` in place of ``configs/aggregation.toml``), and those substitutions."""
    [block] = code_blocks(section(LOCAL), "sh")
    commands = block_commands(block)
    programs = [" ".join(c.split()[:2]) for c in commands]
    assert programs == ["vehicle-sim --count", "swarm-bridge router", *["swarm-bridge agent"] * 3,
                        "swarm-bridge monitor", "swarm-bridge command"], commands
    base, zport = free_udp_ports(3), free_tcp_port()
    ports = {"14560": str(base), "14561": str(base + 1), "14562": str(base + 2),
             "7447": str(zport)}
    if config is not None:
        ports["configs/aggregation.toml"] = config
    return [substitute(c, ports) for c in commands], ports


def fly_the_local_recipe(procs: Processes, config: str | None = None) -> list[str]:
    """Run the recipe until three members flock and move; returns its command lines (with
    the substitutions)."""
    commands, _ = local_recipe(config)
    sim, router, *agents, monitor, start = commands
    wait_ready(procs.start("vehicle-sim", argv(sim)), b"vehicle-sim ready", "vehicle-sim",
               procs.folder)
    wait_ready(procs.start("router", argv(router)), b"ready", "the router", procs.folder)
    for k, agent in enumerate(agents):
        procs.start(f"agent{k}", argv(agent))
    procs.start("monitor", argv(monitor))
    observer = watch(procs, monitor)
    sysids = {1, 2, 3}
    wait_for(lambda: all_flagged(observer, sysids, "airborne"), 90, "three airborne members",
             procs.folder)
    before = {s: rows[-1] for s, rows in members(observer).items()}
    procs.run(argv(start))
    wait_for(lambda: all_flagged(observer, sysids, "flocking")
             and moved_since(observer, before, 1.0), 60,
             "three flocking members moving apart", procs.folder)
    return commands


def agent_logs(folder: Path, count: int = 3) -> list[str]:
    return [(folder / f"agent{k}.err").read_text() for k in range(count)]


def test_the_local_recipe_flocks(tmp_path: Path) -> None:
    procs = Processes(tmp_path)
    try:
        fly_the_local_recipe(procs)
        assert procs.interrupt("monitor") == 0
    finally:
        procs.close()
    # the monitor as written: its member table, printed once more when it stops
    assert "3 members with state" in (tmp_path / "monitor.out").read_text()
    for log in agent_logs(tmp_path):
        assert "Traceback" not in log


def test_a_router_restarted_mid_flight_brakes_the_flock_then_it_resumes(
        tmp_path: Path) -> None:
    # Zenoh clients, as on a field network: peers would also link to each other directly
    # (gossip) and never notice the router gone
    config = tmp_path / "clients.toml"
    config.write_text((ROOT / "configs" / "aggregation.toml").read_text()
                      + '\n[zenoh]\nmode = "client"\n')
    procs = Processes(tmp_path)
    try:
        router = fly_the_local_recipe(procs, str(config))[1]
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
        # a loaded machine may take many seconds to start a Python process
        wait_ready(procs.start("router2", argv(router)), b"ready", "the restarted router",
                   tmp_path)
        ready = time.monotonic() - killed
        wait_for(lambda: all_say("flocking resumed"), 30, "every agent flocking again",
                 tmp_path)
    finally:
        procs.close()
    print(f"router killed at 0 s; every agent braking by {seen['braking to a hover']:.2f} s; "
          f"router restarted at {restarted:.2f} s, ready at {ready:.2f} s; every agent "
          f"flocking again by {seen['flocking resumed']:.2f} s")
    for log in agent_logs(tmp_path):
        assert "Traceback" not in log


# ------------------------------------------------------------------ the field recipe
def test_the_field_recipe_flies_three_vehicles_at_the_field(tmp_path: Path) -> None:
    text = section(FIELD)
    [toml] = code_blocks(text, "toml")
    assert toml.startswith("# field.toml\n")
    steps = [inline_commands(step) for step in numbered_steps(text)]
    assert [len(s) for s in steps] == [0, 1, 1, 2], steps
    [router], [agent], [monitor, start] = steps[1:]
    zport, base = str(free_tcp_port()), free_udp_ports(3)
    network = {"192.168.1.10": "127.0.0.1", "0.0.0.0": "127.0.0.1", "7447": zport}
    (tmp_path / "field.toml").write_text(substitute(toml, network))
    origin = tomllib.loads(toml)["swarm"]["origin"]
    procs = Processes(tmp_path)
    try:
        # the hardware: three autopilots at the field, on UDP instead of USB serial
        wait_ready(procs.start("vehicle-sim", [
            sys.executable, "-m", "vehicle_sim", "--count", "3", "--base-port", str(base),
            "--home=" + ",".join(str(v) for v in origin)]), b"vehicle-sim ready",
            "vehicle-sim", tmp_path)
        wait_ready(procs.start("router", argv(substitute(router, network))), b"ready",
                   "the router", tmp_path)
        for k in range(3):
            procs.start(f"agent{k}", argv(substitute(
                agent, {"/dev/ttyACM0,921600": f"udpout:127.0.0.1:{base + k}"})))
        monitor = substitute(monitor, network)
        procs.start("monitor", argv(monitor))
        observer = watch(procs, monitor)
        sysids = {1, 2, 3}
        wait_for(lambda: all_flagged(observer, sysids, "airborne"), 90,
                 "three airborne members", tmp_path)
        before = {s: rows[-1] for s, rows in members(observer).items()}
        start = substitute(start, network)
        procs.run(argv(start))
        wait_for(lambda: all_flagged(observer, sysids, "flocking")
                 and moved_since(observer, before, 1.0), 60, "three flocking members moving",
                 tmp_path)
        # "(and `goto 40,40`, `hold`, `land`)": the same command line
        procs.run(argv(start.replace(" start ", " land ")))
        wait_for(lambda: all_flagged(observer, sysids, "landing"), 30, "three landing members",
                 tmp_path)
        assert procs.interrupt("monitor") == 0
    finally:
        procs.close()
    assert "3 members with state" in (tmp_path / "monitor.out").read_text()
    for log in agent_logs(tmp_path):
        assert "Traceback" not in log


# ------------------------------------------------------------------ several machines
def test_the_several_machines_recipe_flies_one_swarm(tmp_path: Path) -> None:
    steps = [inline_commands(step) for step in numbered_steps(section(MACHINES))]
    assert [len(s) for s in steps] == [1, 1, 1, 1], steps
    network = {"192.168.1.10": "127.0.0.1", "0.0.0.0": "127.0.0.1",
               "7447": str(free_tcp_port())}
    router, part1, part2, start = (substitute(s[0], network) for s in steps)
    procs = Processes(tmp_path)
    try:
        wait_ready(procs.start("router", argv(router)), b"ready", "the router", tmp_path)
        for name, part in (("part-1", part1), ("part-2", part2)):
            procs.start(name, argv(part))
        for name in ("part-1", "part-2"):
            out = tmp_path / f"{name}.out"
            err = tmp_path / f"{name}.err"
            wait_for(lambda out=out, err=err: b"waiting for start" in out.read_bytes()
                     + err.read_bytes(), 180, f"{name} waiting for start", tmp_path)
        observer = watch(procs, f"swarm-bridge monitor --zenoh-connect "
                                f"tcp/127.0.0.1:{network['7447']}")
        procs.run(argv(start))
        sysids = set(range(1, 11))
        wait_for(lambda: all_flagged(observer, sysids, "flocking"), 60,
                 "ten flocking members", tmp_path)
        for name in ("part-1", "part-2"):  # each part records from when it saw the start
            err = tmp_path / f"{name}.err"
            wait_for(lambda err=err: b"the swarm started" in err.read_bytes(), 60,
                     f"{name} recording the flight", tmp_path)
        for name in ("part-1", "part-2"):
            procs.interrupt(name, timeout=60)
    finally:
        procs.close()
    for k in (1, 2):
        out = tmp_path / "runs" / f"part-{k}"
        own = {int(line.split(",")[1]) for line in
               (out / "trajectory.csv").read_text().splitlines()[1:]}
        assert own == set(range(5 * k - 4, 5 * k + 1))
