"""Neighbour states of some age and the safety filter (swarm_bridge.flock.stale)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_bridge.flock.safety import MIN_GAP, SafetyFilter
from swarm_bridge.flock.stale import SlotMargin, age_margin

DS = 6.0
ACCEL = 5.0
TICK = 0.05  # s: the agent's 20 Hz control tick, command held in between
EXTRAPOLATION = 0.5  # s: agent.max_extrapolation


def make_filter() -> SafetyFilter:
    return SafetyFilter(dim=2, distance=DS, max_accel=ACCEL, speed_limit=10.0)


def follow_a_braking_leader(age: float, with_margin: bool, gap: float = 9.0,
                            speed: float = 5.0, seconds: float = 6.0) -> float:
    """A follower behind a leader, both east at ``speed``; the leader brakes at the
    barriers' braking acceleration (what the certificate lets a neighbour do), the
    follower sees it only ``age`` s late (its position advanced by the velocity it had,
    as the neighbour table does) and filters a zero nominal command. Returns the least
    true distance (m) over ``seconds``."""
    safety = make_filter()
    brake = safety.alpha
    p = np.array([[0.0, 0.0], [gap, 0.0]])
    v = np.array([[speed, 0.0], [speed, 0.0]])
    history: list[tuple[np.ndarray, np.ndarray]] = []
    lag = round(age / TICK)
    least = math.inf
    for _ in range(round(seconds / TICK)):
        history.append((p.copy(), v.copy()))
        seen_p, seen_v = history[max(0, len(history) - 1 - lag)]
        seen_age = min(lag, len(history) - 1) * TICK
        leader = np.concatenate([seen_p[1] + seen_v[1] * min(seen_age, EXTRAPOLATION),
                                 seen_v[1]])
        margin = (age_margin(np.array([seen_age]), np.array([np.linalg.norm(seen_v[1])]),
                             0.0, 0.0, ACCEL, EXTRAPOLATION).batch_of_one()
                  if with_margin else None)
        own = np.concatenate([p[0], v[0]])
        u_follower = safety(own[None], leader[None, None], np.ones((1, 1), dtype=bool),
                            np.zeros((1, 2)), margin)[0]
        for _ in range(10):
            h = TICK / 10
            u = np.array([u_follower, [-brake if v[1, 0] > 0.0 else 0.0, 0.0]])
            p = p + v * h + 0.5 * u * h * h
            v = v + u * h
            v[1, 0] = max(v[1, 0], 0.0)
            least = min(least, float(np.linalg.norm(p[1] - p[0])))
    return least


def test_a_fresh_leader_is_followed_at_the_safety_distance_without_a_margin() -> None:
    assert follow_a_braking_leader(0.0, with_margin=False) >= DS


@pytest.mark.parametrize("age", [0.5, 0.75, 1.0])
def test_a_leader_braking_unseen_for_its_age_is_kept_at_the_safety_distance(age: float) -> None:
    assert follow_a_braking_leader(age, with_margin=True) >= DS
    # the same states taken as exact: the follower closes in before it sees the brake
    assert follow_a_braking_leader(age, with_margin=False) < DS


def barrier(gap: np.ndarray, opening: np.ndarray, alpha: float) -> np.ndarray:
    """``h`` of the pairwise barrier (m/s) at ``|dp| - D`` = gap and opening speed."""
    return np.sqrt(4.0 * alpha * np.maximum(gap, MIN_GAP)) + opening


@settings(max_examples=300, deadline=None)
@given(st.floats(7.0, 40.0), st.floats(0.0, 2 * math.pi), st.floats(-10.0, 10.0),
       st.floats(-10.0, 10.0), st.floats(0.0, 1.0), st.floats(0.0, 1.0),
       st.floats(0.0, 2 * math.pi), st.floats(0.0, 1.0), st.floats(0.0, 2 * math.pi))
def test_the_worst_case_is_no_better_than_any_state_within_the_margin(
        rho: float, bearing: float, vx: float, vy: float, age: float, dp_share: float,
        dp_angle: float, dv_share: float, dv_angle: float) -> None:
    alpha = make_filter().alpha
    margin = age_margin(np.array([age]), np.array([0.0]), 0.0, 0.0, ACCEL, 1.0)
    seen = rho * np.array([math.cos(bearing), math.sin(bearing)])
    dv = np.array([vx, vy])  # v_j - v_i
    distance = float(margin.distance[0]) * dp_share
    speed = float(margin.speed[0]) * dv_share
    true_p = seen + distance * np.array([math.cos(dp_angle), math.sin(dp_angle)])
    true_v = dv + speed * np.array([math.cos(dv_angle), math.sin(dv_angle)])
    true_rho = float(np.linalg.norm(true_p))
    kept = DS + 0.25
    # h with dp = p_i - p_j: the opening speed is (p_j - p_i).(v_j - v_i) / |dp|
    truth = barrier(np.array(true_rho - kept), np.array(true_p @ true_v / true_rho), alpha)
    gap, opening, bend = margin.worst_case(np.array([rho - kept]), np.array([seen @ dv / rho]),
                                           np.array([dv @ dv]), np.array([rho]))
    assert barrier(gap, opening, alpha)[0] <= truth + 1e-9
    true_tangential = math.sqrt(max(true_v @ true_v - (true_p @ true_v / true_rho) ** 2, 0.0))
    assert bend[0] <= true_tangential**2 / true_rho + 1e-9


def test_a_zero_margin_keeps_the_exact_filter() -> None:
    safety = make_filter()
    rng = np.random.default_rng(4)
    own = np.hstack([rng.uniform(-10, 10, (6, 2)), rng.normal(0, 2, (6, 2))])
    others = np.hstack([rng.uniform(-10, 10, (6, 5, 2)), rng.normal(0, 2, (6, 5, 2))]
                       ).reshape(6, 5, 4)
    valid = rng.random((6, 5)) < 0.8
    nominal = rng.normal(0, 3, (6, 2))
    zero = SlotMargin(np.zeros((6, 5)), np.zeros((6, 5)))
    np.testing.assert_allclose(safety(own, others, valid, nominal, zero),
                               safety(own, others, valid, nominal), atol=1e-7)
    G, h = safety.constraints(own, others, valid, zero)
    G0, h0 = safety.constraints(own, others, valid)
    np.testing.assert_array_equal(G, G0)
    np.testing.assert_allclose(h, h0, rtol=1e-9, atol=1e-9)


def test_an_older_state_leaves_more_unknown() -> None:
    ages = np.array([0.0, 0.05, 0.2, 0.5, 1.0])
    margin = age_margin(ages, np.zeros(5), 0.0, 0.0, ACCEL, EXTRAPOLATION)
    assert margin.distance[0] == 0.0 and margin.speed[0] == 0.0
    assert np.all(np.diff(margin.distance) > 0.0) and np.all(np.diff(margin.speed) > 0.0)
    # the own fix's age counts like the neighbour's
    both = age_margin(np.array([0.2]), np.zeros(1), 0.2, 0.0, ACCEL, EXTRAPOLATION)
    alone = age_margin(np.array([0.4]), np.zeros(1), 0.0, 0.0, ACCEL, EXTRAPOLATION)
    np.testing.assert_allclose([both.distance, both.speed], [alone.distance, alone.speed])
    # a sender's clock ahead gives a negative age: no margin, never a negative one
    ahead = age_margin(np.array([-0.3]), np.zeros(1), 0.0, 0.0, ACCEL, EXTRAPOLATION)
    assert ahead.distance[0] == 0.0 and ahead.speed[0] == 0.0


def test_the_part_of_an_age_not_extrapolated_counts_at_the_neighbours_speed() -> None:
    still = age_margin(np.array([0.8]), np.array([0.0]), 0.0, 0.0, ACCEL, EXTRAPOLATION)
    moving = age_margin(np.array([0.8]), np.array([4.0]), 0.0, 0.0, ACCEL, EXTRAPOLATION)
    assert moving.distance[0] > still.distance[0] and moving.speed[0] == still.speed[0]
    within = age_margin(np.array([0.4]), np.array([4.0]), 0.0, 0.0, ACCEL, EXTRAPOLATION)
    assert within.distance[0] == age_margin(np.array([0.4]), np.array([0.0]), 0.0, 0.0,
                                            ACCEL, EXTRAPOLATION).distance[0]
