"""The state record that every agent publishes on ``PREFIX/<swarm>/state/<sysid>``.

Wire format (version 1), little-endian, 73 bytes::

    offset size  field
    0      1     version (uint8) = 1
    1      1     sysid (uint8, 1..255)
    2      1     flavour (uint8, Flavour)
    3      2     flags (uint16, StatusFlags)
    5      4     seq (uint32), per-publisher sequence number
    9      8     time (float64), s, UNIX epoch of the measurement
    17     24    position x, y, z (3 x float64), m, swarm ENU frame
    41     24    velocity x, y, z (3 x float64), m/s, swarm ENU frame
    65     8     mode (ASCII, NUL padded), autopilot mode name

:func:`decode_state` refuses anything it cannot vouch for and says why in
:attr:`StateDecodeError.reason`, so that the bus can count rejects by reason.

The agreed-centroid record (version 1, optional), the Zenoh attachment of the same state
put: the publisher's estimate of its flock's centroid (:mod:`swarm_bridge.flock.centroid`),
little-endian, 37 bytes::

    offset size  field
    0      1     version (uint8) = 1
    1      4     seq (uint32), the seq of the state it is attached to
    5      24    offset z x, y, z (3 x float64), m, swarm ENU frame: the estimate minus
                 the state's position (z = 0 in a planar flock)
    29     8     degree D (float64) >= 0: the sum of the publisher's sight weights

A receiver without this record (an older peer) sees the v1 state alone; the state payload
is the same either way. :func:`decode_centroid` says why it refused one in
:attr:`CentroidDecodeError.reason`.
"""

from __future__ import annotations

import math
import struct
import time as _time
from enum import IntEnum, IntFlag

import msgspec

VERSION = 1
_STRUCT = struct.Struct("<BBBHId3d3d8s")
SIZE = _STRUCT.size

MAX_POSITION = 1.0e6
"""m: a component of |position| above this is implausible."""
MAX_SPEED = 200.0
"""m/s: a component of |velocity| above this is implausible."""
MAX_FUTURE = 5.0
"""s: a measurement time further than this ahead of the receiver's clock is implausible."""
MIN_TIME = 946684800.0
"""s: 2000-01-01T00:00:00Z; an earlier measurement time is implausible."""
MODE_LENGTH = 8

REASONS = ("length", "version", "sysid", "non_finite", "implausible", "mode")


CENTROID_VERSION = 1
_CENTROID = struct.Struct("<BI3dd")
CENTROID_SIZE = _CENTROID.size
MAX_OFFSET = 1.0e6
"""m: a centroid offset |z| above this is implausible."""
MAX_DEGREE = 254.0
"""A degree above this (a sum of at most 254 other members' weights, each <= 1) is
implausible."""
CENTROID_REASONS = ("length", "version", "seq", "non_finite", "implausible")


class Flavour(IntEnum):
    """The autopilot behind an agent, as detected from its HEARTBEAT."""

    UNKNOWN = 0
    ARDUPILOT = 1
    PX4 = 2


class StatusFlags(IntFlag):
    """What the vehicle and its agent are doing."""

    ARMED = 1
    AIRBORNE = 2
    IN_CONTROL = 4
    """The vehicle is in GUIDED/OFFBOARD and the agent is commanding it."""
    FLOCKING = 8
    PILOT_OVERRIDE = 16
    LANDING = 32


_KNOWN_FLAGS = int(
    StatusFlags.ARMED | StatusFlags.AIRBORNE | StatusFlags.IN_CONTROL | StatusFlags.FLOCKING
    | StatusFlags.PILOT_OVERRIDE | StatusFlags.LANDING
)
_FLAVOURS = {int(f): f for f in Flavour}
_FLAGS = {value: StatusFlags(value) for value in range(_KNOWN_FLAGS + 1)}
_MODES: dict[bytes, str] = {}
"""Mode bytes of the states decoded lately -> their valid mode names."""
_MODE_BYTES: dict[str, bytes] = {}
"""Mode names of the states encoded lately -> their wire bytes."""
_MODES_HELD = 256


class StateDecodeError(ValueError):
    """A state payload was refused; :attr:`reason` is one of :data:`REASONS`."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        super().__init__(f"state record rejected ({reason}): {detail}")


class StateRecord(msgspec.Struct, frozen=True):
    """One agent's state at one instant (a frozen struct: built in a tenth of a frozen
    dataclass's time, for every sample a bus receives).

    Attributes
    ----------
    sysid: MAVLink system id of the vehicle, 1..255.
    seq: per-publisher sequence number, uint32 (wraps).
    time: s, UNIX epoch (``time.time()``) of the measurement.
    position: m, swarm ENU frame (x east, y north, z up).
    velocity: m/s, swarm ENU frame.
    flags: :class:`StatusFlags`.
    flavour: :class:`Flavour` of the autopilot.
    mode: autopilot mode name, printable ASCII, at most 8 characters ("GUIDED", "OFFBOARD").
    """

    sysid: int
    seq: int
    time: float
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    flags: StatusFlags
    flavour: Flavour
    mode: str


def encode_state(record: StateRecord) -> bytes:
    """The 73-byte wire form of ``record`` (see the module docstring).

    Raises
    ------
    ValueError
        If a field cannot be represented (sysid outside 1..255, seq outside uint32, a mode
        longer than 8 characters or not printable ASCII, not three position/velocity values).
    """
    if not 1 <= record.sysid <= 255:
        raise ValueError(f"sysid must be 1..255, got {record.sysid}")
    if not 0 <= record.seq <= 0xFFFFFFFF:
        raise ValueError(f"seq must be a uint32, got {record.seq}")
    if len(record.position) != 3 or len(record.velocity) != 3:
        raise ValueError("position and velocity must have three ENU components")
    mode = _MODE_BYTES.get(record.mode)
    if mode is None:
        mode = _mode_bytes(record.mode)
    return _STRUCT.pack(
        VERSION, record.sysid, int(record.flavour), int(record.flags), record.seq,
        float(record.time), *map(float, record.position), *map(float, record.velocity), mode,
    )


def _printable(raw: bytes) -> bool:
    return all(0x20 <= ch <= 0x7E for ch in raw)


def _mode_bytes(mode: str) -> bytes:
    """The wire bytes of a mode name (before the NUL padding), remembered in
    :data:`_MODE_BYTES`.

    Raises
    ------
    ValueError
        If the name is not at most 8 printable ASCII characters.
    """
    raw = mode.encode("ascii", errors="strict") if mode.isascii() else None
    if raw is None or len(raw) > MODE_LENGTH or not _printable(raw):
        raise ValueError(f"mode must be <= 8 printable ASCII characters, got {mode!r}")
    if len(_MODE_BYTES) >= _MODES_HELD:
        _MODE_BYTES.clear()
    _MODE_BYTES[mode] = raw
    return raw


def decode_state(payload: bytes, key_sysid: int | None, *, now: float | None = None) -> StateRecord:
    """Decode and check a state payload.

    Parameters
    ----------
    payload:
        The sample's bytes.
    key_sysid:
        The sysid taken from the key the sample arrived on; the record must carry the same
        one. ``None`` skips that check.
    now:
        s, UNIX epoch of the receiver's clock for the time plausibility check; default
        ``time.time()``.

    Raises
    ------
    StateDecodeError
        With ``reason`` "length", "version", "sysid", "non_finite", "implausible" or "mode".
    """
    if len(payload) != SIZE:
        raise StateDecodeError("length", f"{len(payload)} bytes, expected {SIZE}")
    if payload[0] != VERSION:
        raise StateDecodeError("version", f"version {payload[0]}, expected {VERSION}")
    (_, sysid, flavour, flags, seq, stamp, px, py, pz, vx, vy, vz,
     raw_mode) = _STRUCT.unpack(payload)
    if sysid == 0 or (key_sysid is not None and sysid != key_sysid):
        raise StateDecodeError("sysid", f"record sysid {sysid}, key sysid {key_sysid}")
    # One sum is NaN or infinite if any term is (fast path); the full check tells an
    # overflowing sum of huge finite values (implausible below) from a real NaN/inf.
    if not math.isfinite(stamp + px + py + pz + vx + vy + vz):
        values = (stamp, px, py, pz, vx, vy, vz)
        if not all(math.isfinite(v) for v in values):
            raise StateDecodeError("non_finite", f"time/position/velocity {values}")
    # chained comparisons, not max(abs()): the same test for finite values, cheaper (a bus
    # decodes every member's state 20 times a second); valid mode bytes are remembered
    if not (-MAX_POSITION <= px <= MAX_POSITION and -MAX_POSITION <= py <= MAX_POSITION
            and -MAX_POSITION <= pz <= MAX_POSITION):
        raise StateDecodeError("implausible", f"position {(px, py, pz)} beyond {MAX_POSITION} m")
    if not (-MAX_SPEED <= vx <= MAX_SPEED and -MAX_SPEED <= vy <= MAX_SPEED
            and -MAX_SPEED <= vz <= MAX_SPEED):
        raise StateDecodeError("implausible", f"velocity {(vx, vy, vz)} beyond {MAX_SPEED} m/s")
    clock = _time.time() if now is None else now
    if stamp < MIN_TIME or stamp > clock + MAX_FUTURE:
        raise StateDecodeError("implausible", f"time {stamp} (receiver clock {clock})")
    flavour_enum = _FLAVOURS.get(flavour)
    if flavour_enum is None:
        raise StateDecodeError("implausible", f"flavour {flavour}")
    flags_enum = _FLAGS.get(flags)
    if flags_enum is None:
        raise StateDecodeError("implausible", f"unknown flag bits {flags:#x}")
    text = _MODES.get(raw_mode)
    if text is None:
        text = _mode_text(raw_mode)
    return StateRecord(sysid, seq, stamp, (px, py, pz), (vx, vy, vz), flags_enum,
                       flavour_enum, text)


def _mode_text(raw: bytes) -> str:
    """The mode name of the 8 mode bytes of a state, remembered in :data:`_MODES`.

    Raises
    ------
    StateDecodeError
        With reason "mode" if the bytes are not printable ASCII, NUL padded.
    """
    mode = raw.rstrip(b"\0")
    try:
        text = mode.decode("ascii")
    except UnicodeDecodeError:
        text = ""
    if len(text) != len(mode) or not text.isprintable():
        raise StateDecodeError("mode", f"mode bytes {raw!r}")
    if len(_MODES) >= _MODES_HELD:  # a swarm sends a handful of modes; garbage may send many
        _MODES.clear()
    _MODES[raw] = text
    return text


class CentroidDecodeError(ValueError):
    """A centroid record was refused; :attr:`reason` is one of :data:`CENTROID_REASONS`."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        super().__init__(f"centroid record rejected ({reason}): {detail}")


class CentroidRecord(msgspec.Struct, frozen=True):
    """One agent's agreed-centroid estimate, attached to one of its states.

    Attributes
    ----------
    seq: the seq of the :class:`StateRecord` it belongs to (uint32).
    offset: m, swarm ENU frame: the estimate minus that state's position.
    degree: the sum of the publisher's sight weights D (>= 0), for the Metropolis weights.
    """

    seq: int
    offset: tuple[float, float, float]
    degree: float


def encode_centroid(record: CentroidRecord) -> bytes:
    """The 37-byte wire form of ``record`` (see the module docstring).

    Raises
    ------
    ValueError
        If a field cannot be represented or would be refused (seq outside uint32, not
        three offset values, non-finite values, |offset| > :data:`MAX_OFFSET`, a degree
        outside 0..:data:`MAX_DEGREE`).
    """
    if not 0 <= record.seq <= 0xFFFFFFFF:
        raise ValueError(f"seq must be a uint32, got {record.seq}")
    if len(record.offset) != 3:
        raise ValueError("the offset must have three ENU components")
    x, y, z = map(float, record.offset)
    degree = float(record.degree)
    if not all(math.isfinite(v) for v in (x, y, z, degree)):
        raise ValueError(f"non-finite centroid record {record}")
    if math.hypot(x, y, z) > MAX_OFFSET or not 0.0 <= degree <= MAX_DEGREE:
        raise ValueError(f"implausible centroid record {record}")
    return _CENTROID.pack(CENTROID_VERSION, record.seq, x, y, z, degree)


def decode_centroid(attachment: bytes, seq: int) -> CentroidRecord:
    """Decode and check a centroid record attached to the state numbered ``seq``.

    Raises
    ------
    CentroidDecodeError
        With ``reason`` "length", "version", "seq" (not the state's), "non_finite" or
        "implausible" (|offset| > :data:`MAX_OFFSET`, a degree < 0 or > :data:`MAX_DEGREE`).
    """
    if len(attachment) != CENTROID_SIZE:
        raise CentroidDecodeError("length", f"{len(attachment)} bytes, expected {CENTROID_SIZE}")
    if attachment[0] != CENTROID_VERSION:
        raise CentroidDecodeError("version",
                                  f"version {attachment[0]}, expected {CENTROID_VERSION}")
    _, got, x, y, z, degree = _CENTROID.unpack(attachment)
    if got != seq:
        raise CentroidDecodeError("seq", f"record seq {got}, state seq {seq}")
    if not math.isfinite(x + y + z + degree):
        values = (x, y, z, degree)
        if not all(math.isfinite(v) for v in values):
            raise CentroidDecodeError("non_finite", f"offset/degree {values}")
    if math.hypot(x, y, z) > MAX_OFFSET:
        raise CentroidDecodeError("implausible", f"offset {(x, y, z)} beyond {MAX_OFFSET} m")
    if not 0.0 <= degree <= MAX_DEGREE:
        raise CentroidDecodeError("implausible", f"degree {degree} outside 0..{MAX_DEGREE}")
    return CentroidRecord(got, (x, y, z), degree)
