"""A MAVLink 2 signature check that cannot be jammed.

pymavlink 2.4.50's ``MAVLink.check_signature`` records a stream's timestamp in
``signing.stream_timestamps`` *before* it compares the hash. One forged packet that copies
a genuine sender's (sysid, compid, link id) with a timestamp far in the future therefore
makes every later genuine packet of that stream "old" and rejected, without knowing the
key. :func:`check_signature` does the same checks in a safe order: the hash first, then the
replay rules (a known stream must increase; a new one may be at most one minute behind our
own timestamp), and only an authentic packet updates the table and our timestamp.
:func:`install_guard` puts it on a ``MAVLink`` object, where ``decode`` calls it.
"""

from __future__ import annotations

import hashlib
import hmac
import struct
import types
from typing import Any

SIGNATURE_BLOCK = 13
"""Bytes after the CRC: link id (1), timestamp (6), signature (6)."""
NEW_STREAM_WINDOW = 6000 * 1000
"""10 µs units (one minute) a new stream's timestamp may lag our own (as pymavlink)."""
JAM_SAFE = "_mavsign_guard"
_TIMESTAMP = struct.Struct("<IH")


def check_signature(mav: Any, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """True if ``msgbuf`` (a whole signed MAVLink 2 frame) is authentic and not a replay.

    ``mav`` is a pymavlink ``MAVLink`` object with ``signing.secret_key`` set. Rejected
    packets leave ``signing.stream_timestamps`` and ``signing.timestamp`` unchanged.
    """
    signing = mav.signing
    key = signing.secret_key
    if key is None or len(msgbuf) < SIGNATURE_BLOCK + 12:
        return False
    digest = hashlib.sha256(bytes(key) + bytes(msgbuf[:-6])).digest()[:6]
    if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
        return False
    link_id = msgbuf[-13]
    low, high = _TIMESTAMP.unpack(bytes(msgbuf[-12:-6]))
    timestamp = low + (high << 32)
    stream = (link_id, src_system, src_component)
    last = signing.stream_timestamps.get(stream)
    if last is not None:
        if timestamp <= last:
            return False
    elif timestamp + NEW_STREAM_WINDOW < signing.timestamp:
        return False
    signing.stream_timestamps[stream] = timestamp
    signing.timestamp = max(signing.timestamp, timestamp)
    return True


def install_guard(mav: Any) -> None:
    """Replace ``mav.check_signature`` (a pymavlink ``MAVLink`` object) by
    :func:`check_signature`; idempotent."""
    mav.check_signature = types.MethodType(check_signature, mav)
    setattr(mav, JAM_SAFE, True)
