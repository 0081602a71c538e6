"""The ``vehicle_sim`` pytest plugin, run by pytester on a small user test file."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

pytest_plugins = ["pytester"]

USER_TESTS = '''
import json
from pathlib import Path

from pymavlink import mavutil


def heartbeat_of(connection, sysid):
    conn = mavutil.mavlink_connection(connection, source_system=255)
    try:
        conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS,
                                mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=20)
        assert hb is not None and hb.get_srcSystem() == sysid
        return hb, conn
    except BaseException:
        conn.close()
        raise


def test_one_vehicle(mavlink_vehicle):
    v = mavlink_vehicle
    assert v.connection == f"udpout:127.0.0.1:{v.port}" and v.flavour == "ardupilot"
    hb, conn = heartbeat_of(v.connection, v.sysid)
    conn.close()
    assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    Path("ports.txt").open("a").write(f"{v.port}\\n")


def test_a_px4_fleet_with_parameters(mavlink_fleet):
    fleet = mavlink_fleet(count=2, flavour="px4", MIS_TAKEOFF_ALT=4.5)
    assert [v.sysid for v in fleet] == [1, 2]
    for v in fleet:
        hb, conn = heartbeat_of(v.connection, v.sysid)
        assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
        conn.mav.param_request_read_send(v.sysid, 1, b"MIS_TAKEOFF_ALT", -1)
        pv = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=20)
        conn.close()
        assert pv is not None and abs(pv.param_value - 4.5) < 1e-6
        Path("ports.txt").open("a").write(f"{v.port}\\n")


def test_a_misspelt_parameter_fails_loudly(mavlink_fleet):
    import pytest
    with pytest.raises(RuntimeError, match="NOT_A_PARAM"):
        mavlink_fleet(count=1, flavour="px4", NOT_A_PARAM=1)
'''


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


@pytest.mark.protocol
def test_fixtures_run_vehicles_and_clean_up(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_user_tool=USER_TESTS)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", timeout=240)
    result.assert_outcomes(passed=3)
    ports = [int(p) for p in Path(pytester.path, "ports.txt").read_text().split()]
    assert len(ports) == 3
    # every vehicle-sim process is gone: its ports can be bound again
    assert all(_port_free(p) for p in ports), ports
