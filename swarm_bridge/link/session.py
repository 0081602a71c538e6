"""A non-blocking MAVLink session with one autopilot.

:class:`MavlinkLink` opens any pymavlink connection string (``udpout:HOST:PORT``,
``udpin:HOST:PORT`` (cannot send until it hears a packet), ``tcp:HOST:PORT``,
``tcpin:HOST:PORT``, a serial ``/dev/ttyACM0,921600``), sends a companion HEARTBEAT at
1 Hz (MAV_TYPE_ONBOARD_CONTROLLER, component 191), locks onto the autopilot's heartbeat
(component 1; GCS and companion heartbeats are ignored), detects the flavour, and keeps
the latest telemetry. Messages stamped with ``time_boot_ms`` go through a
:class:`~swarm_bridge.link.boot_clock.BootClock`: a duplicated or reordered one (not newer
than the last of its type) is dropped (stale fixes counted in ``stats.stale_fixes``), and a
boot clock that restarts is a reboot (:attr:`MavlinkLink.reboots`, logged).

Everything is driven by :meth:`MavlinkLink.poll`, which never blocks: it drains the
socket (``recv_match(blocking=False)``; on UDP, the datagrams of the messages received at
rate are decoded by :mod:`swarm_bridge.link.light` instead, with pymavlink for the rest),
matches COMMAND_ACK and PARAM_VALUE to the pending requests, and retries or times them
out. Commands return a
:class:`PendingCommand`; a refused ack becomes :class:`CommandRejected`. The blocking
helpers (:meth:`MavlinkLink.wait`, :meth:`MavlinkLink.wait_heartbeat`) are for scripts
and tests; the agent only polls.

Frames: setpoints are accelerations in MAVLink's LOCAL_NED frame (m/s^2, x north,
y east, z down); telemetry is converted to SI by :mod:`swarm_bridge.frames`.
"""

from __future__ import annotations

import logging
import math
import os
import socket
import struct
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

import mavsign
from mavsign.framing import FrameWriter
from swarm_bridge.frames import GlobalFix, global_position_values
from swarm_bridge.link import modes
from swarm_bridge.link.boot_clock import BootClock, Stamp
from swarm_bridge.link.errors import (
    CommandRejected,
    CommandTimeout,
    ConnectError,
    LinkError,
    ParamError,
    command_name,
)
from swarm_bridge.link.health import HEALTH_MESSAGES, VehicleHealth
from swarm_bridge.link.light import decode_datagram
from swarm_bridge.link.velocity import FixVelocity

log = logging.getLogger("swarm_bridge.link")

ACCEL_TYPE_MASK = 3135
"""SET_POSITION_TARGET_*.type_mask that uses only afx, afy, afz (0x0C3F)."""
POSITION_TARGET_TYPE_MASK = 3072
"""SET_POSITION_TARGET_*.type_mask that uses position, velocity and acceleration (0x0C00)."""
VELOCITY_TYPE_MASK = 3527
"""SET_POSITION_TARGET_*.type_mask that uses only vx, vy, vz (0x0DC7)."""
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_GLOBAL_INT = 5
COMPANION_COMPONENT = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
SIGNING_LINK_ID = 0
"""The link id in our signatures: with our (sysid, component) the vehicle's replay stream."""
AUTOPILOT_COMPONENT = 1  # MAV_COMP_ID_AUTOPILOT1
_NOT_VEHICLE_TYPES = frozenset({
    mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_TYPE_GIMBAL,
    mavlink.MAV_TYPE_ADSB, mavlink.MAV_TYPE_CAMERA, mavlink.MAV_TYPE_ANTENNA_TRACKER,
})
_FINAL_WAIT_IN_PROGRESS = 30.0  # s an IN_PROGRESS command may take before its final ack
_MAX_MESSAGES_PER_POLL = 2000
_UDP_MAX_PACKET_LEN = mavutil.UDP_MAX_PACKET_LEN
_CLOCK_DRIFT = 2e-4  # s/s by which the autopilot clock offset estimate may relax
_LOCAL_NED_MESSAGE = mavlink.MAVLink_set_position_target_local_ned_message
_LOCAL_NED = struct.Struct(_LOCAL_NED_MESSAGE.unpacker.format)
"""SET_POSITION_TARGET_LOCAL_NED's payload in wire order: time_boot_ms, x, y, z, vx, vy, vz,
afx, afy, afz, yaw, yaw_rate, type_mask, target_system, target_component,
coordinate_frame (``ordered_fieldnames``: the largest types first; the frames are checked
against pymavlink's own packing in ``tests/test_link_setpoint_frames.py``)."""
_BOOT_STAMPED = frozenset({"GLOBAL_POSITION_INT", "SYSTEM_TIME", "ATTITUDE",
                           "LOCAL_POSITION_NED"})
"""Streamed messages whose ``time_boot_ms`` the link watches (:mod:`.boot_clock`)."""


def _speak_mavlink2(master: Any) -> None:
    """Make ``master`` send and parse MAVLink 2 (as MAVProxy ``--mav20``) without touching
    the process environment (pymavlink's own switch sets ``MAVLINK20`` in it)."""
    old = master.mav
    master.mav = mavlink.MAVLink(master, srcSystem=master.source_system,
                                 srcComponent=master.source_component)
    master.mav.robust_parsing = old.robust_parsing
    master.WIRE_PROTOCOL_VERSION = mavlink.WIRE_PROTOCOL_VERSION


class _Outcome:
    """The end of a pending request: ``done``, and ``error`` when it failed."""

    done: bool
    error: LinkError | None

    @property
    def ok(self) -> bool:
        """Completed without an error (accepted by the vehicle)."""
        return self.done and self.error is None

    def check(self) -> None:
        """Raise the request's error, if it failed."""
        if self.error is not None:
            raise self.error


@dataclass
class PendingCommand(_Outcome):
    """A COMMAND_LONG waiting for its COMMAND_ACK.

    ``done`` once an ACCEPTED ack arrived (``result`` = 0) or it failed (``error`` set:
    :class:`CommandRejected` or :class:`CommandTimeout`).
    """

    command: int
    params: tuple[float, float, float, float, float, float, float]
    timeout: float
    retries: int
    attempts: int = 0
    deadline: float = 0.0
    done: bool = False
    result: int | None = None
    progress: int | None = None
    error: LinkError | None = None
    queued: bool = True

    @property
    def name(self) -> str:
        return command_name(self.command)


@dataclass
class PendingParam(_Outcome):
    """A PARAM_REQUEST_READ or PARAM_SET waiting for PARAM_VALUE.

    ``value`` is the vehicle's value once ``done`` (``error`` set on failure).
    """

    name: str
    set_value: float | None
    param_type: int
    timeout: float
    retries: int
    attempts: int = 0
    deadline: float = 0.0
    done: bool = False
    value: float | None = None
    error: LinkError | None = None


@dataclass
class LinkStats:
    """Counters of one link."""

    received: int = 0
    bad_data: int = 0
    signature_rejected: int = 0
    foreign: int = 0
    recv_errors: int = 0
    sent_setpoints: int = 0
    commands_sent: int = 0
    commands_refused: int = 0
    commands_timed_out: int = 0
    bad_fixes: int = 0
    stale_fixes: int = 0
    mode_changes: int = 0
    counts: dict[str, int] = field(default_factory=dict)


Vector3 = np.ndarray | tuple[float, float, float]
"""A 3-vector: an array (3,) or a tuple of three floats (the agent's own setpoints, built
from floats, skip the array)."""


def _finite3(vector: Vector3, what: str) -> tuple[float, float, float]:
    """``vector`` as three floats; ``ValueError`` naming ``what`` if not finite (scalar
    checks: numpy's per-call overhead was most of a setpoint's cost)."""
    if type(vector) is tuple:
        x, y, z = vector
    else:
        x, y, z = np.asarray(vector, dtype=float).reshape(3).tolist()
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"non-finite {what} setpoint {[x, y, z]}")
    return x, y, z


def message_interval(rate: float | None) -> float:
    """MAV_CMD_SET_MESSAGE_INTERVAL's param2 (us) for ``rate`` Hz: 0 or less: not at all
    (-1); None: the autopilot's default for the link (0: ArduPilot's SRx_ stream rate of
    the message's group, PX4's rate of the link's mode)."""
    return 0.0 if rate is None else 1e6 / rate if rate > 0 else -1.0


class MavlinkLink:
    """One MAVLink session with one autopilot; see the module docstring.

    Parameters
    ----------
    connection:
        A pymavlink connection string.
    sysid:
        The autopilot's system id to lock onto; ``None`` takes the first autopilot
        heartbeat heard.
    command_timeout:
        Seconds to wait for each COMMAND_ACK / PARAM_VALUE before a retry.
    command_retries:
        Retries after the first attempt (MAVLink ``confirmation`` counts them).
    heartbeat_timeout:
        Seconds without an autopilot heartbeat after which :attr:`connected` is false.
    tlog:
        A file to record every message received in (MAVProxy's tlog format), or None.
    clock, wall:
        Monotonic and UNIX-epoch clocks in seconds (tests may replace them).
    signing_key:
        A 32-byte MAVLink 2 signing key: sign every message sent, drop (and count in
        ``stats.signature_rejected``) every received one that is unsigned, forged or
        replayed. ``None``: no signing.
    signing_timestamps:
        Where the last signing timestamp is kept across restarts (with ``signing_key``).
    """

    def __init__(self, connection: str, *, sysid: int | None = None,
                 command_timeout: float = 1.0, command_retries: int = 3,
                 heartbeat_timeout: float = 3.0, tlog: str | os.PathLike[str] | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 wall: Callable[[], float] = time.time,
                 signing_key: bytes | None = None,
                 signing_timestamps: mavsign.TimestampStore | None = None) -> None:
        self.connection = connection
        self.command_timeout = float(command_timeout)
        self.command_retries = int(command_retries)
        self.heartbeat_timeout = float(heartbeat_timeout)
        self._clock = clock
        self._wall = wall
        self.stats = LinkStats()
        self.target_system: int | None = sysid if sysid else None
        self.target_component = AUTOPILOT_COMPONENT
        self.autopilot: int | None = None
        self.flavour: str = modes.UNKNOWN
        self.mav_type: int | None = None
        self.base_mode = 0
        self.custom_mode: int | None = None
        self.system_status = 0
        self.armed = False
        self.landed_state = mavlink.MAV_LANDED_STATE_UNDEFINED
        self.last_heartbeat: float | None = None
        self.fix: GlobalFix | None = None
        self.fix_received: float | None = None  # monotonic s
        self.fix_time: float | None = None  # UNIX epoch s of the measurement
        self._boot_offset: float | None = None  # epoch s - autopilot boot s
        self._boot_offset_at = 0.0
        self._last_boot = -1.0
        self.boot_clock = BootClock()
        """The autopilot's boot clock: stale (duplicated, reordered) messages and reboots."""
        self.fix_velocity = FixVelocity()
        """The fixes' velocity from their position's rate (:mod:`.velocity`): ``fix`` carries
        its estimate in ``velocity_ned``."""
        self.statustext: deque[str] = deque(maxlen=20)
        self.health = VehicleHealth()
        self._commands: list[PendingCommand] = []
        self._params: list[PendingParam] = []
        self._next_heartbeat = 0.0
        self._t0 = clock()
        self._last_error_log = -math.inf
        self._closed = False
        source = self.target_system if self.target_system else 255
        try:
            self.master = mavutil.mavlink_connection(
                connection, source_system=source, source_component=COMPANION_COMPONENT,
                robust_parsing=True)
        except (OSError, ValueError, mavlink.MAVError) as exc:
            raise ConnectError(f"cannot open MAVLink connection {connection!r}: {exc}") from exc
        _speak_mavlink2(self.master)
        self._datagrams = isinstance(self.master, mavutil.mavudp)
        # a udpout link notes no client or broadcast address of what it receives: its
        # socket is read directly (pymavlink's recv adds a call and the address per read)
        self._udp_out = (self._datagrams and not self.master.udp_server
                         and not self.master.broadcast)
        self._frames: FrameWriter | None = None
        self._local_ned: Callable[[bytes], None] | None = None  # (made with _frames)
        self._timestamps = signing_timestamps
        self._next_timestamp_save = 0.0
        if signing_key is not None:
            self.setup_signing(signing_key)
        # pymavlink's own logfile misses UDP (mavudp parses datagrams past it): write here
        self._tlog = open(tlog, "wb") if tlog is not None else None  # noqa: SIM115
        self.poll()

    def setup_signing(self, key: bytes) -> None:
        """From now on sign everything sent with ``key`` (32 bytes), accept only messages
        authentic under it, and check them with :func:`mavsign.check_signature` (a forged
        packet cannot jam the vehicle's stream).

        The first timestamp is ``max(now, stored + 1)`` (:class:`mavsign.TimestampStore`),
        and above any used before on this link: never behind, even after a restart
        without a clock. A new key starts a new replay table (old frames fail its hash).
        """
        if len(key) != mavsign.KEY_BYTES:
            raise ValueError(f"a MAVLink signing key is {mavsign.KEY_BYTES} bytes, got {len(key)}")
        signing = self.master.mav.signing
        initial = (self._timestamps.initial(self._wall()) if self._timestamps
                   else mavsign.signing_timestamp(self._wall()))
        initial = max(initial, signing.timestamp + 1)
        self.master.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=None,
                                  initial_timestamp=initial, link_id=SIGNING_LINK_ID)
        signing.stream_timestamps.clear()
        mavsign.install_guard(self.master.mav)
        self._save_timestamp()

    @property
    def signing(self) -> bool:
        """Outgoing messages are signed and incoming ones must be."""
        return self.master.mav.signing.secret_key is not None

    def _advance_signing_clock(self, now: float) -> None:
        """Keep the signing timestamp at least the wall clock (pymavlink only adds 1 per
        message, so without this it falls behind and a vehicle that reboots would refuse
        the stream as more than a minute old), and record it about once a second."""
        signing = self.master.mav.signing
        signing.timestamp = max(signing.timestamp, mavsign.signing_timestamp(self._wall()))
        if self._timestamps is not None and now >= self._next_timestamp_save:
            self._save_timestamp()
            self._next_timestamp_save = now + 1.0

    def _save_timestamp(self) -> None:
        if self._timestamps is None:
            return
        try:
            self._timestamps.save(self.master.mav.signing.timestamp)
        except OSError as exc:
            self._log_error("cannot record the signing timestamp in %s: %s",
                            self._timestamps.path, exc)

    # -- state ---------------------------------------------------------------------

    @property
    def sysid(self) -> int | None:
        """The autopilot's system id, once its heartbeat was heard."""
        return self.target_system if self.last_heartbeat is not None else None

    @property
    def connected(self) -> bool:
        """An autopilot heartbeat arrived within ``heartbeat_timeout``."""
        return (self.last_heartbeat is not None
                and self._clock() - self.last_heartbeat < self.heartbeat_timeout)

    @property
    def mode(self) -> str:
        """The flight mode's name from the last heartbeat ('' before any)."""
        if self.custom_mode is None:
            return ""
        return modes.mode_name(self.flavour, self.custom_mode)

    @property
    def in_control_mode(self) -> bool:
        """The vehicle is in GUIDED (ArduPilot) / OFFBOARD (PX4) by its last heartbeat."""
        return self.custom_mode is not None and modes.is_control_mode(self.flavour,
                                                                     self.custom_mode)

    @property
    def airborne(self) -> bool:
        """EXTENDED_SYS_STATE says in the air, taking off or landing (and armed)."""
        return self.armed and self.landed_state in (
            mavlink.MAV_LANDED_STATE_IN_AIR, mavlink.MAV_LANDED_STATE_TAKEOFF,
            mavlink.MAV_LANDED_STATE_LANDING)

    def fix_age(self) -> float:
        """Seconds since the last valid GLOBAL_POSITION_INT (inf before any)."""
        if self.fix_received is None:
            return math.inf
        return self._clock() - self.fix_received

    # -- receive -------------------------------------------------------------------

    def poll(self) -> int:
        """Drain every received message, send a due heartbeat, run retries and timeouts.

        Never blocks and never raises on bad input (malformed packets and socket errors
        are counted and logged). Returns the number of messages handled.
        """
        if self._closed:
            return 0
        now = self._clock()
        handled = 0
        next_message, handle, tlog = self._next_message, self._handle, self._tlog
        while handled < _MAX_MESSAGES_PER_POLL:
            try:
                msg = next_message()
            except (OSError, struct.error, ValueError, IndexError, TypeError,
                    mavutil.mavlink.MAVError) as exc:
                self.stats.recv_errors += 1
                self._log_error("receive error on %s: %s", self.connection, exc)
                break
            if msg is None:
                self._drop_partial()
                break
            handled += 1
            if tlog is not None and msg.get_type() != "BAD_DATA":
                usec = int(self._wall() * 1.0e6) & ~3  # MAVProxy's tlog timestamp (µs)
                tlog.write(struct.pack(">Q", usec) + msg.get_msgbuf())
            try:
                handle(msg, now)
            except (AttributeError, TypeError, ValueError, struct.error) as exc:
                self.stats.recv_errors += 1
                self._log_error("could not handle %s: %s", msg.get_type(), exc)
        if self.signing:
            self._advance_signing_clock(now)
        if now >= self._next_heartbeat:
            self._send_heartbeat()
            self._next_heartbeat = now + 1.0
        self._service_requests(now)
        return handled

    def _next_message(self) -> Any:
        """The next message received, or None: on a datagram link, with the parser holding
        nothing, a datagram of one message :mod:`.light` decodes is decoded there (and the
        signature link id adopted as pymavlink does); anything else goes to pymavlink."""
        master = self.master
        mav = master.mav
        if not self._datagrams or master.first_byte or len(mav.buf) > mav.buf_index:
            return master.recv_match(blocking=False)  # (a parser holding bytes: buf_len() > 0)
        if self._udp_out:
            try:
                data = master.port.recv(_UDP_MAX_PACKET_LEN)
            except (BlockingIOError, ConnectionRefusedError):  # as pymavlink's recv: nothing
                return None
        else:
            data = master.recv()
        if not data:
            return None
        msg = decode_datagram(data, mav)
        if msg is None:
            msg = mav.parse_char(data)
            if msg is not None:
                master.post_message(msg)
            return msg
        if not msg.get_signed():
            return msg
        signing = mav.signing
        if (signing.link_id == 0 and msg.get_link_id() != 0
                and master.target_system == msg.get_srcSystem()
                and master.target_component == msg.get_srcComponent()):
            signing.link_id = msg.get_link_id()
        return msg

    def _drop_partial(self) -> None:
        """On a datagram link, drop an incomplete message left over once the socket is empty.

        MAVLink never splits a message across UDP datagrams, so leftover bytes are junk
        (e.g. a stray 0xFD announcing 255 bytes), which would otherwise swallow the next
        real packets until the parser resyncs.
        """
        if not self._datagrams:
            return
        mav = self.master.mav
        if len(mav.buf) > mav.buf_index:  # (buf_len() > 0)
            self.stats.bad_data += 1
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = mavlink.HEADER_LEN_V1 + 2
            mav.have_prefix_error = False

    def _log_error(self, fmt: str, *args: Any) -> None:
        now = self._clock()
        if now - self._last_error_log > 5.0:
            self._last_error_log = now
            log.warning(fmt, *args)

    def _handle(self, msg: Any, now: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            if "signature" in str(getattr(msg, "reason", "")):
                self.stats.signature_rejected += 1
            else:
                self.stats.bad_data += 1
            return
        stats = self.stats
        stats.received += 1
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if kind == "HEARTBEAT":
            self._on_heartbeat(msg, src, comp, now)
            return
        if src != self.target_system or self.target_system is None:
            stats.foreign += 1
            return
        counts = stats.counts
        counts[kind] = counts.get(kind, 0) + 1
        if kind in _BOOT_STAMPED and comp == AUTOPILOT_COMPONENT \
                and self._stamp(kind, msg, now) is Stamp.STALE:
            if kind == "GLOBAL_POSITION_INT":
                stats.stale_fixes += 1
            return
        if kind == "GLOBAL_POSITION_INT":
            self._on_global_position(msg, now)
        elif kind == "COMMAND_ACK":
            self._on_command_ack(msg, now)
        elif kind == "PARAM_VALUE":
            self._on_param_value(msg)
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = int(msg.landed_state)
        elif kind in HEALTH_MESSAGES:
            self.health.update(kind, msg)
        elif kind == "STATUSTEXT":
            text = str(msg.text).rstrip("\x00")
            self.statustext.append(text)
            log.info("vehicle %s says: %s", src, text)

    def _stamp(self, kind: str, msg: Any, now: float) -> Stamp:
        """Judge a message by its ``time_boot_ms`` (:mod:`.boot_clock`); log a reboot."""
        stamp = self.boot_clock.stamp(kind, msg.time_boot_ms * 1e-3, now)
        if stamp is Stamp.REBOOT:
            reboot = self.boot_clock.reboots[-1]
            log.warning("autopilot %s on %s rebooted: its boot clock went from %.1f s back "
                        "to %.1f s (%s)", self.target_system, self.connection, reboot.before,
                        reboot.after, kind)
        return stamp

    @property
    def reboots(self) -> int:
        """How many times the autopilot's boot clock was seen to restart."""
        return len(self.boot_clock.reboots)

    def _on_heartbeat(self, msg: Any, src: int, comp: int, now: float) -> None:
        if comp != AUTOPILOT_COMPONENT or msg.type in _NOT_VEHICLE_TYPES \
                or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            self.stats.foreign += 1
            return
        if self.target_system is None:
            self.target_system = src
        if src != self.target_system:
            self.stats.foreign += 1
            return
        if self.last_heartbeat is None:
            self.master.target_system = src
            self.master.target_component = comp
            self.master.mav.srcSystem = src
            self.autopilot = int(msg.autopilot)
            self.flavour = modes.flavour_of(self.autopilot)
            log.info("autopilot heartbeat from sysid %d on %s: autopilot %d (%s), type %d",
                     src, self.connection, msg.autopilot, self.flavour, msg.type)
        self.last_heartbeat = now
        self.mav_type = int(msg.type)
        self.base_mode = int(msg.base_mode)
        self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self.system_status = int(msg.system_status)
        custom = int(msg.custom_mode)
        if self.custom_mode is not None and custom != self.custom_mode:
            self.stats.mode_changes += 1
        self.custom_mode = custom

    def _on_global_position(self, msg: Any, now: float) -> None:
        values = global_position_values(msg)
        if values is None:
            self.stats.bad_fixes += 1
            return
        self.fix = self.fix_velocity.fix_of(values)
        self.fix_received = now
        self.fix_time = self._measurement_time(values[7])

    def _measurement_time(self, boot: float) -> float:
        """UNIX time of a measurement stamped ``boot`` s after the autopilot booted.

        The offset wall - boot is estimated as the smallest one seen (the sample with
        the least transport delay), relaxed by a clock-drift allowance and reset on a
        jump of more than 1 s (reboot or clock step).
        """
        wall = self._wall()
        sample = wall - boot
        if (self._boot_offset is None or boot < self._last_boot
                or abs(sample - self._boot_offset) > 1.0):
            self._boot_offset = sample
        else:
            relaxed = self._boot_offset + _CLOCK_DRIFT * max(0.0, wall - self._boot_offset_at)
            self._boot_offset = min(relaxed, sample)
        self._boot_offset_at = wall
        self._last_boot = boot
        return self._boot_offset + boot

    def _on_command_ack(self, msg: Any, now: float) -> None:
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.master.mav.srcSystem):
            return
        for pending in self._commands:
            if pending.queued or pending.done or pending.command != msg.command:
                continue
            result = int(msg.result)
            if result == mavlink.MAV_RESULT_IN_PROGRESS:
                pending.progress = int(getattr(msg, "progress", 0))
                pending.deadline = now + _FINAL_WAIT_IN_PROGRESS
                return
            pending.done = True
            pending.result = result
            if result != mavlink.MAV_RESULT_ACCEPTED:
                pending.error = CommandRejected(pending.command, result, self.target_system or 0)
                self.stats.commands_refused += 1
                log.warning("%s", pending.error)
            return

    def _on_param_value(self, msg: Any) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        name = name.rstrip("\x00")
        for pending in self._params:
            if pending.done or pending.attempts == 0 or pending.name != name:
                continue
            value = self._decode_param(float(msg.param_value), int(msg.param_type))
            pending.done = True
            pending.value = value
            if pending.set_value is not None and not math.isclose(
                    value, pending.set_value, rel_tol=1e-6, abs_tol=1e-6):
                pending.error = ParamError(
                    name, self.target_system or 0,
                    f"set to {pending.set_value:g} but the vehicle kept {value:g}")
                log.warning("%s", pending.error)
            return

    # -- requests ------------------------------------------------------------------

    def _service_requests(self, now: float) -> None:
        if not self._commands and not self._params:  # (every poll of a flying agent)
            return
        for pending in self._commands:
            if pending.done:
                continue
            if pending.queued:
                busy = any(p is not pending and not p.done and not p.queued
                           and p.command == pending.command for p in self._commands)
                if busy:
                    continue
                pending.queued = False
                self._send_command(pending, now)
            elif now >= pending.deadline:
                if pending.attempts > pending.retries:
                    pending.done = True
                    pending.error = CommandTimeout(pending.command, self.target_system or 0,
                                                   pending.attempts, pending.timeout)
                    self.stats.commands_timed_out += 1
                    log.warning("%s", pending.error)
                else:
                    self._send_command(pending, now)
        self._commands = [p for p in self._commands if not p.done]
        for pending in self._params:
            if pending.done:
                continue
            if pending.attempts == 0 or now >= pending.deadline:
                if pending.attempts > pending.retries:
                    pending.done = True
                    pending.error = ParamError(
                        pending.name, self.target_system or 0,
                        f"no PARAM_VALUE after {pending.attempts} attempt(s) "
                        f"of {pending.timeout:g} s")
                    log.warning("%s", pending.error)
                else:
                    self._send_param(pending, now)
        self._params = [p for p in self._params if not p.done]

    def _send_command(self, pending: PendingCommand, now: float) -> None:
        if self.target_system is None:
            pending.deadline = now + pending.timeout
            return
        self.master.mav.command_long_send(
            self.target_system, self.target_component, pending.command,
            min(pending.attempts, 255), *pending.params)
        pending.attempts += 1
        pending.deadline = now + pending.timeout
        self.stats.commands_sent += 1

    def _send_param(self, pending: PendingParam, now: float) -> None:
        pending.attempts += 1
        pending.deadline = now + pending.timeout
        if self.target_system is None:
            return
        name = pending.name.encode("ascii")
        if pending.set_value is None:
            self.master.mav.param_request_read_send(
                self.target_system, self.target_component, name, -1)
        else:
            self.master.mav.param_set_send(
                self.target_system, self.target_component, name,
                self._encode_param(pending.set_value, pending.param_type), pending.param_type)

    def _bytewise(self) -> bool:
        """PX4 encodes integer parameters bytewise in the float field; ArduPilot casts."""
        return self.flavour == modes.PX4

    def _encode_param(self, value: float, param_type: int) -> float:
        if self._bytewise() and param_type in (mavlink.MAV_PARAM_TYPE_INT32,
                                               mavlink.MAV_PARAM_TYPE_UINT32):
            fmt = "<i" if param_type == mavlink.MAV_PARAM_TYPE_INT32 else "<I"
            return struct.unpack("<f", struct.pack(fmt, int(value)))[0]
        return float(value)

    def _decode_param(self, raw: float, param_type: int) -> float:
        if self._bytewise() and param_type in (mavlink.MAV_PARAM_TYPE_INT32,
                                               mavlink.MAV_PARAM_TYPE_UINT32):
            fmt = "<i" if param_type == mavlink.MAV_PARAM_TYPE_INT32 else "<I"
            return float(struct.unpack(fmt, struct.pack("<f", raw))[0])
        return raw

    def command(self, command: int, *params: float, timeout: float | None = None,
                retries: int | None = None) -> PendingCommand:
        """Queue a COMMAND_LONG (up to 7 params, the rest 0); sent by the next :meth:`poll`.

        Commands with the same id are sent one after the other (an ack names only the
        command id, so two in flight could not be told apart).
        """
        values = [float(p) for p in params] + [0.0] * (7 - len(params))
        if len(values) != 7:
            raise ValueError(f"{command_name(command)}: at most 7 params, got {len(params)}")
        pending = PendingCommand(
            command=command, params=tuple(values),  # type: ignore[arg-type]
            timeout=self.command_timeout if timeout is None else float(timeout),
            retries=self.command_retries if retries is None else int(retries))
        self._commands.append(pending)
        self._service_requests(self._clock())
        return pending

    def set_mode(self, name: str) -> PendingCommand:
        """MAV_CMD_DO_SET_MODE to a named mode of this flavour (GUIDED, OFFBOARD, HOLD, ...)."""
        p1, p2, p3 = modes.set_mode_params(self.flavour, name)
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, p1, p2, p3)

    def arm(self, arm: bool = True) -> PendingCommand:
        """MAV_CMD_COMPONENT_ARM_DISARM (param1 = 1 arm, 0 disarm)."""
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)

    def takeoff(self, altitude: float) -> PendingCommand:
        """MAV_CMD_NAV_TAKEOFF with param7 = altitude in metres above home."""
        return self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0,
                            float(altitude))

    def land(self) -> PendingCommand:
        """MAV_CMD_NAV_LAND at the current position."""
        return self.command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, 0, 0, 0)

    def request_interval(self, message_id: int, rate: float | None) -> PendingCommand:
        """MAV_CMD_SET_MESSAGE_INTERVAL: stream ``message_id`` at ``rate`` Hz
        (:func:`message_interval`)."""
        return self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(message_id),
                            message_interval(rate))

    def param_read(self, name: str) -> PendingParam:
        """PARAM_REQUEST_READ by name; the PARAM_VALUE gives ``value``."""
        pending = PendingParam(name=name, set_value=None, param_type=0,
                               timeout=self.command_timeout, retries=self.command_retries)
        self._params.append(pending)
        self._service_requests(self._clock())
        return pending

    def param_set(self, name: str, value: float,
                  param_type: int = mavlink.MAV_PARAM_TYPE_REAL32) -> PendingParam:
        """PARAM_SET; done when the vehicle echoes PARAM_VALUE (an error if it kept another)."""
        pending = PendingParam(name=name, set_value=float(value), param_type=param_type,
                               timeout=self.command_timeout, retries=self.command_retries)
        self._params.append(pending)
        self._service_requests(self._clock())
        return pending

    # -- send ----------------------------------------------------------------------

    def send_accel_ned(self, accel_ned: Vector3) -> None:
        """SET_POSITION_TARGET_LOCAL_NED, frame LOCAL_NED, type_mask 3135 (acceleration only).

        ``accel_ned`` (3,) in m/s^2, NED (an array or three floats). Raises ``ValueError``
        if it is not finite (a setpoint is never sent from bad data).
        """
        an, ae, ad = _finite3(accel_ned, "acceleration")
        self._send_local_ned(ACCEL_TYPE_MASK, 0.0, 0.0, 0.0, an, ae, ad)

    def send_velocity_ned(self, velocity_ned: np.ndarray) -> None:
        """SET_POSITION_TARGET_LOCAL_NED, frame LOCAL_NED, type_mask 3527 (velocity only):
        the autopilot's own velocity loop holds ``velocity_ned`` (3,) m/s NED, with no
        acceleration feed-forward (ArduCopter GUIDED ``set_velaccel`` with a zero
        acceleration; PX4 OFFBOARD velocity control, acceleration unset).

        Raises ``ValueError`` if it is not finite.
        """
        vn, ve, vd = _finite3(velocity_ned, "velocity")
        self._send_local_ned(VELOCITY_TYPE_MASK, vn, ve, vd, 0.0, 0.0, 0.0)

    def _send_local_ned(self, type_mask: int, vn: float, ve: float, vd: float,
                        an: float, ae: float, ad: float) -> None:
        """One SET_POSITION_TARGET_LOCAL_NED (frame LOCAL_NED, no position or yaw) with
        velocity (m/s NED) and acceleration (m/s^2 NED) fields as ``type_mask`` uses them:
        its payload packed here in wire order, framed by the frame writer."""
        target = self.target_system
        if target is None:
            raise LinkError("no autopilot heartbeat yet: no target for a setpoint")
        boot_ms = int((self._clock() - self._t0) * 1000.0) & 0xFFFFFFFF
        self._writer()
        send = self._local_ned
        assert send is not None, "made with the frame writer"
        send(_LOCAL_NED.pack(boot_ms, 0.0, 0.0, 0.0, vn, ve, vd, an, ae, ad, 0.0, 0.0,
                             type_mask, target, self.target_component, MAV_FRAME_LOCAL_NED))
        self.stats.sent_setpoints += 1

    def _writer(self) -> FrameWriter:
        """The setpoints' frame writer: the bytes pymavlink's ``*_send`` would write, with
        its sequence, signing state and counters (:mod:`mavsign.framing`), packed faster.
        Made for the system id the link sends as, again if that changes (and with it the
        SET_POSITION_TARGET_LOCAL_NED payload's framer, ``_local_ned``)."""
        mav = self.master.mav
        writer = self._frames
        if writer is None or writer.mav is not mav \
                or writer.source != (mav.srcSystem, mav.srcComponent):
            writer = self._frames = FrameWriter(mav, self._datagram_writer())
            self._local_ned = writer.payload_sender(_LOCAL_NED_MESSAGE)
        return writer

    def _datagram_writer(self) -> Callable[[bytes], None]:
        """Where the frame writer's frames go: on a udpout link, its socket's ``sendto``
        to the destination resolved once, errors ignored (what pymavlink's ``write`` does
        there, after checks for server and broadcast links that a udpout link skips); on
        any other link (or a name that does not resolve) pymavlink's ``write``."""
        master = self.master
        if not self._udp_out:
            return master.write
        host, port = master.destination_addr
        try:
            destination = (socket.gethostbyname(host), port)
        except OSError:
            return master.write
        sendto = master.port.sendto

        def write(frame: bytes) -> None:
            try:  # noqa: SIM105 (a with-suppress costs a context manager per frame)
                sendto(frame, destination)
            except OSError:
                pass

        return write

    def send_setup_signing(self, key: bytes, initial_timestamp: int) -> None:
        """SETUP_SIGNING to the autopilot: store ``key`` (32 bytes) and start its signing
        clock at ``initial_timestamp`` (10 µs units since 2015). Autopilots send no answer:
        see whether its next heartbeats are signed with the key."""
        if self.target_system is None:
            raise LinkError("no autopilot heartbeat yet: no target for SETUP_SIGNING")
        if len(key) != mavsign.KEY_BYTES:
            raise ValueError(f"a MAVLink signing key is {mavsign.KEY_BYTES} bytes, got {len(key)}")
        self.master.mav.setup_signing_send(self.target_system, self.target_component,
                                           key, int(initial_timestamp))

    def send_global_target(self, point: tuple[float, float, float], velocity_ned: np.ndarray,
                           accel_ned: np.ndarray) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT, frame GLOBAL_INT, type_mask 3072: position
        ``point`` (lat deg, lon deg, alt m AMSL), velocity ``velocity_ned`` (3,) m/s and
        acceleration feed-forward ``accel_ned`` (3,) m/s^2, NED; yaw left alone.

        Raises ``ValueError`` if any value is not finite or the point is off the globe.
        """
        lat, lon, alt = (float(v) for v in point)
        vel = np.asarray(velocity_ned, dtype=float).reshape(3)
        acc = np.asarray(accel_ned, dtype=float).reshape(3)
        if not (np.all(np.isfinite(vel)) and np.all(np.isfinite(acc)) and math.isfinite(alt)
                and abs(lat) <= 90.0 and abs(lon) <= 180.0):
            raise ValueError(f"bad setpoint: point {point}, velocity {vel.tolist()}, "
                             f"acceleration {acc.tolist()}")
        if self.target_system is None:
            raise LinkError("no autopilot heartbeat yet: no target for a setpoint")
        boot_ms = int((self._clock() - self._t0) * 1000.0) & 0xFFFFFFFF
        self._writer().set_position_target_global_int_send(
            boot_ms, self.target_system, self.target_component, MAV_FRAME_GLOBAL_INT,
            POSITION_TARGET_TYPE_MASK, round(lat * 1e7), round(lon * 1e7), alt,
            float(vel[0]), float(vel[1]), float(vel[2]), float(acc[0]), float(acc[1]),
            float(acc[2]), 0.0, 0.0)
        self.stats.sent_setpoints += 1

    def _send_heartbeat(self) -> None:
        """The companion's 1 Hz HEARTBEAT, packed by the frame writer (pymavlink's own
        ``heartbeat_send`` cost a hosted agent two thirds of what its 20 setpoints a
        second cost, in bench tick)."""
        try:
            self._writer().heartbeat_send(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                mavlink.MAV_STATE_ACTIVE)
        except OSError as exc:
            self._log_error("cannot send heartbeat on %s: %s", self.connection, exc)

    # -- blocking helpers (scripts, tests) -----------------------------------------

    def wait(self, pending: PendingCommand | PendingParam, timeout: float = 30.0) -> Any:
        """Poll until ``pending`` is done; return its result/value or raise its error."""
        end = self._clock() + timeout
        while not pending.done:
            if self._clock() > end:
                raise LinkError(f"gave up waiting for {pending.name} after {timeout:g} s")
            self.poll()
            time.sleep(0.005)
        pending.check()
        return pending.value if isinstance(pending, PendingParam) else pending.result

    def wait_heartbeat(self, timeout: float = 30.0) -> int:
        """Poll until the autopilot's heartbeat arrives; return its sysid."""
        end = self._clock() + timeout
        while self.sysid is None:
            if self._clock() > end:
                raise ConnectError(f"no autopilot heartbeat on {self.connection} "
                                   f"within {timeout:g} s")
            self.poll()
            time.sleep(0.005)
        return int(self.sysid)

    def close(self) -> None:
        """Close the connection (idempotent, never raises)."""
        if self._closed:
            return
        self._closed = True
        if self.signing:
            self._save_timestamp()
        try:
            if self._tlog is not None:
                self._tlog.close()
            self.master.close()
        except OSError as exc:
            log.debug("closing %s: %s", self.connection, exc)
