"""``swarm-bridge sitl`` end to end: real vehicle processes, MAVLink over UDP, Zenoh router.

These start the whole SITL swarm as a subprocess, exactly as a user would.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from sitl_join_support import processes_mentioning, run_to_end

from swarm_bridge.metrics import component_count
from swarm_bridge.report import read_trajectory_csv

pytestmark = pytest.mark.protocol

ROOT = Path(__file__).resolve().parent.parent
# Five vehicles in two groups 45 m apart: more than c = 30 m, less than b = 80 m.
INITIAL = """sysid,x,y,vx,vy
1,-25.0,0.0,0,0
2,-25.0,14.0,0,0
3,20.0,-10.0,0,0
4,20.0,5.0,0,0
5,32.0,-2.0,0,0
"""
PX4_HOLD = (4 << 16) | (3 << 24)  # AUTO.LOITER
PX4_LAND = (4 << 16) | (6 << 24)  # AUTO.LAND
ARDUPILOT_SAFE = {5, 17, 9}  # LOITER, BRAKE, LAND


def sitl_argv(out: Path, initial: Path, duration: float, flavour: str) -> list[str]:
    return [sys.executable, "-m", "swarm_bridge", "sitl",
            "--config", str(ROOT / "configs" / "aggregation.toml"), "--initial", str(initial),
            "--duration", str(duration), "--flavour", flavour, "--workers", "2",
            "--out", str(out), "--no-live"]


def last_modes(tlog: Path) -> tuple[int, int]:
    """(autopilot, custom_mode) of the last HEARTBEAT a vehicle sent, from its tlog."""
    log = mavutil.mavlink_connection(str(tlog))
    last = None
    while (msg := log.recv_match(type="HEARTBEAT")) is not None:
        if msg.get_srcComponent() == 1 and msg.autopilot != mavutil.mavlink.MAV_AUTOPILOT_INVALID:
            last = msg
    log.close()
    assert last is not None, f"no vehicle HEARTBEAT in {tlog}"
    return last.autopilot, last.custom_mode


def workers_said(out: Path) -> str:
    """The end of every worker's log of a sitl run in ``out`` (for a failure's message:
    how its agents stopped, or the tracebacks of a worker killed after its grace)."""
    return "\n".join(f"--- {log.name}:\n{log.read_text()[-3000:]}"
                     for log in sorted((out / "workers").glob("*.log")))


@pytest.fixture
def initial_csv(tmp_path: Path) -> Path:
    path = tmp_path / "initial.csv"
    path.write_text(INITIAL)
    return path


def test_mixed_swarm_aggregates_and_writes_every_output(tmp_path: Path,
                                                        initial_csv: Path) -> None:
    out = tmp_path / "run"
    returncode, stderr = run_to_end(sitl_argv(out, initial_csv, 30.0, "mixed"), ROOT, timeout=400)
    assert returncode == 0, stderr[-4000:]
    assert processes_mentioning(str(out)) == []

    metrics = json.loads((out / "metrics.json").read_text())
    times, sysids, states = read_trajectory_csv(out / "trajectory.csv")
    assert list(sysids) == [1, 2, 3, 4, 5]
    # No hole in the recording; its 20 Hz rate is a timing, measured by bench sitl.
    assert np.max(np.diff(times)) <= 1.0
    assert times[-1] >= 29.0
    # The groups started apart and were joined by the aggregation behaviour.
    assert component_count(states[0, :, :2], 30.0) == 2
    assert metrics["components"] == 1
    assert metrics["n"] == 5 and metrics["seed"] is None
    # Planar flock at the configured altitude (10 m) in the ENU frame.
    assert np.all(np.abs(states[-1, :, 2] - 10.0) < 1.5)
    for name in ("initial.csv", "snapshots.png", "series.png", "sitl.json"):
        assert (out / name).stat().st_size > 0, name
    capacity = json.loads((out / "sitl.json").read_text())
    assert capacity["agents_reporting"] == 5
    assert capacity["ticks"] > 5 * 20 * 25
    tlogs = sorted((out / "tlogs").glob("*.tlog"))
    assert len(tlogs) == 5
    # Every agent left its vehicle in a safe mode: ArduPilot LOITER/BRAKE/LAND, PX4 HOLD.
    for tlog in tlogs:
        autopilot, mode = last_modes(tlog)
        if autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4:
            assert mode in (PX4_HOLD, PX4_LAND), (hex(mode), workers_said(out))
        else:
            assert mode in ARDUPILOT_SAFE, (mode, workers_said(out))


def wait_for_start(proc: subprocess.Popen) -> None:
    """Read the sitl's output until the swarm command ``start`` went out."""
    deadline = time.monotonic() + 240.0
    assert proc.stdout is not None
    for line in proc.stdout:
        if "start sent" in line:
            return
        assert time.monotonic() < deadline, "the swarm never started"
    pytest.fail(f"sitl ended before starting (code {proc.wait()})")


@pytest.mark.parametrize("interrupt", ["ctrl-c", "crashed vehicle process"])
def test_interrupted_run_tears_everything_down_and_keeps_the_flight(
        tmp_path: Path, initial_csv: Path, interrupt: str) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen(sitl_argv(out, initial_csv, 300.0, "ardupilot"), cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        wait_for_start(proc)
        time.sleep(3.0)
        if interrupt == "ctrl-c":
            proc.send_signal(signal.SIGINT)
        else:
            vehicles = processes_mentioning("vehicle_sim")
            vehicles = [p for p in vehicles if str(out) in Path(f"/proc/{p}/cmdline")
                        .read_bytes().decode(errors="replace")]
            assert len(vehicles) == 1
            os.kill(vehicles[0], signal.SIGKILL)
        code = proc.wait(timeout=90.0)
        output = proc.stdout.read() if proc.stdout is not None else ""
    finally:
        if proc.poll() is None:  # the test failed: take the whole group down, not only sitl
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert code == (130 if interrupt == "ctrl-c" else 1), output[-3000:]
    if interrupt != "ctrl-c":
        assert "vehicle-sim" in output  # the error names the part that died
    time.sleep(0.5)
    assert processes_mentioning(str(out)) == []
    times, sysids, _ = read_trajectory_csv(out / "trajectory.csv")
    assert list(sysids) == [1, 2, 3, 4, 5] and times[-1] >= 1.0
