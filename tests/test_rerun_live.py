"""Live Rerun views (``sitl`` and ``monitor`` with ``--rerun-save`` / ``--rerun-connect``):
the streams read back with Rerun's own CLI. The viewer they connect to is a viewer-less
``rerun --serve-grpc --save`` on 127.0.0.1 that the test opens itself; analytics off in
every Rerun process (:mod:`rerun_support`)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from rerun_support import FLOCK_ENTITIES, entity_rows, receiver, rerun_runner
from share_util import Publishing, free_port, listen_config, subprocess_env, swarm_bridge_cmd
from sitl_join_support import processes_mentioning

from swarm_bridge.cli import main
from swarm_bridge.report import read_trajectory_csv
from swarm_bridge.rerun_live import RerunError, check_listening, grpc_url, viewer_environment
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.session import open_session

ROOT = Path(__file__).resolve().parent.parent
INITIAL = """sysid,x,y,vx,vy
1,0.0,0.0,0,0
2,14.0,0.0,0,0
3,7.0,12.0,0,0
"""


@pytest.mark.parametrize(("address", "url"), [
    ("127.0.0.1:9877", "rerun+http://127.0.0.1:9877/proxy"),
    ("viewer.local", "rerun+http://viewer.local/proxy"),
    ("rerun+https://example.org:443/proxy", "rerun+https://example.org:443/proxy"),
    ("rerun://10.0.0.2:9876", "rerun://10.0.0.2:9876/proxy"),
])
def test_addresses_become_grpc_urls(address: str, url: str) -> None:
    assert grpc_url(address) == url


@pytest.mark.parametrize("address", ["http://127.0.0.1:9876/proxy", "127.0.0.1:port",
                                     "rerun+http://127.0.0.1:9876/other", ":9876"])
def test_bad_addresses_are_refused(address: str) -> None:
    with pytest.raises(RerunError, match="HOST:PORT"):
        grpc_url(address)


def test_nothing_listening_is_a_clear_error() -> None:
    url = grpc_url(f"127.0.0.1:{free_port()}")
    with pytest.raises(RerunError, match=re.escape(f"no Rerun viewer at {url}")):
        check_listening(url, timeout=1.0)


def test_a_spawned_viewer_runs_with_analytics_off(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FORCE_RERUN_ANALYTICS", "1")
    env = viewer_environment()
    assert env["CI"] == "1" and "FORCE_RERUN_ANALYTICS" not in env


def test_sitl_refuses_a_viewer_that_is_not_there_before_starting_anything(
        tmp_path: Path, configs_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    code = main(["sitl", "--config", str(configs_dir / "aggregation.toml"), "--n", "3",
                 "--out", str(out), "--no-live", "--rerun-connect", f"127.0.0.1:{free_port()}"])
    assert code == 1
    assert "no Rerun viewer at rerun+http://127.0.0.1:" in capsys.readouterr().err
    assert not (out / "initial.csv").exists()  # no vehicle was started
    assert main(["sitl", "--config", str(configs_dir / "aggregation.toml"), "--out", str(out),
                 "--rerun-connect", "ftp://x"]) == 2


def test_sitl_rerun_without_a_display_says_so_before_starting_anything(
        tmp_path: Path, configs_dir: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(name, raising=False)
    out = tmp_path / "run"
    code = main(["sitl", "--config", str(configs_dir / "aggregation.toml"), "--n", "3",
                 "--out", str(out), "--no-live", "--rerun"])
    assert code == 1
    assert "no display for a Rerun viewer" in capsys.readouterr().err
    assert not (out / "initial.csv").exists()


@pytest.mark.protocol
def test_sitl_streams_the_flight_to_a_viewer_and_a_recording(tmp_path: Path) -> None:
    initial = tmp_path / "initial.csv"
    initial.write_text(INITIAL)
    out, saved, received = tmp_path / "run", tmp_path / "saved.rrd", tmp_path / "received.rrd"
    with receiver(tmp_path / "receiver", received) as address:
        argv = [sys.executable, "-m", "swarm_bridge", "sitl",
                "--config", str(ROOT / "configs" / "aggregation.toml"), "--initial",
                str(initial), "--duration", "4", "--flavour", "ardupilot", "--workers", "1",
                "--out", str(out), "--no-live", "--rerun-save", str(saved),
                "--rerun-connect", address]
        proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, start_new_session=True,
                                env=subprocess_env())
        try:
            _, stderr = proc.communicate(timeout=300)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    assert proc.returncode == 0, stderr[-4000:]
    assert processes_mentioning(str(out)) == []
    times, sysids, _ = read_trajectory_csv(out / "trajectory.csv")
    assert times.size > 10
    run = rerun_runner(tmp_path)
    for recording in (saved, received):
        rows = entity_rows(run, recording, verify=recording == saved)
        for entity in FLOCK_ENTITIES:  # every sample of trajectory.csv, no more
            assert rows[entity] == times.size, (recording.name, entity)
        assert "/world/obstacles" not in rows  # aggregation.toml has none
        agents = run("rrd", "print", "-vvv", "--entity", "/swarm/agents", str(recording))
        labels = "[" + ", ".join(str(int(s)) for s in sysids) + "]"  # the sysids, in order
        assert labels in agents


@pytest.mark.protocol
def test_monitor_streams_every_poll_to_a_recording(tmp_path: Path, configs_dir: Path) -> None:
    port = free_port()
    saved = tmp_path / "monitor.rrd"
    with open_session(listen_config(port)) as session, SwarmBus(session, "mon") as bus, \
            Publishing(bus.member(3), centroid=(5.0, 0.0, 0.0)), Publishing(bus.member(12)):
        proc = subprocess.run(
            swarm_bridge_cmd("monitor", "--json", "--config", str(configs_dir / "obstacles.toml"),
                             "--swarm", "mon", "--zenoh-connect", f"tcp/127.0.0.1:{port}",
                             "--count", "20", "--duration", "30", "--rate", "20",
                             "--rerun-save", str(saved)),
            capture_output=True, text=True, timeout=120, env=subprocess_env(), check=False)
    assert proc.returncode == 0, proc.stderr
    run = rerun_runner(tmp_path)
    rows = entity_rows(run, saved)
    polls = rows["/swarm/agents"]
    assert polls >= 1
    for entity in FLOCK_ENTITIES:
        assert rows[entity] == polls, entity
    assert rows["/world/obstacles"] == 1
    agents = run("rrd", "print", "-vvv", "--entity", "/swarm/agents", str(saved))
    assert "[3, 12]" in agents  # both members, labelled with their sysids
    assert 1 <= rows["/swarm/agreed_centroid"] <= polls
    agreed = run("rrd", "print", "-vvv", "--entity", "/swarm/agreed_centroid", str(saved))
    assert "[3]" in agreed and "[3, 12]" not in agreed  # only member 3 sent an estimate
