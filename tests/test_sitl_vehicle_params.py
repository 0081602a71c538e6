"""``sitl.vehicle_params`` names checked against vehicle-sim itself before a run launches."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarm_bridge.config import load_config
from swarm_bridge.errors import ConfigError
from swarm_bridge.sitl.run import SitlRun
from swarm_bridge.sitl.vehicle_params import check_vehicle_params, vehicle_param_names

pytestmark = pytest.mark.protocol  # asks a vehicle-sim subprocess


def test_names_come_from_vehicle_sim() -> None:
    ardupilot, px4 = vehicle_param_names("ardupilot"), vehicle_param_names("px4")
    assert {"SIM_DRAG", "GUID_OPTIONS"} <= ardupilot and "GUID_OPTIONS" not in px4
    assert "MPC_XY_VEL_MAX" in px4


def test_unknown_name_is_a_config_error_naming_file_key_and_item() -> None:
    check_vehicle_params(["sim_drag=0", "SIM_ACC_TC=0.02"], ["ardupilot", "px4"], "c.toml")
    with pytest.raises(ConfigError) as info:
        check_vehicle_params(["SIM_DRAG=0", "SIM_DRGA=0"], ["ardupilot"], "c.toml")
    assert str(info.value).startswith("c.toml: sitl.vehicle_params: expected NAME=VALUE with "
                                      "NAME a parameter of the ardupilot vehicle")
    assert info.value.got == "SIM_DRGA=0"
    with pytest.raises(ConfigError, match="px4 vehicle"):  # mixed: each flavour must know it
        check_vehicle_params(["GUID_OPTIONS=0"], ["ardupilot", "px4"], "c.toml")


def test_sitl_run_refuses_before_launching_anything(tmp_path: Path) -> None:
    overrides = {"swarm.n": 2, "sitl.vehicle_params": ["SIM_DRGA=0"]}
    config = load_config(None, overrides)
    run = SitlRun(config, Path("swarm.toml"), overrides, np.array([1, 2]), np.zeros((2, 4)),
                  tmp_path / "out", seed=None, live=False)
    with pytest.raises(ConfigError) as info:
        run.run()
    assert str(info.value).startswith("command line: sitl.vehicle_params")
    assert not run.children and not (tmp_path / "out").exists()
