"""``mavsign``: key files, restart-safe signing timestamps, and the anti-jam signature check.

pymavlink 2.4.50's own ``check_signature`` stores a stream's timestamp before comparing the
hash; the first test reproduces the jam that allows, the next ones show the guard stops it.
"""

from __future__ import annotations

import struct

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

import mavsign

KEY = bytes(range(32))
ONE_HOUR = 3600 * 100_000  # signing-timestamp units


def _endpoint(key: bytes | None, *, sysid: int = 1, timestamp: int | None = None,
              guard: bool = False) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 0
        mav.signing.timestamp = (mavsign.signing_timestamp(1.7e9) if timestamp is None
                                 else timestamp)
    if guard:
        mavsign.install_guard(mav)
    return mav


def _heartbeat(sender: mavlink.MAVLink) -> bytes:
    return bytes(sender.heartbeat_encode(2, 3, 0, 0, 4).pack(sender))


def _forge(genuine: bytes, future: int) -> bytes:
    """The genuine frame's header (sysid, compid) and link id, a later timestamp, and a
    signature the forger cannot compute (the genuine one, now wrong)."""
    forged = bytearray(genuine)
    forged[-12:-6] = struct.pack("<IH", future & 0xFFFFFFFF, future >> 32)
    return bytes(forged)


def _accepts(receiver: mavlink.MAVLink, frame: bytes) -> bool:
    try:
        return receiver.decode(bytearray(frame)).get_type() == "HEARTBEAT"
    except mavlink.MAVError:
        return False


def _jam(receiver: mavlink.MAVLink, n: int = 20) -> tuple[int, int]:
    """Genuine packets accepted before and after one forged future-timestamped packet."""
    sender = _endpoint(KEY)
    before = sum(_accepts(receiver, _heartbeat(sender)) for _ in range(n))
    forged = _forge(_heartbeat(sender), sender.signing.timestamp + ONE_HOUR)
    assert not _accepts(receiver, forged)
    after = sum(_accepts(receiver, _heartbeat(sender)) for _ in range(n))
    return before, after


def test_stock_pymavlink_is_jammed_by_one_forged_packet():
    before, after = _jam(_endpoint(KEY))
    assert before == 20
    assert after == 0   # every later genuine packet is "old": the stream is jammed


def test_guard_is_not_jammed():
    before, after = _jam(_endpoint(KEY, guard=True))
    assert (before, after) == (20, 20)


def test_guard_still_rejects_replays_old_streams_and_wrong_keys():
    receiver = _endpoint(KEY, guard=True)
    sender = _endpoint(KEY)
    first = _heartbeat(sender)
    assert _accepts(receiver, first)
    assert not _accepts(receiver, first)                       # replay
    stale = _endpoint(KEY, sysid=9, timestamp=receiver.signing.timestamp - 2 * 6000 * 1000)
    assert not _accepts(receiver, _heartbeat(stale))           # new stream > 1 min behind
    assert not _accepts(receiver, _heartbeat(_endpoint(bytes(32), sysid=3)))   # wrong key
    assert not _accepts(receiver, _heartbeat(_endpoint(None, sysid=4)))        # unsigned
    assert len(receiver.signing.stream_timestamps) == 1       # only the authentic stream


def test_guard_accepts_a_new_stream_and_follows_its_clock():
    receiver = _endpoint(KEY, guard=True)
    ahead = receiver.signing.timestamp + ONE_HOUR
    assert _accepts(receiver, _heartbeat(_endpoint(KEY, sysid=5, timestamp=ahead)))
    assert receiver.signing.timestamp == ahead   # our next signature is not behind it


def test_key_files(tmp_path):
    path = tmp_path / "k.key"
    mavsign.write_key(path, KEY)
    assert path.read_text() == KEY.hex() + "\n"
    assert mavsign.read_key(path) == KEY
    assert len(mavsign.new_key()) == 32 and mavsign.new_key() != mavsign.new_key()


@pytest.mark.parametrize(("text", "message"), [
    ("ab" * 31, "64 hex characters"), ("zz" * 32, "not hexadecimal"),
    ("ab" * 32 + "\nab", "64 hex characters"), ("", "64 hex characters"),
])
def test_bad_key_files(tmp_path, text, message):
    path = tmp_path / "bad.key"
    path.write_text(text)
    with pytest.raises(mavsign.KeyFileError, match=message) as info:
        mavsign.read_key(path)
    assert str(path) in str(info.value)
    with pytest.raises(mavsign.KeyFileError, match="cannot read"):
        mavsign.read_key(tmp_path / "missing.key")
    with pytest.raises(ValueError, match="32 bytes"):
        mavsign.write_key(path, b"short")


def test_timestamps_never_go_backwards(tmp_path):
    store = mavsign.TimestampStore(tmp_path / "ts")
    assert store.load() == 0
    assert store.initial(1.7e9) == mavsign.signing_timestamp(1.7e9)
    store.save(mavsign.signing_timestamp(1.8e9))
    assert store.initial(1.7e9) == mavsign.signing_timestamp(1.8e9) + 1   # clock went back
    assert store.initial(0.0) == mavsign.signing_timestamp(1.8e9) + 1     # no RTC at all
    assert store.initial(1.9e9) == mavsign.signing_timestamp(1.9e9)
    (tmp_path / "ts").write_text("garbage")
    assert store.load() == 0
    assert mavsign.signing_timestamp(1420070400 + 1.5) == 150_000
