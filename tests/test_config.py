"""Configuration loading: defaults, shipped files, and every kind of bad value."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarm_bridge.config import load_config
from swarm_bridge.errors import ConfigError
from swarm_bridge.flock.params import weight_matrix


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "c.toml"
    path.write_text(text)
    return path


def test_shipped_configs_load(configs_dir: Path) -> None:
    agg = load_config(configs_dir / "aggregation.toml")
    nav = load_config(configs_dir / "navigation.toml")
    assert (agg.flock.d, agg.flock.c, agg.flock.b, agg.swarm.n) == (12.0, 30.0, 80.0, 10)
    assert agg.flock.strategy == "average" and agg.flock.destination is None
    assert nav.flock.destination == (40.0, 40.0)
    assert agg.scenario.square == (-60.0, 60.0)


def test_weights_accept_number_diagonal_and_matrix(tmp_path: Path) -> None:
    cfg = load_config(write(tmp_path, "[flock]\nQ = [1, 2, 3, 4]\nR = [[2, 0], [0, 2]]\n"))
    np.testing.assert_allclose(weight_matrix(cfg.flock.Q, 4), np.diag([1, 2, 3, 4]))
    np.testing.assert_allclose(weight_matrix(cfg.flock.R, 2), 2 * np.eye(2))
    assert load_config(write(tmp_path, '[flock]\nmax_accel = "inf"\n')).flock.max_accel == np.inf


@pytest.mark.parametrize(("text", "key", "expected"), [
    ("[flok]\nd = 1\n", "flok", "a section among"),
    ("[flock]\nspacing = 12\n", "flock.spacing", "a key among"),
    ('[flock]\nd = "twelve"\n', "flock.d", "a number"),
    ("[swarm]\nn = 2.5\n", "swarm.n", "an integer"),
    ("[flock]\naggregation = 1\n", "flock.aggregation", "true or false"),
    ("[flock]\nd = 30\n", "flock.d", "d < c"),
    ("[flock]\nd = 40\nc = 90\n", "flock.c", "c < b"),
    ("[flock]\nd = -1\n", "flock.d", "a finite distance > 0"),
    ("[flock]\nQ = [1, -1, 1, 1]\n", "flock.Q", "positive definite"),
    ("[flock]\nQ = [[1, 2], [0, 1]]\n", "flock.Q", "4 diagonal values or a 4x4"),
    ("[flock]\nR = [[1, 2], [0, 1]]\n", "flock.R", "symmetric"),
    ("[flock]\nR = [[0, 0], [0, 0]]\n", "flock.R", "positive definite"),
    ("[swarm]\nn = 0\n", "swarm.n", ">= 1"),
    ("[swarm]\ndim = 4\n", "swarm.dim", "2 or 3"),
    ("[sim]\ndt = 0\n", "sim.dt", "0 < dt <= 0.01"),
    ("[sim]\ndt = 0.05\n", "sim.dt", "0 < dt <= 0.01"),
    ("[sim]\nduration = -3\n", "sim.duration", "> 0"),
    ('[sim]\nintegration = "euler"\n', "sim.integration", "one of hold, rk4"),
    ("[flock]\ndestination = [1, 2, 3]\n", "flock.destination", "2 numbers"),
    ('[flock]\nstrategy = "nope"\n', "flock.strategy", "one of"),
    ("[flock]\nmax_accel = 0\n", "flock.max_accel", "> 0"),
    ("[scenario]\nsquare = [5, -5]\n", "scenario.square", "lo < hi"),
])
def test_bad_values_name_file_key_and_expectation(tmp_path: Path, text: str, key: str,
                                                  expected: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert message.startswith(str(path))
    assert info.value.key == key
    assert expected in message


def test_bad_toml_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="valid TOML"):
        load_config(write(tmp_path, "[flock\n"))
    with pytest.raises(ConfigError, match="an existing TOML file"):
        load_config(tmp_path / "absent.toml")


def test_overrides_win_and_are_validated_as_command_line(configs_dir: Path) -> None:
    cfg = load_config(configs_dir / "aggregation.toml", {"swarm.n": 3, "sim.duration": None})
    assert cfg.swarm.n == 3 and cfg.sim.duration == 60.0
    with pytest.raises(ConfigError) as info:
        load_config(configs_dir / "aggregation.toml", {"swarm.n": 0})
    assert str(info.value).startswith("command line: swarm.n")


@pytest.mark.parametrize(("text", "key", "expected"), [
    ("[swarm]\naltitude = -5\n", "swarm.altitude", "an altitude > 0 m"),
    ("[swarm]\naltitude = 0\n", "swarm.altitude", "an altitude > 0 m"),
    ("[swarm]\naltitude = inf\n", "swarm.altitude", "an altitude > 0 m"),
    ('[swarm]\naltitude = "inf"\n', "swarm.altitude", "an altitude > 0 m"),
    ("[swarm]\norigin = [48.8, 2.3, inf]\n", "swarm.origin", "finite alt"),
    ("[swarm]\norigin = [48.8, 2.3, nan]\n", "swarm.origin", "finite alt"),
    ("[flock]\nd = nan\n", "flock.d", "a finite distance > 0"),
    ('[flock]\nQ = "none"\n', "flock.Q", "a number, a diagonal list or a square matrix"),
    ('[flock]\ndestination = "none"\n', "flock.destination", "a list"),
    ("[flock]\nQ = [1, [2]]\n", "flock.Q", "a number, a diagonal list or a square matrix"),
    ('[sitl]\nvehicle_params = ["SIM_DRAG"]\n', "sitl.vehicle_params", "NAME=VALUE"),
    ('[sitl]\nvehicle_params = ["SIM_DRAG=inf"]\n', "sitl.vehicle_params", "finite values"),
    ('[agent]\nstart = "later"\n', "agent.start", "one of command, immediately"),
    ('[swarm]\nid = "a/b"\n', "swarm.id", "without / * $ ? #"),
    ("[swarm]\nseed = -1\n", "swarm.seed", ">= 0"),
])
def test_gaps_of_issue_12_are_refused(tmp_path: Path, text: str, key: str,
                                      expected: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(write(tmp_path, text))
    assert info.value.key == key
    assert expected in str(info.value)


def test_messages_name_file_key_expectation_and_value(tmp_path: Path) -> None:
    path = write(tmp_path, "[flock]\nd = 40\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert str(info.value) == f"{path}: flock.d: expected d < c (c = 30.0) (got 40.0)"
    with pytest.raises(ConfigError) as info:
        load_config(None, {"swarm.origin": [95, 0, 0]})
    assert str(info.value) == ("command line: swarm.origin: expected [lat in -90..90, "
                               "lon in -180..180, finite alt] (got [95.0, 0.0, 0.0])")
    with pytest.raises(ConfigError) as info:
        load_config(None, {"sitl.vehicle_params": ["SIM_DRAG=0", "oops"]})
    assert info.value.got == "oops"
    with pytest.raises(ConfigError) as info:
        load_config(None, {"agent.spacing": 1})
    assert str(info.value).startswith("command line: agent.spacing: expected a key among "
                                      "age_margin, alt_kd, alt_kp,")


def test_integers_and_inf_strings_become_floats() -> None:
    cfg = load_config(None, {"flock.d": 10, "safety.speed_limit": "Infinity",
                             "sitl.vehicle_params": ["sim_drag = 0", "SIM_ACC_TC=2e-2"]})
    assert isinstance(cfg.flock.d, float) and cfg.flock.d == 10.0
    assert cfg.safety.speed_limit == np.inf
    assert cfg.sitl.vehicle_params == ("sim_drag = 0", "SIM_ACC_TC=2e-2")


def test_mavlink_signing_key(tmp_path):
    import mavsign

    assert load_config(None).mavlink.signing_key == ""
    key = tmp_path / "m.key"
    mavsign.write_key(key, mavsign.new_key())
    conf = tmp_path / "c.toml"
    conf.write_text(f'[mavlink]\nsigning_key = "{key}"\n')
    assert load_config(conf).mavlink.signing_key == str(key)
    key.write_text("not a key\n")
    with pytest.raises(ConfigError, match=r"mavlink\.signing_key.*64 hex"):
        load_config(conf)
    with pytest.raises(ConfigError, match=r"mavlink\.signing_key"):
        load_config(None, {"mavlink.signing_key": str(tmp_path / "missing.key")})
    conf.write_text('[mavlink]\nsigning_keys = "x"\n')
    with pytest.raises(ConfigError, match="signing_keys"):
        load_config(conf)
