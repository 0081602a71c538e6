"""The README's table of the messages and commands each flavour handles stays honest: every
MAV_CMD in the command table, every handled incoming message, every mission protocol
message and every telemetry message appears in it, and it names nothing the code lacks."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim import Vehicle
from vehicle_sim.vehicle.flavour import FLAVOURS
from vehicle_sim.vehicle.missions import MESSAGE_IDS as MISSION_IDS
from vehicle_sim.vehicle.state import Home

README = Path(__file__).resolve().parents[1] / "README.md"
SECTION = "### Messages and commands each flavour handles"
NAME = re.compile(r"`([A-Z][A-Z0-9_]+)`")


def _first_column_names() -> set[str]:
    """The backquoted names in the first column of every table row of the section."""
    text = README.read_text()
    assert SECTION in text, f"README has no section {SECTION!r}"
    body = text.split(SECTION, 1)[1]
    body = re.split(r"^#{1,3} ", body, maxsplit=1, flags=re.M)[0]
    names: set[str] = set()
    for line in body.splitlines():
        if line.startswith("|") and not line.startswith("|---"):
            names.update(NAME.findall(line.split("|")[1]))
    return names


def _message_name(msgid: int) -> str:
    return mavlink.mavlink_map[msgid].msgname


@pytest.fixture(scope="module")
def names() -> set[str]:
    return _first_column_names()


@pytest.mark.parametrize("flavour", FLAVOURS)
def test_every_command_and_message_is_in_the_readme(names: set[str], flavour: str) -> None:
    v = Vehicle(1, flavour, Home(47.0, 8.0, 400.0))
    commands = {mavlink.enums["MAV_CMD"][c].name for c in v.commands.table}
    incoming = {_message_name(m) for m in v._handlers}
    telemetry = {_message_name(m) for m in v.telemetry.senders}
    for kind, wanted in (("MAV_CMD", commands), ("incoming message", incoming),
                         ("mission message", {_message_name(m) for m in MISSION_IDS}),
                         ("telemetry message", telemetry)):
        missing = sorted(wanted - names)
        assert not missing, f"{flavour}: {kind}s missing from the README table: {missing}"


def test_the_readme_names_nothing_the_code_lacks(names: set[str]) -> None:
    known: set[str] = set()
    for flavour in FLAVOURS:
        v = Vehicle(1, flavour, Home(47.0, 8.0, 400.0))
        known |= {mavlink.enums["MAV_CMD"][c].name for c in v.commands.table}
        known |= {_message_name(m) for m in (*v._handlers, *v.telemetry.senders)}
    assert not sorted(names - known), f"README lists what no flavour handles: {names - known}"
