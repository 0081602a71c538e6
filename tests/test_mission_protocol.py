"""The mission transfer protocol in process: upload, download, clear, broken transfers.

Expected answers are the real autopilots' (ArduCopter 4.7 SITL for ArduPilot, checked
with pymavlink; PX4's ``mavlink_mission.cpp``).
"""

from __future__ import annotations

from mission_support import (
    HOME,
    OTHER,
    Harness,
    ack,
    count,
    request,
    request_list,
    types,
    upload,
    wp,
)
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.mission import ARDUPILOT_TRANSFER, PX4_TRANSFER

ACCEPTED = mavlink.MAV_MISSION_ACCEPTED


def _three(first_home: bool) -> list:
    """Three waypoints, after a home placeholder when ``first_home`` (ArduPilot)."""
    first = int(first_home)
    items = [wp(first + i, lat=-35.36 + 0.001 * i) for i in range(3)]
    return ([wp(0, 0, 0, 0), *items]) if first_home else items


def test_ardupilot_counts_home_as_item_zero_and_serves_it() -> None:
    h = Harness(ARDUPILOT_TRANSFER)
    (reply,) = h.feed(request_list())
    assert reply.get_type() == "MISSION_COUNT" and reply.count == 1
    (item,) = h.feed(request(0))
    assert (item.get_type(), item.x, item.y, item.z) == ("MISSION_ITEM_INT", HOME.x, HOME.y,
                                                          HOME.z)


def test_ardupilot_upload_requests_legacy_form_and_keeps_home() -> None:
    h = Harness(ARDUPILOT_TRANSFER)
    out = upload(h, _three(first_home=True))
    assert types(out) == ["MISSION_REQUEST"] * 4 + ["MISSION_ACK"]
    assert out[-1].type == ACCEPTED
    assert h.proto.count() == 4
    assert h.proto.item(0).x == HOME.x  # uploaded item 0 does not move home
    (item,) = h.feed(request(2, int_form=False))
    assert item.get_type() == "MISSION_ITEM" and abs(item.x - (-35.359)) < 1e-5


def test_px4_upload_and_download_round_trip() -> None:
    h = Harness(PX4_TRANSFER)
    sent = _three(first_home=False)
    out = upload(h, sent)
    assert types(out) == ["MISSION_REQUEST_INT"] * 3 + ["MISSION_ACK"]
    (c,) = h.feed(request_list())
    assert c.count == 3
    got = [h.feed(request(i))[0] for i in range(3)]
    assert [(m.seq, m.x, m.y, m.z) for m in got] == [(m.seq, m.x, m.y, m.z) for m in sent]
    assert got[0].current == 1 and got[1].current == 0
    h.feed(ack(ACCEPTED))
    assert not h.proto.busy


def test_ardupilot_item_out_of_sequence_is_answered_and_transfer_goes_on() -> None:
    h = Harness(ARDUPILOT_TRANSFER)
    h.feed(count(2))
    (reply,) = h.feed(wp(1))
    assert reply.type == mavlink.MAV_MISSION_INVALID_SEQUENCE
    assert h.proto.busy
    assert types(h.feed(wp(0))) == ["MISSION_REQUEST"]


def test_px4_item_out_of_sequence_is_ignored_then_re_requested() -> None:
    h = Harness(PX4_TRANSFER)
    h.feed(count(2))
    assert h.feed(wp(1)) == []
    (again,) = h.tick(0.3)
    assert again.get_type() == "MISSION_REQUEST_INT" and again.seq == 0


def test_re_request_then_timeout_each_flavour() -> None:
    ap = Harness(ARDUPILOT_TRANSFER)
    ap.feed(count(2))
    assert types(ap.tick(1.1)) == ["MISSION_REQUEST"]
    out = []
    for _ in range(8):
        out += ap.tick(1.0)
    assert out[-1].get_type() == "MISSION_ACK"
    assert out[-1].type == mavlink.MAV_MISSION_OPERATION_CANCELLED
    assert not ap.proto.busy

    px = Harness(PX4_TRANSFER)
    px.feed(count(2))
    for _ in range(25):
        px.tick(0.25)
    assert "Operation timeout" in px.texts and not px.proto.busy


def test_ardupilot_new_count_restarts_upload_and_ignores_cancel_ack() -> None:
    h = Harness(ARDUPILOT_TRANSFER)
    h.feed(count(3))
    h.feed(wp(0))
    (first,) = h.feed(count(2))
    assert first.seq == 0  # restarted
    assert h.feed(ack(mavlink.MAV_MISSION_OPERATION_CANCELLED)) == []
    assert h.proto.busy


def test_px4_cancel_ack_drops_upload_and_keeps_old_mission() -> None:
    h = Harness(PX4_TRANSFER)
    upload(h, _three(first_home=False))
    h.feed(count(2))
    h.feed(wp(0, lat=10.0))
    h.feed(ack(mavlink.MAV_MISSION_OPERATION_CANCELLED))
    assert not h.proto.busy and h.proto.count() == 3
    assert h.proto.item(0).x == round(-35.36 * 1e7)


def test_px4_count_mid_upload_is_refused_busy() -> None:
    h = Harness(PX4_TRANSFER)
    h.feed(count(3))
    h.feed(wp(0))
    (reply,) = h.feed(count(2))
    assert reply.type == mavlink.MAV_MISSION_ERROR and "WPM: REJ. CMD: Busy" in h.texts
    assert h.proto.busy


def test_upload_from_another_peer_is_refused() -> None:
    ap = Harness(ARDUPILOT_TRANSFER)
    ap.feed(count(2))
    (reply,) = ap.feed(count(2), OTHER)
    assert reply.type == mavlink.MAV_MISSION_DENIED
    px = Harness(PX4_TRANSFER)
    px.feed(count(2))
    assert px.feed(wp(0), OTHER) == [] and "REJ. MIS ITEM: partner id mismatch" in px.texts


def test_unsupported_command_aborts_upload() -> None:
    for policy in (ARDUPILOT_TRANSFER, PX4_TRANSFER):
        h = Harness(policy)
        h.feed(count(2))
        h.feed(wp(0))
        (reply,) = h.feed(wp(1, command=31000))
        assert reply.type == mavlink.MAV_MISSION_UNSUPPORTED and not h.proto.busy


def test_ardupilot_broken_upload_leaves_items_written_so_far() -> None:
    h = Harness(ARDUPILOT_TRANSFER)
    upload(h, _three(first_home=True))
    h.feed(count(2))
    h.feed(wp(0))
    h.feed(wp(1, command=31000))
    assert h.proto.count() == 2  # truncated to the count, written through like ArduCopter


def test_bad_coordinates_are_refused_with_the_parameter() -> None:
    h = Harness(PX4_TRANSFER)
    h.feed(count(1))
    (reply,) = h.feed(wp(0, lat=95.0))
    assert reply.type == mavlink.MAV_MISSION_INVALID_PARAM5_X
    h.feed(count(1))
    (reply,) = h.feed(wp(0, alt=float("nan")))
    assert reply.type == mavlink.MAV_MISSION_INVALID_PARAM7


def test_download_requests_out_of_order() -> None:
    ap = Harness(ARDUPILOT_TRANSFER)
    upload(ap, _three(first_home=True))
    assert [ap.feed(request(s))[0].seq for s in (3, 1, 2)] == [3, 1, 2]
    (reply,) = ap.feed(request(7))
    assert reply.type == mavlink.MAV_MISSION_INVALID_SEQUENCE

    px = Harness(PX4_TRANSFER)
    upload(px, _three(first_home=False))
    px.feed(request_list())
    assert px.feed(request(0))[0].seq == 0
    assert px.feed(request(0))[0].seq == 0  # a repeated request is answered again
    (reply,) = px.feed(request(2))
    assert reply.type == mavlink.MAV_MISSION_ERROR
    assert "WPM: REJ. CMD: Req. WP was unexpected" in px.texts and not px.proto.busy


def test_download_during_upload() -> None:
    ap = Harness(ARDUPILOT_TRANSFER)
    ap.feed(count(2))
    (reply,) = ap.feed(request_list())
    assert reply.type == mavlink.MAV_MISSION_DENIED
    px = Harness(PX4_TRANSFER)
    px.feed(count(2))
    assert px.feed(request_list()) == []
    assert "Mission download request ignored, already active" in px.texts


def test_clear_all() -> None:
    ap = Harness(ARDUPILOT_TRANSFER)
    upload(ap, _three(first_home=True))
    (reply,) = ap.feed(mavlink.MAVLink_mission_clear_all_message(1, 1, 0))
    assert reply.type == ACCEPTED and ap.proto.count() == 0  # as ArduCopter: home comes back
    ap.proto.write_home()  # on arming
    assert ap.proto.count() == 1
    px = Harness(PX4_TRANSFER)
    upload(px, _three(first_home=False))
    (reply,) = px.feed(mavlink.MAVLink_mission_clear_all_message(1, 1, 255))
    assert reply.type == ACCEPTED and px.proto.count() == 0


def test_fence_and_rally_answers() -> None:
    ap = Harness(ARDUPILOT_TRANSFER)
    for m in (request_list(1), count(3, 2), mavlink.MAVLink_mission_clear_all_message(1, 1, 1)):
        (reply,) = ap.feed(m)
        assert reply.get_type() == "MISSION_ACK" and reply.type == mavlink.MAV_MISSION_UNSUPPORTED
    assert ap.feed(request(0, mission_type=1)) == []
    px = Harness(PX4_TRANSFER)
    rally = [wp(0, command=mavlink.MAV_CMD_NAV_RALLY_POINT, mission_type=2)]
    assert upload(px, rally)[-1].type == ACCEPTED and px.proto.count(2) == 1
    (reply,) = px.feed(count(1, 7))
    assert reply.type == mavlink.MAV_MISSION_INVALID  # PX4's answer for a type it lacks
    (reply,) = px.feed(request_list(7))
    assert reply.get_type() == "MISSION_COUNT" and reply.count == 0


def test_guided_goto_item() -> None:
    ap = Harness(ARDUPILOT_TRANSFER)
    (reply,) = ap.feed(wp(0, current=2))
    assert reply.type == ACCEPTED and ap.guided[0].current == 2
    ap.guided_ok = False
    (reply,) = ap.feed(wp(0, current=2))
    assert reply.type == mavlink.MAV_MISSION_ERROR
    px = Harness(PX4_TRANSFER)
    (reply,) = px.feed(wp(0, current=2))
    assert reply.type == mavlink.MAV_MISSION_ERROR and px.guided == []
    assert "IGN MISSION_ITEM: No transfer" in px.texts


def test_set_current_and_mission_current() -> None:
    ap = Harness(ARDUPILOT_TRANSFER)
    assert ap.proto.mission_current().mission_state == mavlink.MISSION_STATE_NO_MISSION
    upload(ap, _three(first_home=True))
    (echo,) = ap.feed(mavlink.MAVLink_mission_set_current_message(1, 1, 2))
    assert (echo.seq, echo.total) == (2, 3)
    assert ap.feed(mavlink.MAVLink_mission_set_current_message(1, 1, 9)) == []
    px = Harness(PX4_TRANSFER)
    assert px.proto.mission_current().total == 0xFFFF
    upload(px, _three(first_home=False))
    assert px.feed(mavlink.MAVLink_mission_set_current_message(1, 1, 2)) == []
    assert px.proto.mission.current == 2 and px.proto.mission_current().total == 3


def test_too_many_items() -> None:
    ap = Harness(ARDUPILOT_TRANSFER)
    (reply,) = ap.feed(count(5000))
    assert reply.type == mavlink.MAV_MISSION_NO_SPACE
    assert any(t.startswith("Only ") for t in ap.texts)


def test_legacy_item_form_is_converted() -> None:
    h = Harness(PX4_TRANSFER)
    h.feed(count(1))
    (reply,) = h.feed(mavlink.MAVLink_mission_item_message(
        1, 1, 0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1,
        0, 0, 0, 0, -35.3612345, 149.1654321, 12.5, 0))
    assert reply.type == ACCEPTED
    item = h.proto.item(0)
    # MISSION_ITEM carries float32 degrees: about 1e-6 deg, ~10 cm
    assert abs(item.x - -353612345) < 20 and abs(item.y - 1491654321) < 100
    assert item.z == 12.5
