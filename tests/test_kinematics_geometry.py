"""Kinematics (Eq. 2) and the geometry helpers (wrap_angle, segment_distance).

Every expected value is computed here by hand from the paper (Section 3.2, Eq. 2) with the
units of /work/shared/reference/units-and-geometry.md (metres, rad CCW from +x, m/s, y up).
Scenarios are placed exactly with `SwarmEnv.reset(scenario=...)`; bad actions and
placements: tests/test_env_bad_input.py; swept collisions / arrivals and episode status:
tests/test_swept_and_status.py.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from swarmctl.config import EnvConfig
from swarmctl.env import SwarmEnv
from swarmctl.env.geometry import segment_distance, wrap_angle
from tests.helpers import hand_wrap
from tests.placement import act, make_env, scenario, state_of, uav

REL = 1e-9

# Role limits of Section 5.1.
LEADER = dict(v_min=100.0, v_max=200.0, a_max=3.0, w_max=0.6)
WINGMAN = dict(v_min=100.0, v_max=500.0, a_max=8.0, w_max=1.2)


# ----------------------------------------------------------------------------- helpers


def euler(state, action, role, dt):
    """Eq. (2), explicit Euler: position with v(t), psi(t); then v += a dt (clipped), psi += w dt."""
    x, y, psi, v = state
    a = min(max(action[0], -1.0), 1.0) * role["a_max"]
    w = min(max(action[1], -1.0), 1.0) * role["w_max"]
    x_new = x + v * math.cos(psi) * dt
    y_new = y + v * math.sin(psi) * dt
    v_new = min(max(v + a * dt, role["v_min"]), role["v_max"])
    psi_new = hand_wrap(psi + w * dt)
    return (x_new, y_new, psi_new, v_new)


def assert_state(env, i, expected):
    got = state_of(env, i)
    assert got[0] == pytest.approx(expected[0], rel=REL, abs=1e-9)
    assert got[1] == pytest.approx(expected[1], rel=REL, abs=1e-9)
    assert got[2] == pytest.approx(expected[2], rel=REL, abs=1e-12)
    assert got[3] == pytest.approx(expected[3], rel=REL, abs=1e-12)


# ----------------------------------------------------------------------------- kinematics (Eq. 2)


def test_one_step_matches_eq2_dt1():
    env = make_env()
    leader = (5000.0, 4000.0, 0.3, 150.0)
    wing = (4700.0, 4000.0, -1.0, 250.0)
    env.reset(scenario=scenario(uav(*leader), [uav(*wing)]))
    env.step(act((0.5, -0.25), (-0.75, 1.0)))
    # Hand-computed: leader x = 5000 + 150 cos 0.3, v = 150 + 0.5*3, psi = 0.3 - 0.25*0.6.
    exp_leader = (5000.0 + 150.0 * math.cos(0.3), 4000.0 + 150.0 * math.sin(0.3), 0.15, 151.5)
    # wingman: x = 4700 + 250 cos(-1), v = 250 - 0.75*8 = 244, psi = -1 + 1.2 = 0.2.
    exp_wing = (4700.0 + 250.0 * math.cos(-1.0), 4000.0 + 250.0 * math.sin(-1.0), 0.2, 244.0)
    assert_state(env, 0, exp_leader)
    assert_state(env, 1, exp_wing)
    assert exp_leader == pytest.approx(euler(leader, (0.5, -0.25), LEADER, 1.0))
    assert exp_wing == pytest.approx(euler(wing, (-0.75, 1.0), WINGMAN, 1.0))


def test_position_uses_speed_and_heading_of_time_t():
    """The move of step t uses v(t), psi(t), not the updated ones (Eq. 2, not semi-implicit)."""
    env = make_env()
    env.reset(scenario=scenario(uav(5000, 4000, 0.0, 150.0), [uav(4700, 4000, 0.0, 150.0)]))
    env.step(act((1.0, 1.0), (1.0, 1.0)))
    assert env.pos[0, 0, 0] == pytest.approx(5150.0, rel=REL)
    assert env.pos[0, 0, 1] == pytest.approx(4000.0, rel=REL)
    assert env.speed[0, 0] == pytest.approx(153.0, rel=REL)
    assert env.heading[0, 0] == pytest.approx(0.6, rel=REL)
    assert env.pos[0, 1, 0] == pytest.approx(4850.0, rel=REL)
    assert env.speed[0, 1] == pytest.approx(158.0, rel=REL)
    assert env.heading[0, 1] == pytest.approx(1.2, rel=REL)


def test_several_steps_dt_01():
    env = make_env(wingmen=2, dt=0.1)
    states = [(3000.0, 3000.0, 0.4, 120.0), (2800.0, 3200.0, 2.5, 300.0), (3100.0, 2700.0, -2.9, 110.0)]
    roles = [LEADER, WINGMAN, WINGMAN]
    env.reset(scenario=scenario(uav(*states[0]), [uav(*states[1]), uav(*states[2])]))
    seq = [
        [(1.0, 0.5), (-1.0, 1.0), (0.3, -1.0)],
        [(0.2, -0.7), (0.0, 1.0), (-0.4, -1.0)],
        [(-0.6, 0.1), (1.0, 0.9), (0.9, -0.2)],
        [(0.0, 0.0), (-0.5, -0.5), (1.0, 1.0)],
        [(1.0, -1.0), (0.25, 0.75), (-1.0, -1.0)],
    ]
    for actions in seq:
        env.step(act(*actions))
        states = [euler(s, a, r, 0.1) for s, a, r in zip(states, actions, roles)]
        for i, s in enumerate(states):
            assert_state(env, i, s)
    # Spot check by hand of step 1 for the leader: v = 120 + 1*3*0.1, psi = 0.4 + 0.5*0.6*0.1.
    env.reset(scenario=scenario(uav(3000, 3000, 0.4, 120.0), [uav(2800, 3200, 2.5, 300.0), uav(3100, 2700, -2.9, 110.0)]))
    env.step(act(*seq[0]))
    assert_state(env, 0, (3000.0 + 12.0 * math.cos(0.4), 3000.0 + 12.0 * math.sin(0.4), 0.43, 120.3))


def test_speed_clipped_at_both_limits():
    env = make_env(wingmen=3)
    env.reset(
        scenario=scenario(
            uav(5000, 4000, 0.0, 199.0),
            [uav(5000, 3000, 0.0, 495.0), uav(5000, 2000, 0.0, 105.0), uav(5000, 5000, 0.0, 300.0)],
        )
    )
    env.step(act((1.0, 0.0), (1.0, 0.0), (-1.0, 0.0), (0.5, 0.0)))
    np.testing.assert_allclose(env.speed[0], [200.0, 500.0, 100.0, 304.0], rtol=REL)
    # The move used the unclipped speed of time t.
    np.testing.assert_allclose(env.pos[0, :, 0], [5199.0, 5495.0, 5105.0, 5300.0], rtol=REL)
    # Leader at the lower limit.
    env.reset(
        scenario=scenario(
            uav(5000, 4000, 0.0, 101.0),
            [uav(5000, 3000, 0.0, 100.0), uav(5000, 2000, 0.0, 500.0), uav(5000, 5000, 0.0, 300.0)],
        )
    )
    env.step(act((-1.0, 0.0), (-1.0, 0.0), (1.0, 0.0), (0.0, 0.0)))
    np.testing.assert_allclose(env.speed[0], [100.0, 100.0, 500.0, 300.0], rtol=REL)


def test_heading_wraps_across_pi():
    env = make_env()
    env.reset(scenario=scenario(uav(5000, 4000, 3.0, 150.0), [uav(5000, 3000, -3.0, 200.0)]))
    env.step(act((0.0, 1.0), (0.0, -1.0)))
    # 3.0 + 0.6 = 3.6 -> 3.6 - 2 pi; -3.0 - 1.2 = -4.2 -> -4.2 + 2 pi.
    assert env.heading[0, 0] == pytest.approx(3.6 - 2.0 * math.pi, rel=REL)
    assert env.heading[0, 1] == pytest.approx(-4.2 + 2.0 * math.pi, rel=REL)
    assert -math.pi < env.heading[0, 0] <= math.pi and -math.pi < env.heading[0, 1] <= math.pi
    # Position moved with the heading of time t.
    assert env.pos[0, 0, 0] == pytest.approx(5000.0 + 150.0 * math.cos(3.0), rel=REL)
    assert env.pos[0, 1, 1] == pytest.approx(3000.0 + 200.0 * math.sin(-3.0), rel=REL)
    # And back the other way over several steps.
    env.step(act((0.0, -1.0), (0.0, 1.0)))
    assert env.heading[0, 0] == pytest.approx(3.0, rel=REL)
    assert env.heading[0, 1] == pytest.approx(-3.0, rel=REL)


def test_placement_heading_is_wrapped():
    env = make_env()
    env.reset(scenario=scenario(uav(5000, 4000, 3.0 * math.pi / 2.0), [uav(5000, 3000, -math.pi)]))
    assert env.heading[0, 0] == pytest.approx(-math.pi / 2.0, rel=REL)
    assert env.heading[0, 1] == pytest.approx(math.pi, rel=REL)


def test_actions_outside_unit_box_are_clipped():
    sc = scenario(uav(5000, 4000, 0.2, 150.0), [uav(4700, 4000, -0.4, 250.0)])
    a = make_env()
    a.reset(scenario=sc)
    a.step(act((5.0, -7.0), (-3.0, 2.5)))
    b = make_env()
    b.reset(scenario=sc)
    b.step(act((1.0, -1.0), (-1.0, 1.0)))
    for i in range(2):
        assert state_of(a, i) == pytest.approx(state_of(b, i), rel=REL)
    # And by hand: leader v = 153, psi = 0.2 - 0.6; wingman v = 242, psi = -0.4 + 1.2.
    assert a.speed[0, 0] == pytest.approx(153.0, rel=REL)
    assert a.heading[0, 0] == pytest.approx(-0.4, rel=REL)
    assert a.speed[0, 1] == pytest.approx(242.0, rel=REL)
    assert a.heading[0, 1] == pytest.approx(0.8, rel=REL)


def test_batched_envs_step_independently_and_identically():
    cfg = replace(EnvConfig(), wingmen=1)
    env = SwarmEnv(cfg, n_envs=3, auto_reset=False)
    env.reset(scenario=scenario(uav(5000, 4000, 0.0, 150.0), [uav(4700, 4000, 0.0, 150.0)]))
    actions = np.array([[[1, 0], [0, 0]], [[0, 1], [0, 0]], [[-1, -1], [1, 1]]], dtype=float)
    env.step(actions)
    np.testing.assert_allclose(env.speed[:, 0], [153.0, 150.0, 147.0], rtol=REL)
    np.testing.assert_allclose(env.heading[:, 0], [0.0, 0.6, -0.6], rtol=REL, atol=1e-15)
    np.testing.assert_allclose(env.pos[:, 0, 0], [5150.0] * 3, rtol=REL)
    np.testing.assert_allclose(env.speed[:, 1], [150.0, 150.0, 158.0], rtol=REL)


# ----------------------------------------------------------------------------- wrap_angle


@pytest.mark.parametrize(
    "angle, expected",
    [
        (0.0, 0.0),
        (math.pi, math.pi),
        (-math.pi, math.pi),
        (3.0 * math.pi, math.pi),
        (-3.0 * math.pi, math.pi),
        (1.0, 1.0),
        (-1.0, -1.0),
        (2.0 * math.pi + 0.5, 0.5),
        (-2.0 * math.pi - 0.5, -0.5),
        (3.0 * math.pi / 2.0, -math.pi / 2.0),
        (-3.0 * math.pi / 2.0, math.pi / 2.0),
        (7.0, 7.0 - 2.0 * math.pi),
        (-7.0, -7.0 + 2.0 * math.pi),
    ],
)
def test_wrap_angle_values(angle, expected):
    got = float(wrap_angle(np.array(angle)))
    assert got == pytest.approx(expected, rel=REL, abs=1e-12)
    assert -math.pi < got <= math.pi


def test_wrap_angle_interval_and_periodicity():
    a = np.linspace(-20.0, 20.0, 4001)
    w = wrap_angle(a)
    assert w.shape == a.shape
    assert np.all(w > -math.pi) and np.all(w <= math.pi)
    # Same angle modulo 2 pi.
    k = (a - w) / (2.0 * math.pi)
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)
    np.testing.assert_allclose(w, [hand_wrap(x) for x in a], rtol=REL, atol=1e-12)
    # Broadcasts over any shape.
    assert wrap_angle(np.zeros((2, 3, 4))).shape == (2, 3, 4)


# ----------------------------------------------------------------------------- segment_distance


@pytest.mark.parametrize(
    "start, end, expected",
    [
        ((-1.0, 0.0), (1.0, 0.0), 0.0),  # passes through the centre
        ((-3.0, -3.0), (5.0, 5.0), 0.0),  # diagonal through the centre
        ((-1.0, 1.0), (1.0, 1.0), 1.0),  # tangent to the unit circle
        ((2.0, -4.0), (2.0, 4.0), 2.0),  # perpendicular foot inside the segment
        ((1.0, 0.0), (2.0, 0.0), 1.0),  # start endpoint closest
        ((-2.0, 0.0), (-1.0, 0.0), 1.0),  # end endpoint closest
        ((3.0, 4.0), (6.0, 8.0), 5.0),  # radial, moving away
        ((2.0, -5.0), (2.0, -3.0), math.sqrt(13.0)),  # foot beyond the end
        ((2.0, 3.0), (2.0, 5.0), math.sqrt(13.0)),  # foot before the start
        ((3.0, 4.0), (3.0, 4.0), 5.0),  # zero length
        ((0.0, 0.0), (0.0, 0.0), 0.0),  # zero length at the centre
    ],
)
def test_segment_distance_cases(start, end, expected):
    got = float(segment_distance(np.array(start), np.array(end)))
    assert got == pytest.approx(expected, rel=REL, abs=1e-12)
    # Symmetric in the direction of travel.
    assert float(segment_distance(np.array(end), np.array(start))) == pytest.approx(expected, rel=REL, abs=1e-12)


def test_segment_distance_batched_and_oblique():
    # Segment from (-4, 3) to (4, 3) rotated by 0.7 rad: distance stays 3.
    c, s = math.cos(0.7), math.sin(0.7)
    rot = lambda p: (c * p[0] - s * p[1], s * p[0] + c * p[1])  # noqa: E731
    start = np.array([rot((-4.0, 3.0)), (1.0, 0.0), (3.0, 4.0)])
    end = np.array([rot((4.0, 3.0)), (2.0, 0.0), (3.0, 4.0)])
    got = segment_distance(start, end)
    assert got.shape == (3,)
    np.testing.assert_allclose(got, [3.0, 1.0, 5.0], rtol=REL)
    assert segment_distance(np.zeros((2, 5, 3, 2)), np.ones((2, 5, 3, 2))).shape == (2, 5, 3)
