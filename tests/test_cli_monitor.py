"""``swarm-bridge monitor`` end to end: a subprocess watching a swarm published here."""

from __future__ import annotations

import json
import signal
import subprocess
import time

import pytest
from share_util import (
    Publishing,
    free_port,
    listen_config,
    subprocess_env,
    swarm_bridge_cmd,
)

from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.session import open_session

pytestmark = pytest.mark.protocol
FIELDS = {"t", "sysid", "flavour", "mode", "armed", "x", "y", "z", "vx", "vy", "vz", "age",
          "centroid"}
OFFSET = (4.0, -3.0, 0.5)
"""m, ENU: the agreed-centroid offset member 3 attaches to its states."""


def test_monitor_json_lines():
    port = free_port()
    with open_session(listen_config(port)) as session, SwarmBus(session, "mon") as bus, \
            Publishing(bus.member(3), mode="GUIDED", centroid=OFFSET), \
            Publishing(bus.member(12), mode="LOITER"):
        proc = subprocess.run(
            swarm_bridge_cmd("monitor", "--json", "--swarm", "mon", "--zenoh-connect",
                             f"tcp/127.0.0.1:{port}", "--count", "12", "--duration", "30",
                             "--rate", "20"),
            capture_output=True, text=True, timeout=60, env=subprocess_env(), check=False)
    assert proc.returncode == 0, proc.stderr
    lines = [json.loads(line) for line in proc.stdout.splitlines()]
    assert len(lines) == 12
    for row in lines:
        assert row.keys() >= FIELDS
        assert row["flavour"] == "ardupilot" and row["armed"] is True
        assert row["y"] == 2.0 and row["z"] == 10.0 and row["vx"] == 1.0
        assert 0.0 <= row["age"] < 2.0
        assert row["mode"] == {3: "GUIDED", 12: "LOITER"}[row["sysid"]]
        if row["sysid"] == 3:  # the estimate is the state's position plus the offset
            agreed = row["centroid"]
            assert agreed["degree"] == 2.0
            assert [agreed[k] - row[k] for k in "xyz"] == pytest.approx(OFFSET)
        else:
            assert row["centroid"] is None
    assert {row["sysid"] for row in lines} == {3, 12}
    for sysid in (3, 12):   # each line is a new update of that member
        seqs = [row["seq"] for row in lines if row["sysid"] == sysid]
        assert seqs == sorted(set(seqs))


def _cli_start_up_seconds() -> float:
    """How long the CLI takes to build its parser on this machine now (s): a SIGINT sent
    before that lands in the imports, not in the monitor."""
    start = time.monotonic()
    subprocess.run(swarm_bridge_cmd("monitor", "--help"), capture_output=True, timeout=120,
                   env=subprocess_env(), check=True)
    return time.monotonic() - start


def test_monitor_stops_cleanly_on_sigint_and_table_mode():
    start_up = _cli_start_up_seconds()
    port = free_port()
    with open_session(listen_config(port)) as session, SwarmBus(session, "mon") as bus, \
            Publishing(bus.member(4), centroid=OFFSET):
        proc = subprocess.Popen(
            swarm_bridge_cmd("monitor", "--swarm", "mon", "--zenoh-connect",
                             f"tcp/127.0.0.1:{port}"),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            env={**subprocess_env(), "COLUMNS": "160"})  # wide enough for every column
        try:
            time.sleep(2.0 + 2.0 * start_up)
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    assert proc.returncode == 0, err
    assert "swarm mon" in out and "GUIDED" in out
    assert "agreed" in out and "agreed-centroid records accepted" in out
    assert ", -1.0" in out   # the estimate's north: the state's 2.0 m plus the offset's -3.0
    assert "Traceback" not in err


def test_monitor_duration_with_no_swarm_prints_nothing():
    port = free_port()
    with open_session(listen_config(port)):
        start = time.monotonic()
        proc = subprocess.run(
            swarm_bridge_cmd("monitor", "--json", "--zenoh-connect", f"tcp/127.0.0.1:{port}",
                             "--duration", "1"),
            capture_output=True, text=True, timeout=60, env=subprocess_env(), check=False)
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout == ""
        assert time.monotonic() - start < 30


def test_monitor_refuses_bad_endpoint():
    proc = subprocess.run(
        swarm_bridge_cmd("monitor", "--json", "--zenoh-connect", "127.0.0.1:7447"),
        capture_output=True, text=True, timeout=60, env=subprocess_env(), check=False)
    assert proc.returncode == 2
    assert "zenoh.connect" in proc.stderr and "tcp/" in proc.stderr

