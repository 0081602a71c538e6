"""The agent against the real firmware, started while it boots (as a companion computer
is): it waits for the autopilot to be ready, tries to arm at most every 2 s, takes off,
and leaves the vehicle in BRAKE (ArduCopter) / HOLD (PX4).

The binaries are ``../shared/ardupilot/arducopter`` and ``../shared/px4/bin/px4`` (or
``SWARM_BRIDGE_ARDUCOPTER`` / ``SWARM_BRIDGE_PX4``); each test skips when its binary is
absent. Each runs in a temporary working directory, on an instance number whose ports are
free, and is always killed.
"""

from __future__ import annotations

import contextlib
import os
import random
import signal
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from fake_bus import FakeBus

from swarm_bridge.agent.agent import Agent
from swarm_bridge.agent.host import shutdown_agents
from swarm_bridge.agent.phases import AgentPhase
from swarm_bridge.agent.take_control import ARM_INTERVAL
from swarm_bridge.config import Config, load_config

pytestmark = [pytest.mark.firmware, pytest.mark.protocol]

SHARED = Path(__file__).resolve().parents[2] / "shared"
FIRMWARE = Path(os.environ.get("SWARM_BRIDGE_ARDUCOPTER", SHARED / "ardupilot" / "arducopter"))
PX4 = Path(os.environ.get("SWARM_BRIDGE_PX4", SHARED / "px4" / "bin" / "px4"))
HOME = (-35.363261, 149.165230, 584.0)
ALT = 5.0  # m, a short climb


def _free(port: int, kind: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _listening(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(1.0)
        return s.connect_ex(("127.0.0.1", port)) == 0


def free_instance() -> int:
    """An instance number I whose SITL ports (TCP 5760 + 10 I .. + 3, UDP 5501 + 10 I for
    RC input) are free, from a high range other tests do not use (SITL keeps I in a byte)."""
    for instance in random.sample(range(150, 256), 106):
        base = 5760 + 10 * instance
        if all(_free(base + k, socket.SOCK_STREAM) for k in range(4)) \
                and _free(5501 + 10 * instance, socket.SOCK_DGRAM):
            return instance
    raise RuntimeError("no free ArduCopter SITL instance number")


@contextlib.contextmanager
def arducopter(workdir: Path) -> Iterator[int]:
    """ArduCopter SITL at ``HOME``, booting; yields its SERIAL0 TCP port."""
    if not FIRMWARE.is_file():
        pytest.skip(f"no ArduCopter SITL binary at {FIRMWARE} (build it as "
                    f"{SHARED / 'ardupilot' / 'README.md'} says, or set "
                    f"SWARM_BRIDGE_ARDUCOPTER)")
    instance = free_instance()
    port = 5760 + 10 * instance
    home = ",".join(str(v) for v in HOME) + ",0"
    with open(workdir / "arducopter.log", "w") as log:
        proc = subprocess.Popen(
            [str(FIRMWARE), "--model", "+", "--speedup", "1", "--defaults",
             str(FIRMWARE.parent / "copter.parm"), f"-I{instance}", "--sysid", "1",
             "--serial0", "tcp:0", "--home", home],
            cwd=workdir, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 30.0
        while not _listening(port):
            assert proc.poll() is None, (workdir / "arducopter.log").read_text()[-2000:]
            assert time.monotonic() < deadline, "ArduCopter SITL did not open its TCP port"
            time.sleep(0.1)
        yield port
    finally:
        stop(proc)


def stop(proc: subprocess.Popen) -> None:
    """SIGTERM the firmware's process group, SIGKILL it if still there 5 s later; reap."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(5.0)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(5.0)


def free_px4_instance() -> int:
    """A PX4 instance i below 10 (above, every instance sends to one port) with no lock file
    of a running PX4 and its UDP ports (14540 + i, 14580 + i, 18570 + i) free."""
    for instance in random.sample(range(3, 10), 7):
        if not Path(f"/tmp/px4_lock-{instance}").exists() and all(
                _free(port + instance, socket.SOCK_DGRAM) for port in (14540, 14580, 18570)):
            return instance
    pytest.skip("no free PX4 SITL instance number below 10 on this machine")


@contextlib.contextmanager
def px4(workdir: Path) -> Iterator[int]:
    """PX4 SITL (SIH) at ``HOME``, booting, started as ``run_px4.sh`` does; yields the UDP
    port it sends its offboard link to (the agent listens there)."""
    if not PX4.is_file():
        pytest.skip(f"no PX4 SITL at {PX4} (see {SHARED / 'px4' / 'README.md'}, or set "
                    f"SWARM_BRIDGE_PX4)")
    instance = free_px4_instance()
    bindir = workdir / "bin"  # PX4's command links (px4-param, ...), stored as files "px4"
    bindir.mkdir()
    for entry in [PX4, *PX4.parent.glob("px4-*")]:
        is_link = entry == PX4 or entry.read_bytes().strip() == b"px4"
        (bindir / entry.name).symlink_to(PX4 if is_link else entry)
    env = dict(os.environ, PX4_SYS_AUTOSTART="10040", PX4_SIMULATOR="sihsim",
               PX4_SIM_MODEL="sihsim_quadx", PX4_HOME_LAT=str(HOME[0]),
               PX4_HOME_LON=str(HOME[1]), PX4_HOME_ALT=str(HOME[2]),
               PX4_PARAM_SDLOG_MODE="-1")
    rootfs = workdir / "px4"
    rootfs.mkdir()
    with open(workdir / "px4.log", "w") as log:
        proc = subprocess.Popen(
            [str(bindir / "px4"), "-d", str(PX4.parent.parent / "etc"), "-i", str(instance),
             "-w", str(rootfs)], env=env, cwd=rootfs, stdout=log, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        yield 14540 + instance
    finally:
        stop(proc)
        Path(f"/tmp/px4-sock-{instance}").unlink(missing_ok=True)  # PX4 leaves it behind


def fly_to_ready(agent: Agent, timeout: float) -> tuple[float, set[str]]:
    """Step ``agent`` until READY; the seconds it took and the reasons it showed."""
    started = time.monotonic()
    reasons: set[str] = set()
    while agent.phase is not AgentPhase.READY:
        assert not agent.finished, agent.failure
        assert time.monotonic() - started < timeout, agent.status()
        agent.step()
        if agent.control is not None and agent.control.reason:
            reasons.add(agent.control.reason)
        time.sleep(0.01)
    return time.monotonic() - started, reasons


def config() -> Config:
    return load_config(None, {"swarm.origin": list(HOME), "swarm.altitude": ALT,
                              "agent.connect_timeout": 60.0, "agent.takeoff_timeout": 60.0})


@pytest.mark.parametrize("firmware,exit_mode", [("arducopter", "BRAKE"), ("px4", "HOLD")])
def test_agent_started_during_boot_arms_when_ready_and_takes_off(
        tmp_path: Path, firmware: str, exit_mode: str) -> None:
    if firmware == "arducopter":
        running, connection = arducopter(tmp_path), "tcp:127.0.0.1:{}"
    else:
        running, connection = px4(tmp_path), "udpin:127.0.0.1:{}"
    with running as port:
        agent = Agent.connect(config(), connection.format(port), FakeBus())  # type: ignore[arg-type]
        try:
            took, reasons = fly_to_ready(agent, 180.0)
            attempts = agent.control.arm_attempts if agent.control else 0
            print(f"{firmware}: READY at {agent.position[2]:.1f} m after {took:.1f} s, "
                  f"{attempts} arm attempt(s); reasons shown: {sorted(reasons)}")
            assert 1 <= attempts <= took / ARM_INTERVAL + 1
            assert abs(agent.position[2] - ALT) < 1.0
        finally:
            shutdown_agents([agent])
        assert agent.exit.left_safe and agent.exit.mode == exit_mode
