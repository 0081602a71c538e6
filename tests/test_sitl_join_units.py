"""The parts of a swarm flown by several ``sitl --join`` runs: numbering, draw, options."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from share_util import free_port, listen_config, wait_until

from swarm_bridge.cli import main
from swarm_bridge.config import load_config
from swarm_bridge.errors import ConfigError
from swarm_bridge.scenario import draw_initial
from swarm_bridge.share.session import open_session
from swarm_bridge.sitl.live import WorkerTelemetry

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "aggregation.toml"


def test_parts_drawn_with_one_seed_are_the_draw_of_the_whole_swarm() -> None:
    whole_ids, whole = draw_initial(load_config(CONFIG, {"swarm.n": 7}))
    first_ids, first = draw_initial(load_config(CONFIG, {"swarm.n": 3}))
    second_ids, second = draw_initial(load_config(CONFIG, {"swarm.n": 4}), sysid_base=4)
    assert list(first_ids) == [1, 2, 3] and list(second_ids) == [4, 5, 6, 7]
    np.testing.assert_array_equal(np.concatenate([first_ids, second_ids]), whole_ids)
    np.testing.assert_array_equal(np.concatenate([first, second]), whole)


@pytest.mark.parametrize(("overrides", "key"), [
    ({"sitl.join": "tcp/10.0.0.1"}, "sitl.join"),
    ({"sitl.join": "10.0.0.1:7447"}, "sitl.join"),
    ({"sitl.sysid_base": 0}, "sitl.sysid_base"),
    ({"sitl.sysid_base": 250, "swarm.n": 10}, "sitl.sysid_base"),
])
def test_a_bad_join_endpoint_or_first_sysid_is_refused_by_name(overrides: dict,
                                                                key: str) -> None:
    with pytest.raises(ConfigError, match=key):
        load_config(CONFIG, overrides)


def test_join_options_load() -> None:
    config = load_config(CONFIG, {"sitl.join": "tcp/10.0.0.1:7447", "sitl.sysid_base": 246,
                                  "swarm.n": 10})
    assert config.sitl.join == "tcp/10.0.0.1:7447" and config.sitl.sysid_base == 246


@pytest.mark.protocol
def test_worker_telemetry_keeps_the_parts_worker_0_apart() -> None:
    key = "swarm/t/sitl/worker/0"
    with open_session(listen_config(free_port())) as session:
        telemetry = WorkerTelemetry(session, "swarm/t/sitl/worker/*")
        try:
            for payload in ('{"worker": 0, "agents": [{"sysid": 1, "phase": "READY"}]}',
                            '{"worker": 0, "agents": [{"sysid": 4, "phase": "FLOCKING"}]}',
                            '{"worker": 0, "agents": "garbage"}', "not json"):
                session.put(key, payload)
            wait_until(lambda: len(telemetry.agent_phases()) == 2, 10.0)
            assert telemetry.agent_phases() == {1: "READY", 4: "FLOCKING"}
        finally:
            telemetry.close()


@pytest.mark.parametrize(("extra", "message"), [
    (["--sysid-base", "1"], "--sysid-base: expected the first sysid of"),
    (["--join", "127.0.0.1:7447"], "sitl.join: expected a Zenoh endpoint"),
    (["--sysid-base", "254"], "sitl.sysid_base: expected a first sysid that leaves room"),
])
def test_sitl_refuses_bad_join_options_before_starting_anything(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str],
        message: str) -> None:
    initial = tmp_path / "part.csv"
    initial.write_text("sysid,x,y,vx,vy\n4,0,0,0,0\n5,0,14,0,0\n6,14,0,0,0\n")
    out = tmp_path / "out"
    assert main(["sitl", "--config", str(CONFIG), "--initial", str(initial), "--out", str(out),
                 *extra]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()
