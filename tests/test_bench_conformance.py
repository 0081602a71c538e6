"""``bench conformance`` without firmware: the answer summaries, the diff, the CLI, and the
README's table of the differences that remain (the same as KNOWN_DIFFERENCES)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.bench import answers
from swarm_bridge.bench import conformance as conf
from swarm_bridge.bench.exchange import statustexts
from swarm_bridge.cli import build_parser
from swarm_bridge.sitl.firmware import ARDUCOPTER, PX4

README = Path(__file__).resolve().parents[1] / "README.md"
SECTION = "### Conformance with the firmware"


def _statustext(severity: int, text: str, ident: int = 0, seq: int = 0) -> object:
    return mavlink.MAVLink_statustext_message(severity, text.encode(), ident, seq)


def test_text_kind_keeps_what_is_said_not_the_numbers() -> None:
    assert answers.text_kind("No such mode 99") == "No such mode #"
    assert answers.text_kind("Arm: LAND mode not armable") == "Arm"
    assert answers.text_kind("Arming denied: not in AUTO_LAND") == "Arming denied"


def test_chunked_statustext_is_joined_and_readiness_kept_apart() -> None:
    msgs = [_statustext(2, "Arming denied: Resolve system health failures firs", 7, 0),
            _statustext(6, "EKF3 IMU0 initialised"),
            _statustext(2, "t\t", 7, 1),
            _statustext(4, "No such mode 99")]
    assert statustexts(msgs) == [(2, "Arming denied: Resolve system health failures first"),
                                 (6, "EKF3 IMU0 initialised"), (4, "No such mode 99")]
    assert answers.texts(msgs) == ["No such mode 99"]  # INFO and readiness left out
    assert answers.texts(msgs, readiness=True)[0].endswith("failures first")


def test_a_loaded_sih_s_sensor_timeout_answers_no_step() -> None:
    # a full CI run: PX4 SIH said this during the unknown-mode step, under load
    msgs = [_statustext(2, "Accel #0 fail:  TIMEOUT!"), _statustext(3, "Gyro #1 fail:  TIMEOUT!"),
            _statustext(4, "No such mode 99")]
    assert answers.texts(msgs) == ["No such mode 99"]
    assert answers.texts(msgs, readiness=True) == ["No such mode 99"]


def test_param_record_keeps_only_the_answer_asked_for() -> None:
    spontaneous = mavlink.MAVLink_param_value_message(b"INS_GYROFFS_X", 0.1, 9, 1349, 65535)
    answer = mavlink.MAVLink_param_value_message(b"GUID_TIMEOUT", 3.0, 9, 1349, 65535)
    record = answers.param_record([spontaneous, answer], "GUID_TIMEOUT")
    assert record["param_values"] == 1 and record["name"] == "GUID_TIMEOUT"
    assert record["index"] == "by_name" and record["_value"] == 3.0
    assert answers.param_record([spontaneous], "NO_SUCH_PARAM")["param_values"] == 0


def test_diff_compares_key_fields_and_names_the_known_ones() -> None:
    firmware = {"arm while not ready": {"ack": "MAV_RESULT_FAILED", "_text": ["Arm: x"]},
                "SET_MODE valid": {"ack": None, "_mode": 5},
                "only firmware": {"count": 1}}
    sim = {"arm while not ready": {"ack": "MAV_RESULT_ACCEPTED", "_text": []},
           "SET_MODE valid": {"ack": None, "_mode": 4}}
    got = conf.diff(ARDUCOPTER, firmware, sim)
    assert [(d.step, d.field) for d in got] == [("arm while not ready", "ack"),
                                               ("only firmware", "count")]
    assert got[0].known and got[1].known is None and got[1].vehicle_sim == "-"
    assert conf.unexplained(got) == [got[1]]
    assert "NEW" in conf.format_report(ARDUCOPTER, got)


def _readme_rows() -> set[tuple[str, str, str]]:
    text = README.read_text()
    assert SECTION in text, f"README has no section {SECTION!r}"
    body = re.split(r"^#{1,3} ", text.split(SECTION, 1)[1], maxsplit=1, flags=re.M)[0]
    rows = set()
    for line in body.splitlines():
        cells = [c.strip().strip("`") for c in line.split("|")[1:-1]]
        if len(cells) >= 4 and cells[0] in (ARDUCOPTER, PX4):
            rows.add((cells[0], cells[1], cells[2]))
    return rows


def test_readme_lists_exactly_the_known_differences() -> None:
    known = {(kind, step, name) for kind, table in conf.KNOWN_DIFFERENCES.items()
             for step, name in table}
    assert _readme_rows() == known


@pytest.mark.parametrize("argv", [["bench", "conformance", "--kinds", "px4"],
                                  ["bench", "conformance"]])
def test_cli_parses(argv: list[str]) -> None:
    args = build_parser("bench").parse_args(argv)
    assert args.func is conf.run_bench and set(args.kinds) <= {ARDUCOPTER, PX4}
