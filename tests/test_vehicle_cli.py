"""The ``vehicle-sim`` command line (DESIGN section 6): ready line, ports and sysids,
``--positions`` homes, ``--param``, ``--tlog-dir``, SIGTERM, and clear errors."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pymap3d
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.cli import main
from vehicle_sim.testing import Client, free_udp_ports

pytestmark = pytest.mark.protocol

HOME = (47.397742, 8.545594, 488.0)  # PX4 SITL's Zurich


def read_ready(proc: subprocess.Popen[str], timeout: float = 20.0) -> str:
    """The first stdout line of ``proc`` (read in a thread so a hang cannot block)."""
    out: list[str] = []
    t = threading.Thread(target=lambda: out.append(proc.stdout.readline() if proc.stdout
                                                   else ""), daemon=True)
    t.start()
    t.join(timeout)
    assert out, "vehicle-sim printed no ready line"
    return out[0].strip()


def test_cli_ready_line_positions_params_tlogs_and_sigterm(tmp_path: Path) -> None:
    base = free_udp_ports(3)
    csv_path = tmp_path / "homes.csv"
    csv_path.write_text("sysid,x,y,z\n21,10.0,20.0,1.5\n")
    logs = tmp_path / "logs"
    cmd = [sys.executable, "-m", "vehicle_sim", "--count", "3", "--base-port", str(base),
           "--sysid-base", "20", "--flavour", "px4", "--home", ",".join(map(str, HOME)),
           "--positions", str(csv_path), "--spacing", "8", "--param", "SIM_DRAG=0",
           "--param", "com_of_loss_t=2.5", "--tlog-dir", str(logs),
           "--stats", str(tmp_path / "stats.json")]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert read_ready(proc) == f"vehicle-sim ready: 3 vehicles on 127.0.0.1:{base}..{base + 2}"
        homes = {}
        for k in range(3):
            with Client(base + k, target_system=20 + k) as c:
                hb = c.wait("HEARTBEAT", 5)
                assert hb.get_srcSystem() == 20 + k and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
                assert c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 242) == 0
                homes[20 + k] = c.wait("HOME_POSITION", 3)
                assert c.param_get("SIM_DRAG").param_value == 0.0
                assert c.param_get("COM_OF_LOSS_T").param_value == 2.5
        # sysid 21 from the CSV (ENU offset), 22 on the grid (k = 2: 8 m north), 20 at home
        for sysid, enu in ((20, (0.0, 0.0, 0.0)), (21, (10.0, 20.0, 1.5)), (22, (0.0, 8.0, 0.0))):
            lat, lon, alt = pymap3d.enu2geodetic(*enu, *HOME)
            h = homes[sysid]
            assert abs(h.latitude - lat * 1e7) <= 1 and abs(h.longitude - lon * 1e7) <= 1
            assert abs(h.altitude - alt * 1000) <= 1
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0
        assert proc.stderr is not None and "Traceback" not in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats["vehicles"] == 3 and stats["steps"] > 50 and stats["run_s"] > 0.5
    assert stats["rx_messages"] >= 3 * 4 and stats["rx_dropped"] == 0  # 4 requests each
    assert stats["tx_messages"] > stats["rx_messages"]
    # the tlogs were flushed and closed: complete packets up to the end
    for sysid in (20, 21, 22):
        log = mavutil.mavlink_connection(str(logs / f"vehicle_{sysid}.tlog"))
        n = bad = 0
        while (m := log.recv_match()) is not None:
            n += 1
            bad += m.get_type() == "BAD_DATA"
        log.close()
        assert n > 20 and bad == 0


@pytest.mark.parametrize(("args", "message"), [
    (["--base-port", "14560"], "the following arguments are required: --count"),
    (["--count", "0", "--base-port", "14560"], "--count: expected a value > 0"),
    (["--count", "2", "--base-port", "65535"], "ports 65535..65536 must lie in 1..65535"),
    (["--count", "2", "--base-port", "1", "--sysid-base", "255"], "sysids 255..256"),
    (["--count", "1", "--base-port", "1", "--flavour", "inav"], "invalid choice: 'inav'"),
    (["--count", "1", "--base-port", "1", "--home", "1,2"], "expected LAT,LON,ALT"),
    (["--count", "1", "--base-port", "1", "--home", "91,0,0"], "LAT must be in [-90, 90]"),
    (["--count", "1", "--base-port", "1", "--out", "tcp:1.2.3.4:5"], "expected udp:HOST:PORT"),
    (["--count", "1", "--base-port", "1", "--param", "NO_SUCH=1"],
     "param NO_SUCH: not a parameter of the ardupilot flavour"),
    (["--count", "1", "--base-port", "1", "--param", "SIM_DRAG=nan"], "finite number"),
    (["--count", "1", "--base-port", "1", "--positions", "/does/not/exist.csv"],
     "cannot read"),
    (["--count", "1", "--base-port", "1", "--wind", "-3"], "SPEED, GUST >= 0"),
    (["--count", "1", "--base-port", "1", "--physics-rate", "5"], "physics rate must be 10..1000"),
    (["--count", "1", "--base-port", "1", "--bogus"], "unrecognized arguments: --bogus"),
    (["--count", "1", "--base-port", "1", "--stream", "NO_SUCH=1"],
     "stream NO_SUCH: not a message the ardupilot vehicle streams"),
    (["--count", "1", "--base-port", "1", "--stream", "AUTOPILOT_VERSION=1"],
     "stream AUTOPILOT_VERSION: not a message the ardupilot vehicle streams"),
    (["--count", "1", "--base-port", "1", "--stream", "ATTITUDE=-1"],
     "stream ATTITUDE: rate must be 0..1000 Hz"),
    (["--count", "1", "--base-port", "1", "--stream", "ATTITUDE"], "expected NAME=VALUE"),
])
def test_cli_bad_flags_give_clear_errors(args: list[str], message: str,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and err.startswith("usage: vehicle-sim")


@pytest.mark.parametrize(("body", "message"), [
    ("id,x,y\n1,0,0\n", "header must be 'sysid,x,y' or 'sysid,x,y,z'"),
    ("sysid,x,y\n1,0\n", ":2: expected 3 fields, got 2"),
    ("sysid,x,y\n1,a,0\n", ":2: not a number"),
    ("sysid,x,y\n1,0,0\n1,5,5\n", ":3: sysid 1 listed twice"),
    ("sysid,x,y\n7,0,0\n", "positions: sysid 7 is not in the fleet (1..2)"),
])
def test_cli_bad_positions_csv(tmp_path: Path, body: str, message: str,
                               capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "p.csv"
    path.write_text(body)
    with pytest.raises(SystemExit):
        main(["--count", "2", "--base-port", "1", "--positions", str(path)])
    assert message in capsys.readouterr().err


def test_cli_port_in_use_exits_1_and_duration_exits_0(capsys: pytest.CaptureFixture[str]) -> None:
    base = free_udp_ports(2)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", base + 1))
        assert main(["--count", "2", "--base-port", str(base)]) == 1
    assert f"cannot bind 127.0.0.1:{base}" in capsys.readouterr().err
    t0 = time.monotonic()
    assert main(["--count", "2", "--base-port", str(base), "--duration", "0.5"]) == 0
    assert time.monotonic() - t0 < 5
    assert capsys.readouterr().out.startswith("vehicle-sim ready: 2 vehicles")


def test_cli_list_params_prints_each_flavour_table(capsys: pytest.CaptureFixture[str]) -> None:
    for flavour, own in (("ardupilot", "GUID_OPTIONS"), ("px4", "MPC_XY_VEL_MAX")):
        with pytest.raises(SystemExit) as info:
            main(["--list-params", flavour])
        assert info.value.code == 0
        names = {line.split()[0] for line in capsys.readouterr().out.splitlines()}
        assert {"SIM_DRAG", "SIM_ACC_TC", own} <= names
    assert "GUID_OPTIONS" not in names  # the px4 table, printed last
