"""How the answers of a scripted MAVLink exchange are summarised and compared.

A step's answer is a :data:`Record` of key fields (the COMMAND_ACK result, message types,
PARAM_VALUE name / type / index, the STATUSTEXT kind, ...); a :data:`Transcript` is the
records of one exchange by step. Fields whose name starts with ``_`` are kept for the
reader and never compared (values that legitimately differ: versions, parameter counts,
full texts, timings). :func:`diff` lists the compared fields that differ between two
transcripts. Used by :mod:`swarm_bridge.bench.conformance`.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.bench.exchange import REPLY_SEVERITY, statustexts

M = mavlink
NO_INDEX = 65535  # PARAM_VALUE.param_index of a value not sent as part of the list
INT_TYPES = (M.MAV_PARAM_TYPE_INT8, M.MAV_PARAM_TYPE_INT16, M.MAV_PARAM_TYPE_INT32)
READINESS_PREFIXES = ("PreArm", "Arm", "Preflight Fail", "Preflight fail", "Arming denied")
"""STATUSTEXT kinds that say why the autopilot will not arm: compared only in the arming
steps (the firmware repeats them on its own while it is not ready)."""
SENSOR_TIMEOUT_KINDS = ("Accel ## fail", "Gyro ## fail", "Mag ## fail", "Baro ## fail")
"""STATUSTEXT kinds of PX4's sensor voting ("Accel #0 fail: TIMEOUT!"): a SIH whose
lockstep a loaded host delays reports its simulated sensors late, in whichever step is
running. They answer no step and are never compared (vehicle_sim has no such sensors)."""

Record = dict[str, Any]
Transcript = dict[str, Record]


def result_name(result: int | None) -> str | None:
    """``MAV_RESULT_ACCEPTED`` for 0, ...; None stays None (no COMMAND_ACK)."""
    if result is None:
        return None
    entry = M.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else str(result)


def text_kind(text: str) -> str:
    """What a STATUSTEXT says, for comparison: the text before its first ``:`` (all of
    it without one), digits as ``#``."""
    head = text.split(":", 1)[0].strip()
    return re.sub(r"\d+", "#", head)


def texts(msgs: list[Any], readiness: bool = False) -> list[str]:
    """The STATUSTEXTs among ``msgs`` at :data:`REPLY_SEVERITY` or worse; readiness
    complaints only when ``readiness``; never a sensor timeout (:data:`SENSOR_TIMEOUT_KINDS`)."""
    return [text for severity, text in statustexts(msgs) if severity <= REPLY_SEVERITY
            and (readiness or not text_kind(text).startswith(READINESS_PREFIXES))
            and text_kind(text) not in SENSOR_TIMEOUT_KINDS]


def reply(msgs: list[Any], command: int | None = None, readiness: bool = False) -> Record:
    """The ack of ``command`` (if any) and the STATUSTEXTs among ``msgs``."""
    record: Record = {}
    if command is not None:
        ack = next((m for m in msgs if m.get_type() == "COMMAND_ACK" and m.command == command),
                   None)
        record["ack"] = result_name(None if ack is None else ack.result)
    said = texts(msgs, readiness)
    record["text"] = sorted({text_kind(t) for t in said})
    record["_text"] = said
    return record


def types_of(msgs: list[Any], among: frozenset[str]) -> list[str]:
    """The sorted message types of ``msgs`` that are in ``among``."""
    return sorted({m.get_type() for m in msgs} & among)


def param_record(msgs: list[Any], name: str | None = None, index: int | None = None,
                 ) -> Record:
    """The PARAM_VALUEs among ``msgs`` answering for ``name`` (or ``index``): how many,
    the first one's name, type and index (``by_name``: 65535, ArduPilot's answer to a
    request by name; ``table``: its place in the list), and the STATUSTEXTs. Other
    PARAM_VALUEs (ArduPilot saves calibration values on its own at boot) are left out."""
    values = [m for m in msgs if m.get_type() == "PARAM_VALUE"
              and (name is None or m.param_id == name)
              and (index is None or m.param_index == index)]
    record: Record = {"param_values": len(values)}
    if values:
        first = values[0]
        record.update(name=first.param_id, type=first.param_type,
                      index="by_name" if first.param_index == NO_INDEX else "table",
                      _value=first.param_value, _index=first.param_index,
                      _count=first.param_count)
    record.update(reply(msgs))
    return record


def decoded(msg: Any, bytewise: bool) -> float:
    """A PARAM_VALUE's value; with ``bytewise`` (PX4) an integer's bytes are the float's."""
    value = float(msg.param_value)
    if bytewise and msg.param_type in INT_TYPES:
        return float(struct.unpack("<i", struct.pack("<f", value))[0])
    return value


@dataclass(frozen=True)
class Difference:
    """One compared field that differs: ``step``, ``field``, both answers, and the
    reason when it is a known difference."""

    step: str
    field: str
    firmware: Any
    vehicle_sim: Any
    known: str | None = None


def _fields(record: Record) -> Iterator[str]:
    return (k for k in record if not k.startswith("_"))


def diff(firmware: Transcript, sim: Transcript,
         known: dict[tuple[str, str], str]) -> list[Difference]:
    """Every compared field of every step whose answers differ (a step or field one side
    lacks included), in script order; ``known`` gives the reason of an expected one by
    (step, field)."""
    out = []
    for step in dict.fromkeys([*firmware, *sim]):
        a, b = firmware.get(step, {}), sim.get(step, {})
        for name in dict.fromkeys([*_fields(a), *_fields(b)]):
            if a.get(name, "-") != b.get(name, "-"):
                out.append(Difference(step, name, a.get(name, "-"), b.get(name, "-"),
                                      known.get((step, name))))
    return out


def unexplained(differences: list[Difference]) -> list[Difference]:
    """The differences :data:`KNOWN_DIFFERENCES` does not explain."""
    return [d for d in differences if d.known is None]


def format_report(title: str, differences: list[Difference]) -> str:
    """A table of the differences for the terminal, under ``title``."""
    lines = [f"== {title}: {len(differences)} differences, "
             f"{len(unexplained(differences))} not known"]
    for d in differences:
        tag = "known" if d.known else "NEW"
        lines.append(f"  [{tag:5s}] {d.step} / {d.field}: firmware {d.firmware!r} | "
                     f"vehicle_sim {d.vehicle_sim!r}")
    return "\n".join(lines)
