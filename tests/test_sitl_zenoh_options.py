"""``swarm-bridge sitl --swarm --zenoh-config --zenoh-listen --zenoh-connect``: the options
of every swarm command, applied to a run's embedded router (or a joined run's clients),
and refused where a run cannot honour them."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import pytest
from share_util import free_port, subprocess_env, swarm_bridge_cmd

from swarm_bridge.config import load_config
from swarm_bridge.errors import ConfigError
from swarm_bridge.sitl.worker import hosted_config
from swarm_bridge.sitl.zenoh_sessions import (
    check_run_zenoh,
    client_session_config,
    file_mode_and_listen,
    router_session_config,
)


def json5(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_the_file_mode_and_router_listen_endpoints_are_read(tmp_path: Path) -> None:
    plain = json5(tmp_path, "plain.json5",
                  '{ // json5\n listen: { endpoints: ["tcp/127.0.0.1:7001"] } }')
    assert file_mode_and_listen(str(plain)) == (None, ("tcp/127.0.0.1:7001",))
    per_mode = json5(tmp_path, "per-mode.json5", '{ mode: "router", listen: { endpoints: '
                     '{ router: ["tcp/127.0.0.1:7002"], peer: ["tcp/127.0.0.1:7003"] } } }')
    assert file_mode_and_listen(str(per_mode)) == ("router", ("tcp/127.0.0.1:7002",))
    broken = json5(tmp_path, "broken.json5", "{ mode: ")
    with pytest.raises(ConfigError, match=r"broken\.json5: zenoh\.config"):
        file_mode_and_listen(str(broken))


def test_the_embedded_router_listens_on_loopback_the_file_and_the_flags(tmp_path: Path) -> None:
    base = json5(tmp_path, "base.json5", '{ listen: { endpoints: ["tcp/127.0.0.1:7001"] } }')
    cfg = load_config(None, {"zenoh.config": str(base),
                             "zenoh.listen": ["tcp/127.0.0.1:7002", "tcp/127.0.0.1:7001"],
                             "zenoh.connect": ["tcp/127.0.0.1:7003"]})
    router = router_session_config(cfg.zenoh, "tcp/127.0.0.1:7000")
    assert router.mode == "router"
    assert router.listen == ("tcp/127.0.0.1:7000", "tcp/127.0.0.1:7001", "tcp/127.0.0.1:7002")
    assert router.connect == ("tcp/127.0.0.1:7003",)
    assert router.config == str(base)
    assert not router.multicast_scouting
    client = client_session_config(cfg.zenoh, "tcp/10.0.0.1:7447")
    assert (client.mode, client.connect, client.listen) == ("client", ("tcp/10.0.0.1:7447",), ())


def test_options_a_run_cannot_honour_are_refused_with_the_key(tmp_path: Path) -> None:
    join = "tcp/10.0.0.1:7447"
    client_file = json5(tmp_path, "client.json5", '{ mode: "client" }')
    router_file = json5(tmp_path, "router.json5", '{ mode: "router" }')
    cases = [
        ({"zenoh.config": str(router_file)}, True, "zenoh.config: expected no Zenoh config"),
        ({"sitl.join": join, "zenoh.listen": ["tcp/127.0.0.1:7001"]}, False,
         "zenoh.listen: expected no listen endpoint in a joined run"),
        ({"sitl.join": join, "zenoh.connect": ["tcp/10.0.0.2:7447"]}, False,
         "zenoh.connect: expected no endpoint but tcp/10.0.0.1:7447"),
        ({"zenoh.config": str(client_file)}, False,
         "client.json5: mode: expected no mode or 'router' .the run's embedded router."),
        ({"sitl.join": join, "zenoh.config": str(router_file)}, False,
         "router.json5: mode: expected no mode or 'client'"),
    ]
    for overrides, secure, message in cases:
        with pytest.raises(ConfigError, match=message):
            check_run_zenoh(load_config(None, overrides), secure=secure, source="command line")
    for overrides in ({"sitl.join": join, "zenoh.connect": [join],
                       "zenoh.config": str(client_file)},
                      {"zenoh.config": str(router_file), "zenoh.listen": ["tcp/127.0.0.1:7001"],
                       "zenoh.connect": ["tcp/127.0.0.1:7002"]}):
        check_run_zenoh(load_config(None, overrides), secure=False, source="command line")


def test_sitl_refuses_a_listen_endpoint_with_join_before_starting_anything(
        tmp_path: Path, configs_dir: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.run(
        swarm_bridge_cmd("sitl", "--config", str(configs_dir / "aggregation.toml"), "--n", "2",
                         "--join", "tcp/127.0.0.1:1", "--zenoh-listen", "tcp/127.0.0.1:2",
                         "--out", str(out), "--no-live"),
        env=subprocess_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    assert "zenoh.listen: expected no listen endpoint in a joined run" in proc.stderr
    assert not out.exists()


def seen_sysids(path: Path) -> set[int]:
    return {json.loads(line)["sysid"] for line in path.read_text().splitlines()
            if line.startswith("{")}


@pytest.mark.protocol
def test_a_local_swarm_is_reached_through_the_users_zenoh_config_and_listen_endpoint(
        tmp_path: Path, configs_dir: Path) -> None:
    from_file, from_flag = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    base = json5(tmp_path, "mine.json5", f'{{ listen: {{ endpoints: ["{from_file}"] }} }}')
    sitl = subprocess.Popen(
        swarm_bridge_cmd("sitl", "--config", str(configs_dir / "aggregation.toml"), "--n", "2",
                         "--duration", "5", "--workers", "1", "--swarm", "alpha",
                         "--zenoh-config", str(base), "--zenoh-listen", from_flag,
                         "--out", str(tmp_path / "run"), "--no-live"),
        env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    monitors = {}
    try:
        for name, endpoint in (("file", from_file), ("flag", from_flag)):
            out = tmp_path / f"monitor-{name}.jsonl"
            with out.open("w") as fh:
                monitors[out] = subprocess.Popen(
                    swarm_bridge_cmd("monitor", "--json", "--swarm", "alpha",
                                     "--zenoh-connect", endpoint, "--duration", "180"),
                    env=subprocess_env(), stdout=fh, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 180.0
        while (time.monotonic() < deadline and sitl.poll() is None
               and not all(seen_sysids(out) == {1, 2} for out in monitors)):
            time.sleep(0.5)
        assert all(seen_sysids(out) == {1, 2} for out in monitors), \
            {out.name: out.read_text()[-500:] for out in monitors}
        output, _ = sitl.communicate(timeout=180)
        assert sitl.returncode == 0, output[-3000:]
    finally:
        for proc in [sitl, *monitors.values()]:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)


def test_workers_join_the_run_without_the_users_file_unless_the_run_is_joined(
        tmp_path: Path, configs_dir: Path) -> None:
    mine = json5(tmp_path, "mine.json5", '{ mode: "client" }')
    spec = {"config": str(configs_dir / "aggregation.toml"),
            "overrides": {"zenoh.config": str(mine), "swarm.id": "alpha"}}
    own = hosted_config({**spec, "router": "tcp/127.0.0.1:7000"})
    assert (own.zenoh.mode, own.zenoh.config, own.zenoh.connect) == (
        "client", "", ("tcp/127.0.0.1:7000",))
    assert own.swarm.id == "alpha"
    joined = hosted_config({**spec, "router": "tcp/10.0.0.1:7447", "zenoh_config": str(mine)})
    assert (joined.zenoh.config, joined.zenoh.connect) == (str(mine), ("tcp/10.0.0.1:7447",))
    secure = hosted_config({**spec, "router": "", "zenoh_config": str(mine)})
    assert (secure.zenoh.config, secure.zenoh.connect) == (str(mine), ())
