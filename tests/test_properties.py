"""Property tests: whatever the actions, the state stays inside its limits."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarmctl.env.observations import OBS_BOUND
from tests.helpers import make_env

N_ENVS, WINGMEN, STEPS = 3, 2, 25
actions = arrays(
    np.float64,
    (STEPS, N_ENVS, WINGMEN + 1, 2),
    elements=st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False),  # beyond [-1, 1]: clipped
)


@settings(max_examples=60, deadline=None)
@given(acts=actions, seed=st.integers(0, 2**16), dt=st.sampled_from([0.1, 1.0, 3.0]))
def test_state_stays_within_limits(acts, seed, dt):
    env = make_env(n_envs=N_ENVS, seed=seed, wingmen=WINGMEN, obstacles=3, scenario="random", dt=dt)
    env.reset()
    lo, hi = env.speed_min, env.speed_max
    for a in acts:
        prev_heading = env.heading.copy()
        prev_speed = env.speed.copy()
        res = env.step(a)
        live = ~res.done
        assert ((env.speed >= lo) & (env.speed <= hi)).all()
        assert ((env.heading > -np.pi) & (env.heading <= np.pi)).all()
        # per-step changes never exceed the role's rates
        dv = np.abs(env.speed - prev_speed)[live]
        assert (dv <= (env.accel_max * dt + 1e-9)[None].repeat(live.sum(), 0)).all()
        dpsi = np.abs(np.angle(np.exp(1j * (env.heading - prev_heading))))[live]
        assert (dpsi <= (env.turn_max * dt + 1e-9)[None].repeat(live.sum(), 0)).all()
        assert np.isfinite(res.reward).all() and np.isfinite(res.terms).all()
        assert (np.abs(res.obs) <= OBS_BOUND).all() and (np.abs(res.next_obs) <= OBS_BOUND).all()
        # a UAV never revives, and destroyed wingmen stay out of the episode
        assert not (res.valid & ~res.valid[:, :1]).any()


@settings(max_examples=40, deadline=None)
@given(a=st.floats(-1, 1), w=st.floats(-1, 1), speed=st.floats(100, 200), heading=st.floats(-3.14, 3.14))
def test_one_step_matches_eq2(a, w, speed, heading):
    env = make_env(auto_reset=False)
    env.reset(
        scenario={
            "leader": {"x": 5000.0, "y": 4000.0, "heading": heading, "speed": speed},
            "wingmen": [{"x": 2000.0, "y": 2000.0, "heading": 0.0, "speed": 150.0}],
            "goal": {"x": 9000.0, "y": 7000.0},
            "obstacles": [],
        }
    )
    env.step(np.array([[[a, w], [0.0, 0.0]]]))
    assert env.pos[0, 0, 0] == 5000.0 + speed * np.cos(heading)
    assert env.pos[0, 0, 1] == 4000.0 + speed * np.sin(heading)
    assert env.speed[0, 0] == np.clip(speed + 3.0 * a, 100.0, 200.0)
    expected = heading + 0.6 * w
    expected = expected - 2 * np.pi if expected > np.pi else expected + 2 * np.pi if expected <= -np.pi else expected
    assert np.isclose(env.heading[0, 0], expected, rtol=0, atol=1e-12)


@settings(max_examples=300, deadline=None)
@given(angle=st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_angle_range_and_congruence(angle):
    from swarmctl.env.geometry import wrap_angle

    w = float(wrap_angle(np.array(angle)))
    assert -np.pi < w <= np.pi
    assert np.isclose(np.cos(w), np.cos(angle), atol=1e-9) and np.isclose(np.sin(w), np.sin(angle), atol=1e-9)
