"""``bench conformance`` against the real firmware (ArduCopter SITL, PX4 SIH from
``shared/`` or ``SWARM_BRIDGE_ARDUCOPTER`` / ``SWARM_BRIDGE_PX4``; skipped where absent):
one boot per firmware, the same exchange with vehicle_sim's flavour at the same time, and
no difference beyond the README's list (``conformance.KNOWN_DIFFERENCES``)."""

from __future__ import annotations

from pathlib import Path

import pytest

from swarm_bridge.bench import conformance as conf
from swarm_bridge.sitl.firmware import ARDUCOPTER, PX4, missing_reason

pytestmark = [pytest.mark.firmware, pytest.mark.protocol]


@pytest.mark.parametrize("kind", [ARDUCOPTER, PX4])
def test_vehicle_sim_answers_the_exchange_as_the_firmware(kind: str, tmp_path: Path) -> None:
    reason = missing_reason(kind)
    if reason is not None:
        pytest.skip(reason)
    firmware, sim = conf.compare(kind, tmp_path)
    differences = conf.diff(kind, firmware, sim)
    new = conf.unexplained(differences)
    steps = "\n".join(f"{d.step}: firmware {firmware.get(d.step)} | vehicle_sim {sim.get(d.step)}"
                      for d in new)
    assert not new, f"{conf.format_report(kind, differences)}\n{steps}"
    for transcript in (firmware, sim):  # the whole script ran on both, flight included
        assert transcript["NAV_TAKEOFF armed"]["climbs"], transcript["NAV_TAKEOFF armed"]
        assert transcript["velocity setpoint north"]["moves_north"]
