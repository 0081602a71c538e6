"""A raw MAVLink ground-station session for scripted exchanges: send, then collect replies.

:class:`Exchange` is a pymavlink connection (MAVLink 2, source system 255, component 190,
a GCS HEARTBEAT every second) with a receive loop that keeps every message of a window:
:meth:`Exchange.command` sends a COMMAND_LONG / COMMAND_INT and returns its COMMAND_ACK
and the STATUSTEXTs around it, :meth:`Exchange.collect` whatever arrived for some seconds.
Used by :mod:`swarm_bridge.bench.conformance`; it knows nothing of the script.
"""

from __future__ import annotations

import contextlib
import math
import socket
import time
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

GCS_SYSID = 255
GCS_COMPONENT = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190
HEARTBEAT_EVERY = 1.0  # s
ACK_TIMEOUT = 5.0  # s a command's COMMAND_ACK may take (a loaded PX4 SITL is slow)
GRACE = 1.2  # s after an answer during which further replies (STATUSTEXT) are kept: PX4
# sends its texts about a second after the COMMAND_ACK
RECEIVE_BUFFER = 4 << 20  # bytes: PX4's onboard link streams fast; no datagram is lost
REPLY_SEVERITY = mavlink.MAV_SEVERITY_WARNING
"""STATUSTEXTs at this severity or worse count as answers (refusals are WARNING /
CRITICAL; the firmware's INFO chatter during boot is not an answer)."""


def statustext_of(msg: Any) -> str:
    """The text of a STATUSTEXT, without its NUL padding."""
    text = msg.text
    if isinstance(text, bytes):
        text = text.decode("ascii", errors="replace")
    return str(text).split("\x00", 1)[0]


def statustexts(msgs: list[Any]) -> list[tuple[int, str]]:
    """(severity, text) of the STATUSTEXTs among ``msgs``, a text sent in chunks (PX4:
    same ``id``, ``chunk_seq`` 0, 1, ...) joined, trailing white space stripped."""
    out: list[list[Any]] = []
    by_id: dict[int, list[Any]] = {}
    for m in msgs:
        if m.get_type() != "STATUSTEXT":
            continue
        chunk = statustext_of(m)
        if m.chunk_seq and (m.id in by_id or out):  # a lost first chunk: the last text's
            (by_id.get(m.id) or out[-1])[1] += chunk
            continue
        entry = [m.severity, chunk]
        out.append(entry)
        if m.id:
            by_id[m.id] = entry
    return [(severity, text.rstrip()) for severity, text in out]


def source_system(msg: Any) -> int:
    """The sender's system id; for a message pymavlink's dialect lacks (``UNKNOWN_<id>``)
    read from the frame header."""
    if msg.get_type().startswith("UNKNOWN_"):
        buf = msg.get_msgbuf()
        return int(buf[5] if buf[0] == mavlink.PROTOCOL_MARKER_V2 else buf[3])
    return int(msg.get_srcSystem())


class Exchange:
    """One GCS session with an autopilot (``connection``: any pymavlink string).

    ``target`` is the autopilot's system id (component 1); ``grace`` (s) how long after
    an answer further replies are waited for. :attr:`latest` keeps the newest message of
    every type seen.
    """

    def __init__(self, connection: str, target: int, grace: float = GRACE) -> None:
        self.conn = mavutil.mavlink_connection(connection, source_system=GCS_SYSID,
                                               source_component=GCS_COMPONENT,
                                               robust_parsing=True)
        old = self.conn.mav
        self.conn.mav = mavlink.MAVLink(self.conn, srcSystem=GCS_SYSID,
                                        srcComponent=GCS_COMPONENT)
        self.conn.mav.robust_parsing = old.robust_parsing
        self.conn.WIRE_PROTOCOL_VERSION = mavlink.WIRE_PROTOCOL_VERSION
        port = getattr(self.conn, "port", None)
        if isinstance(port, socket.socket) and port.type == socket.SOCK_DGRAM:
            port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
        self.target = target
        self.grace = grace
        self.latest: dict[str, Any] = {}
        self._next_heartbeat = 0.0

    @property
    def mav(self) -> Any:
        """The connection's MAVLink 2 encoder."""
        return self.conn.mav

    def close(self) -> None:
        """Close the connection."""
        with contextlib.suppress(OSError):
            self.conn.close()

    def _heartbeat(self) -> None:
        now = time.monotonic()
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + HEARTBEAT_EVERY
            with contextlib.suppress(OSError):
                self.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                        0, 0, 0)

    def collect(self, seconds: float,
                until: Callable[[Any], bool] | None = None) -> list[Any]:
        """Every message from the target for ``seconds`` (or until ``until(msg)`` holds,
        that message included)."""
        got: list[Any] = []
        end = time.monotonic() + seconds
        while True:
            self._heartbeat()
            left = end - time.monotonic()
            if left <= 0:
                return got
            msg = self.conn.recv_match(blocking=True, timeout=min(left, 0.1))
            if msg is None or source_system(msg) != self.target:
                continue
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                continue
            self.latest[mtype] = msg
            got.append(msg)
            if until is not None and until(msg):
                return got

    def wait(self, mtype: str, timeout: float,
             cond: Callable[[Any], bool] | None = None) -> Any | None:
        """The next ``mtype`` message (satisfying ``cond``) within ``timeout`` s, or None."""
        got = self.collect(timeout, lambda m: m.get_type() == mtype
                           and (cond is None or cond(m)))
        last = got[-1] if got else None
        if last is not None and last.get_type() == mtype and (cond is None or cond(last)):
            return last
        return None

    def answer(self, until: Callable[[Any], bool], timeout: float = ACK_TIMEOUT) -> list[Any]:
        """Messages up to the one satisfying ``until`` (or ``timeout``), then
        :attr:`grace` s more."""
        got = self.collect(timeout, until)
        return got + self.collect(self.grace)

    def command(self, command: int, params: tuple[float, ...] = (), *, use_int: bool = False,
                frame: int = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                timeout: float = ACK_TIMEOUT) -> list[Any]:
        """Send ``command`` (params 1..7; NaN-free for COMMAND_INT's x, y) as COMMAND_LONG
        or COMMAND_INT; return what came back until its COMMAND_ACK and a grace period."""
        p = list(params) + [0.0] * (7 - len(params))
        if use_int:
            x, y = (int(v) if math.isfinite(v) else 0 for v in p[4:6])
            self.mav.command_int_send(self.target, 1, frame, command, 0, 0,
                                      *p[:4], x, y, p[6])
        else:
            self.mav.command_long_send(self.target, 1, command, 0, *p)
        return self.answer(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command,
                           timeout)
