"""Which telemetry is sent when: the flavours' default stream sets and the scheduler.

ArduPilot streams in groups whose rates are the SR0_* parameters (0 by default: a GCS
asks with REQUEST_DATA_STREAM); PX4 streams a fixed default set that depends on the
link's mode (MAV_0_MODE: onboard, the agent's link on the SITL, by default; or normal).
A boot-time rate (``vehicle-sim --stream NAME=HZ``, as a PX4 startup script's ``mavlink
stream -s NAME -r HZ``) replaces the flavour's default of one message, and
MAV_CMD_SET_MESSAGE_INTERVAL overrides one message on top of all that (its "default"
returns to the boot-time rate).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable
from operator import itemgetter
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

M = mavlink

# ArduPilot REQUEST_DATA_STREAM groups -> (SR0_ parameter, message ids)
AP_STREAM_GROUPS: dict[int, tuple[str, tuple[int, ...]]] = {
    M.MAV_DATA_STREAM_RAW_SENSORS: ("SR0_RAW_SENS", ()),
    # Copter's STREAM_EXTENDED_STATUS_msgs: no EXTENDED_SYS_STATE, no POSITION_TARGET_LOCAL_NED
    # (sent when asked for with SET_MESSAGE_INTERVAL; checked against ArduCopter 4.7 SITL)
    M.MAV_DATA_STREAM_EXTENDED_STATUS: ("SR0_EXT_STAT", (
        M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_GPS_RAW_INT,
        M.MAVLINK_MSG_ID_MISSION_CURRENT)),
    M.MAV_DATA_STREAM_RC_CHANNELS: ("SR0_RC_CHAN", (M.MAVLINK_MSG_ID_RC_CHANNELS,)),
    M.MAV_DATA_STREAM_RAW_CONTROLLER: ("SR0_RAW_CTRL", ()),
    M.MAV_DATA_STREAM_POSITION: ("SR0_POSITION", (
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)),
    M.MAV_DATA_STREAM_EXTRA1: ("SR0_EXTRA1", (M.MAVLINK_MSG_ID_ATTITUDE,)),
    M.MAV_DATA_STREAM_EXTRA2: ("SR0_EXTRA2", (M.MAVLINK_MSG_ID_VFR_HUD,)),
    M.MAV_DATA_STREAM_EXTRA3: ("SR0_EXTRA3", (
        M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_SYSTEM_TIME,
        M.MAVLINK_MSG_ID_EKF_STATUS_REPORT)),
}

# ArduPilot's HEARTBEAT goes out at 1 Hz whatever the stream rates
AP_HEARTBEAT_INTERVAL = 1.0  # s

# PX4's default stream set of a normal-mode link (Hz; mavlink_main.cpp MAVLINK_MODE_NORMAL,
# a ground station's link: the SITL's GCS port 18570 + i)
PX4_NORMAL_RATES: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 15.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 1.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 1.5,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_RC_CHANNELS: 5.0,
}

# PX4's default stream set of an onboard-mode link (Hz; mavlink_main.cpp
# MAVLINK_MODE_ONBOARD), the messages the simulator has: the link the SITL gives companion
# computers and APIs (``mavlink start ... -m onboard -o 14540 + i``), which the agent and
# MAVSDK use. Measured on the shared PX4 v1.16 SIH at 0.94 of these rates (ATTITUDE 93.9
# Hz, GLOBAL_POSITION_INT 47.0, LOCAL_POSITION_NED 28.2, VFR_HUD 9.4, SYS_STATUS 4.7, ...);
# its GPS_RAW_INT goes out with each GPS fix (7.5 Hz), HOME_POSITION and BATTERY_STATUS
# at 0.45; no RC_CHANNELS (no RC input) and no GPS_GLOBAL_ORIGIN stream.
PX4_ONBOARD_RATES: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 8.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 100.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 10.0,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
}

# the PX4 link modes (MAV_0_MODE) the simulator streams as
PX4_MODE_NORMAL, PX4_MODE_ONBOARD = 0, 2
PX4_MODE_RATES = {PX4_MODE_NORMAL: PX4_NORMAL_RATES, PX4_MODE_ONBOARD: PX4_ONBOARD_RATES}
PX4_DEFAULT_RATES = PX4_ONBOARD_RATES
"""The set a PX4 vehicle streams by default (MAV_0_MODE 2)."""

# sent on request only, never as a stream
NOT_STREAMED = frozenset({M.MAVLINK_MSG_ID_AUTOPILOT_VERSION})

MIN_INTERVAL = 0.001  # s: the fastest a SET_MESSAGE_INTERVAL stream runs
MAX_RATE = 1.0 / MIN_INTERVAL  # Hz
_RANK = itemgetter(1)


class StreamScheduler:
    """Per-message intervals (s, 0 = off) and next due times, and the loop that sends.

    ``senders`` maps message id -> encoder; ``defaults`` gives the flavour's intervals
    (it is asked again on every :meth:`reset`, after a stream-rate parameter changed);
    ``boot`` are the intervals set by :meth:`set_boot_rate` on top of them. The streams
    wait in a heap by due time; the messages due at one :meth:`service` go out in the
    order of :attr:`intervals`.
    """

    def __init__(self, senders: dict[int, Callable[[], None]],
                 defaults: Callable[[], dict[int, float]], now: float) -> None:
        self.senders = senders
        self.defaults = defaults
        self.intervals: dict[int, float] = {}
        self.boot: dict[int, float] = {}
        self.overrides: dict[int, float] = {}
        self._heap: list[list[Any]] = []  # [due s, rank, message id, interval s]
        self.pushed: list[int] = []
        """Messages to send once at the next :meth:`service`, outside their schedule."""
        self._old_intervals: dict[int, float] = {}
        self._next_any = now
        self.reset(now)

    def reset(self, now: float) -> None:
        """Recompute every interval; streams whose rate did not change keep their phase."""
        intervals = self.defaults()
        intervals.update(self.boot)
        intervals.update(self.overrides)
        self.intervals = intervals
        old = self.next_due
        old_iv = self._old_intervals
        self._heap = [[old[mid] if mid in old and old_iv.get(mid) == iv else now, rank, mid, iv]
                      for rank, (mid, iv) in enumerate(intervals.items()) if iv > 0]
        heapq.heapify(self._heap)
        self._old_intervals = dict(intervals)
        self._next_any = now

    @property
    def next_due(self) -> dict[int, float]:
        """Clock time (s) each streamed message is next due at."""
        return {item[2]: item[0] for item in self._heap}

    def streamable(self, msg_id: int) -> bool:
        """``msg_id`` can be streamed (it has an encoder and is not request-only)."""
        return msg_id in self.senders and msg_id not in NOT_STREAMED

    def set_boot_rate(self, msg_id: int, rate: float, now: float) -> bool:
        """Make ``rate`` (Hz, 0 off, at most :data:`MAX_RATE`) the default of ``msg_id``.
        False for a message that cannot be streamed."""
        if not self.streamable(msg_id):
            return False
        self.boot[msg_id] = 1.0 / rate if rate > 0 else 0.0
        self.reset(now)
        return True

    def set_interval(self, msg_id: int, interval_us: float, now: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL: ``interval_us`` -1 off, 0 default, else µs.
        False for a message that cannot be streamed."""
        if not self.streamable(msg_id):
            return False
        if interval_us == 0:
            self.overrides.pop(msg_id, None)
        elif interval_us < 0:
            self.overrides[msg_id] = 0.0
        else:
            self.overrides[msg_id] = max(interval_us * 1e-6, MIN_INTERVAL)
        self.reset(now)
        return True

    @property
    def next_send(self) -> float:
        """Clock time (s) before which :meth:`service` sends nothing."""
        return self._next_any

    def interval(self, msg_id: int) -> float:
        """Current interval of ``msg_id`` (s, 0 = not streamed)."""
        return self.intervals.get(msg_id, 0.0)

    def push(self, msg_id: int) -> None:
        """Send ``msg_id`` once at the next :meth:`service` without moving its schedule
        (ArduPilot's ``gcs().send_message``, as after a mode change)."""
        if msg_id not in self.pushed:
            self.pushed.append(msg_id)
        self._next_any = -math.inf

    def service(self, now: float) -> None:
        """Send every pushed message, then every message that is due at ``now``."""
        if now < self._next_any:
            return
        if self.pushed:
            pushed, self.pushed = self.pushed, []
            for mid in pushed:
                self.senders[mid]()
        heap = self._heap
        if heap and heap[0][0] <= now:
            due = [heapq.heappop(heap)]
            while heap and heap[0][0] <= now:
                due.append(heapq.heappop(heap))
            if len(due) > 1:
                due.sort(key=_RANK)
            senders = self.senders
            for item in due:
                iv = item[3]
                t = item[0] + iv
                item[0] = t if t >= now else now + iv
                heapq.heappush(heap, item)
                senders[item[2]]()
        nxt = now + 1.0
        self._next_any = heap[0][0] if heap and heap[0][0] < nxt else nxt
