"""Tlogs of firmware vehicles: a ground station's second link to each, recorded.

vehicle-sim writes its vehicles' tlogs itself; real firmware does not, so for ``sitl
--vehicles arducopter|px4`` the orchestrator opens each vehicle's observer link (a second
MAVLink port beside the agent's) and records everything the vehicle sends on it, from
before take-off until after the agents left the vehicles safe. Requested streams: the
heartbeat comes anyway; GLOBAL_POSITION_INT and EXTENDED_SYS_STATE are asked for.
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.link import ConnectError, MavlinkLink

log = logging.getLogger("swarm_bridge.sitl")

POLL_PERIOD = 0.02
"""s between two reads of every tapped link."""
STREAM_RATE = 5.0
"""Hz of the position and landed-state streams asked for on the tap."""
RETRY = 1.0
"""s between two attempts to open a tap that could not be opened."""


class TlogTaps:
    """One thread reading a recorded observer link per vehicle; :meth:`close` ends it.

    A link that cannot be opened yet (ArduCopter opens SERIAL1 only once its agent is
    connected on SERIAL0) is tried again every :data:`RETRY` s by the thread.
    """

    def __init__(self, vehicles: list[tuple[int, str]], folder: Path) -> None:
        """``vehicles``: (sysid, observer connection string) each; tlogs go to
        ``folder/vehicle_<sysid>.tlog`` (vehicle-sim's names)."""
        folder.mkdir(parents=True, exist_ok=True)
        self.folder = folder
        self.vehicles = list(vehicles)
        self.links: dict[int, MavlinkLink] = {}
        self._next_try = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="tlog-taps", daemon=True)
        self._thread.start()

    def _open_missing(self) -> None:
        now = time.monotonic()
        if now < self._next_try:
            return
        self._next_try = now + RETRY
        for sysid, connection in self.vehicles:
            if sysid in self.links or self._stop.is_set():
                continue
            try:
                self.links[sysid] = MavlinkLink(connection, sysid=sysid,
                                                tlog=self.folder / f"vehicle_{sysid}.tlog")
            except ConnectError as exc:
                log.debug("tlog tap on %s not open yet: %s", connection, exc)

    def _run(self) -> None:
        asked: set[int] = set()
        while not self._stop.wait(POLL_PERIOD):
            if len(self.links) < len(self.vehicles):
                self._open_missing()
            for sysid, link in list(self.links.items()):
                link.poll()
                if sysid not in asked and link.sysid is not None:
                    asked.add(sysid)
                    for message in (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE):
                        link.request_interval(message, STREAM_RATE)  # a refusal is harmless

    def close(self) -> None:
        """Stop reading and close every link (and its tlog)."""
        self._stop.set()
        self._thread.join(timeout=10.0)
        for link in self.links.values():
            link.close()
