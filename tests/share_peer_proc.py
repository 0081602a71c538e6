"""A swarm member in its own process, for the tests that kill or freeze it.

Usage: python share_peer_proc.py PORT SYSID LEASE_S [SWARM [MODE]]
Connects to tcp/127.0.0.1:PORT, joins as SYSID, publishes its state at 20 Hz, and prints
``ready`` once the first state is out. Runs until killed.
"""

from __future__ import annotations

import sys
import time

from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.codec import Flavour, StateRecord, StatusFlags
from swarm_bridge.share.params import ZenohConfig
from swarm_bridge.share.session import open_session


def main() -> None:
    port, sysid, lease = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
    swarm = sys.argv[4] if len(sys.argv) > 4 else "test"
    mode = sys.argv[5] if len(sys.argv) > 5 else "peer"
    zcfg = ZenohConfig(mode=mode, connect=(f"tcp/127.0.0.1:{port}",), lease=lease)
    with open_session(zcfg) as session, SwarmBus(session, swarm) as bus:
        member = bus.member(sysid)
        seq = 0
        while True:
            member.publish(StateRecord(sysid, seq, time.time(), (float(seq), 0.0, 10.0),
                                       (1.0, 0.0, 0.0), StatusFlags.ARMED, Flavour.PX4,
                                       "OFFBOARD"))
            if seq == 0:
                print("ready", flush=True)
            seq += 1
            time.sleep(0.05)


if __name__ == "__main__":
    main()
