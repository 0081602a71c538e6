"""A pilot takes over from the agent through the sticks, not through a mode command:
ArduPilot's mode channel in RC_CHANNELS_OVERRIDE, PX4's MANUAL_CONTROL stick override."""

from __future__ import annotations

import time

import pytest
from agent_support import agent_config, drive, fleet
from pymavlink import mavutil

from swarm_bridge.agent.agent import Agent, AgentPhase
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.params import ZenohConfig
from swarm_bridge.share.session import open_session

pytestmark = pytest.mark.protocol

ALT = 5.0  # m
LOITER = 5  # ArduCopter mode number
KEEP = 65535  # RC_CHANNELS_OVERRIDE: leave the channel alone


def _take_over(gcs: mavutil.mavfile, flavour: str, sysid: int) -> None:
    if flavour == "ardupilot":  # the mode switch to position 6 (FLTMODE6 = LOITER)
        gcs.mav.rc_channels_override_send(sysid, 1, KEEP, KEEP, KEEP, KEEP, 1900,
                                          *([KEEP] * 13))
    else:  # full right roll stick
        gcs.mav.manual_control_send(sysid, 0, 900, 500, 0, 0)


@pytest.mark.parametrize("flavour,params,mode", [
    ("ardupilot", {"FLTMODE6": LOITER}, "LOITER"),
    ("px4", {"COM_RC_OVERRIDE": 3}, "POSCTL"),
])
def test_sticks_put_the_agent_in_pilot_phase(flavour: str, params: dict[str, float],
                                             mode: str) -> None:
    session = open_session(ZenohConfig())
    bus = SwarmBus(session, "sticks")
    with fleet(flavour, sysid_base=9, params=params) as sim:
        agent = Agent.connect(agent_config(**{"swarm.altitude": ALT}),
                      f"udpout:127.0.0.1:{sim.port(0)}", bus)
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{sim.port(0)}",
                                         source_system=255, source_component=190)
        try:
            drive([agent], lambda: agent.phase is AgentPhase.READY, 60.0, "airborne")
            drive([agent], lambda: agent.stats.setpoints_sent > 10, 5.0)
            gcs.mav.heartbeat_send(6, 8, 0, 0, 0)  # MAV_TYPE_GCS: the vehicle learns the peer
            # its answer (MAVLink 2) switches pymavlink's encoder to MAVLink 2, which
            # RC_CHANNELS_OVERRIDE's 18 channels need
            assert gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=10) is not None
            _take_over(gcs, flavour, 9)
            drive([agent], lambda: agent.phase is AgentPhase.PILOT, 10.0, "pilot phase")
            sent = agent.link.stats.sent_setpoints
            t0 = time.monotonic()
            drive([agent], lambda: time.monotonic() - t0 > 1.0, 5.0)
            assert agent.link.stats.sent_setpoints == sent
            assert sim.call(lambda: sim.vehicle(9).mode_name) == mode
            assert agent.link.armed
        finally:
            gcs.close()
            agent.shutdown()
            bus.close()
            session.close()
