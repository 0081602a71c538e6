"""The agent's phase transition table: every phase has its row, the documented lifecycle
is allowed, anything else raises."""

from __future__ import annotations

import logging

import pytest

from swarm_bridge.agent.phases import TERMINAL, TRANSITIONS, AgentPhase, Lifecycle, PhaseError

P = AgentPhase
LIFE = [P.CONNECTING, P.CONFIGURING, P.TAKING_OFF, P.READY, P.FLOCKING, P.HOLDING, P.FLOCKING,
        P.LANDING, P.DONE]


def lifecycle() -> Lifecycle:
    return Lifecycle(logging.getLogger("test"))


def test_every_phase_has_a_row_and_only_known_targets() -> None:
    assert set(TRANSITIONS) == set(AgentPhase)
    for targets in TRANSITIONS.values():
        assert targets <= set(AgentPhase)


def test_the_documented_lifecycle_is_allowed() -> None:
    life = lifecycle()
    for phase in LIFE[1:]:
        assert life.move(phase, "test")
    assert life.phase is P.DONE


@pytest.mark.parametrize("start", [P.CONFIGURING, P.TAKING_OFF, P.READY, P.FLOCKING,
                                   P.HOLDING])
def test_a_pilot_can_take_over_from_every_phase_in_control(start: AgentPhase) -> None:
    assert P.PILOT in TRANSITIONS[start]


def test_failure_only_while_taking_control() -> None:
    assert {p for p, out in TRANSITIONS.items() if P.FAILED in out} == {
        P.CONNECTING, P.CONFIGURING, P.TAKING_OFF}


def test_terminal_phases_have_no_way_out_and_pilot_only_a_reboot() -> None:
    for phase in TERMINAL:
        assert TRANSITIONS[phase] == frozenset()
    assert TRANSITIONS[P.PILOT] == {P.REBOOTED, P.CONFIGURING}


@pytest.mark.parametrize("start", [P.CONFIGURING, P.TAKING_OFF, P.READY, P.FLOCKING,
                                   P.HOLDING, P.LANDING, P.PILOT])
def test_a_reboot_can_end_every_phase_in_control(start: AgentPhase) -> None:
    assert P.REBOOTED in TRANSITIONS[start]


@pytest.mark.parametrize("path", [(P.CONNECTING, P.FLOCKING), (P.CONNECTING, P.READY),
                                  (P.CONFIGURING, P.FLOCKING), (P.LANDING, P.FLOCKING),
                                  (P.READY, P.FAILED), (P.LANDING, P.PILOT)])
def test_an_illegal_transition_raises(path: tuple[AgentPhase, AgentPhase]) -> None:
    life = Lifecycle(logging.getLogger("test"), path[0])
    with pytest.raises(PhaseError, match=f"{path[0].value} -> {path[1].value}"):
        life.move(path[1], "test")
    assert life.phase is path[0]


def test_nothing_leaves_done_or_failed() -> None:
    for end in TERMINAL:
        for phase in AgentPhase:
            life = Lifecycle(logging.getLogger("test"), end)
            if phase is end:
                assert not life.move(phase, "same phase: no move")
            else:
                with pytest.raises(PhaseError):
                    life.move(phase, "test")
