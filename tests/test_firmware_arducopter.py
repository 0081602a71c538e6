"""The agent against the real ArduCopter SITL firmware, started while it boots (as a
companion computer is): it waits for the autopilot to be ready, tries to arm at most every
2 s, takes off, and leaves the vehicle in BRAKE.

The binary is ``../shared/ardupilot/arducopter`` (or ``SWARM_BRIDGE_ARDUCOPTER``); the
test skips when it is absent. It runs in a temporary working directory, on an instance
number whose ports are free, and is always killed.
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

from swarm_bridge.agent import Agent, AgentPhase, shutdown_agents
from swarm_bridge.agent.take_control import ARM_INTERVAL
from swarm_bridge.config import load_config

pytestmark = [pytest.mark.firmware, pytest.mark.protocol]

SHARED = Path(__file__).resolve().parents[2] / "shared" / "ardupilot"
FIRMWARE = Path(os.environ.get("SWARM_BRIDGE_ARDUCOPTER", SHARED / "arducopter"))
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
    RC input) are free, from a high range other tests do not use."""
    for instance in random.sample(range(150, 400), 250):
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
                    f"{SHARED / 'README.md'} says, or set SWARM_BRIDGE_ARDUCOPTER)")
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
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5.0)


def test_agent_started_during_boot_arms_when_ready_and_takes_off(tmp_path: Path) -> None:
    config = load_config(None, {"swarm.origin": list(HOME), "swarm.altitude": ALT,
                                "agent.connect_timeout": 60.0, "agent.takeoff_timeout": 60.0})
    with arducopter(tmp_path) as port:
        started = time.monotonic()
        agent = Agent.connect(config, f"tcp:127.0.0.1:{port}", FakeBus())  # type: ignore[arg-type]
        reasons: set[str] = set()
        try:
            while agent.phase is not AgentPhase.READY:
                assert not agent.finished, agent.failure
                assert time.monotonic() - started < 180.0, agent.status()
                agent.step()
                if agent.control is not None and agent.control.reason:
                    reasons.add(agent.control.reason)
                time.sleep(0.01)
            took = time.monotonic() - started
            attempts = agent.control.arm_attempts if agent.control else 0
            print(f"ArduCopter: READY at {agent.position[2]:.1f} m after {took:.1f} s, "
                  f"{attempts} arm attempt(s); reasons seen: {sorted(reasons)}")
            assert 1 <= attempts <= took / ARM_INTERVAL + 1
            assert abs(agent.position[2] - ALT) < 1.0
        finally:
            shutdown_agents([agent])
        assert agent.exit.left_safe and agent.exit.mode == "BRAKE"
