"""Hypothesis fuzzing of the mission transfer handler, both flavours.

Random sequences of mission messages from two peers, with random field values and random
pauses, go through :class:`MissionProtocol`. Whatever arrives, the handler never raises,
every reply packs as a valid MAVLink frame, the stored items are numbered in order, and
once the peers fall silent no transfer stays open past the policy's timeout.
"""

from __future__ import annotations

import math
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mission_support import GCS, OTHER, Harness
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.mission import ARDUPILOT_TRANSFER, PX4_TRANSFER

FUZZ = settings(deadline=None, max_examples=300, suppress_health_check=[HealthCheck.too_slow])

_SEQ = st.integers(0, 6) | st.integers(0, 2**16 - 1)
_TYPE = st.sampled_from([0, 0, 0, 1, 2, 255]) | st.integers(0, 255)
_FLOAT = st.sampled_from([0.0, 1.0, 2.0, -1.0, 10.0, math.nan, math.inf]) | st.floats(width=32)
_COMMAND = st.sampled_from([16, 17, 19, 20, 21, 22, 177, 178, 5000, 5100]) | st.integers(
    0, 2**16 - 1)
_I32 = st.integers(-(2**31), 2**31 - 1)


def _item(int_form: bool) -> st.SearchStrategy[Any]:
    xy = _I32 if int_form else _FLOAT
    cls = (mavlink.MAVLink_mission_item_int_message if int_form
           else mavlink.MAVLink_mission_item_message)
    return st.builds(lambda *a: cls(1, 1, *a), _SEQ, st.sampled_from([0, 2, 3, 6, 1, 200]),
                     _COMMAND, st.integers(0, 3), st.integers(0, 1), _FLOAT, _FLOAT, _FLOAT,
                     _FLOAT, xy, xy, _FLOAT, _TYPE)


_MESSAGE = st.one_of(
    st.builds(lambda n, t: mavlink.MAVLink_mission_count_message(1, 1, n, t),
              st.integers(0, 6) | st.integers(0, 2**16 - 1), _TYPE),
    st.builds(lambda t: mavlink.MAVLink_mission_request_list_message(1, 1, t), _TYPE),
    st.builds(lambda s, t: mavlink.MAVLink_mission_request_int_message(1, 1, s, t), _SEQ, _TYPE),
    st.builds(lambda s, t: mavlink.MAVLink_mission_request_message(1, 1, s, t), _SEQ, _TYPE),
    _item(True), _item(False),
    st.builds(lambda r, t: mavlink.MAVLink_mission_ack_message(1, 1, r, t),
              st.integers(0, 15) | st.integers(0, 255), _TYPE),
    st.builds(lambda t: mavlink.MAVLink_mission_clear_all_message(1, 1, t), _TYPE),
    st.builds(lambda s: mavlink.MAVLink_mission_set_current_message(1, 1, s), _SEQ),
)
_STEP = st.tuples(_MESSAGE, st.sampled_from([GCS, GCS, GCS, OTHER]),
                  st.sampled_from([0.0, 0.0, 0.1, 0.3, 1.2, 6.0]))


def _check(h: Harness, steps: list[tuple[Any, tuple[int, int], float]]) -> None:
    packer = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    for msg, peer, pause in steps:
        h.tick(pause)
        h.feed(msg, peer)
    for reply in h.sent:
        assert packer.parse_char(reply.pack(packer)) is not None
    for items in h.proto.mission.items.values():
        assert [i.seq for i in items] == list(range(len(items)))
    for _ in range(int(h.policy.timeout_s / 0.5) + 2):
        h.tick(0.5)
    assert not h.proto.busy


@FUZZ
@given(st.lists(_STEP, max_size=40))
def test_ardupilot_transfer_handler_survives_any_sequence(steps: list) -> None:
    _check(Harness(ARDUPILOT_TRANSFER), steps)


@FUZZ
@given(st.lists(_STEP, max_size=40))
def test_px4_transfer_handler_survives_any_sequence(steps: list) -> None:
    _check(Harness(PX4_TRANSFER), steps)


@FUZZ
@given(st.lists(_STEP, max_size=30), st.integers(1, 5))
def test_upload_after_any_sequence_still_works(steps: list, n: int) -> None:
    for policy in (ARDUPILOT_TRANSFER, PX4_TRANSFER):
        h = Harness(policy)
        _check(h, steps)
        replies = h.feed(mavlink.MAVLink_mission_count_message(1, 1, n, 0))
        while replies and replies[-1].get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
            seq = replies[-1].seq
            replies = h.feed(mavlink.MAVLink_mission_item_int_message(
                1, 1, seq, 6, 16, 0, 1, 0, 0, 0, 0, -353600000 + seq, 1491600000, 10.0, 0))
        assert replies[-1].get_type() == "MISSION_ACK"
        assert replies[-1].type == mavlink.MAV_MISSION_ACCEPTED
        assert h.proto.count() == n
