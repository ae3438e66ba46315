"""The geofence shield (`env.shield_horizon`, env/shield.py): its look-ahead geometry, that it
keeps UAVs out of zones they would fly into, and that it leaves safe commands bit-for-bit alone."""

from __future__ import annotations

import numpy as np
import pytest

from swarmctl.config import load_config
from swarmctl.env import metrics as M
from swarmctl.env.shield import TURNS, clearance, primitives
from swarmctl.errors import ConfigError
from tests.helpers import make_env, scenario

LEADER_LIMITS = np.array([[100.0, 200.0, 3.0, 0.6]])  # speed_min, speed_max, accel_max, turn_rate_max


def straight(zone_vel=(0.0, 0.0), horizon=2.0):
    """Clearance of one UAV at (5000, 4000) m flying +x at 100 m/s with action (0, 0), zone at (6000, 4000)."""
    return clearance(np.zeros((1, 1, 2)), np.array([[5000.0, 4000.0]]), np.zeros(1), np.array([100.0]), LEADER_LIMITS,
                     np.array([[[6000.0, 4000.0]]]), np.array([[zone_vel]]), np.array([[200.0]]),
                     plane=(10_000.0, 8_000.0), dt=0.1, horizon=horizon)[0, 0]


def test_clearance_of_a_straight_flight_is_the_rim_gap_at_the_end_of_the_look_ahead():
    assert straight() == pytest.approx(1000.0 - 200.0 - 200.0)  # flies 200 m in 2 s
    assert straight(horizon=4.0) == pytest.approx(1000.0 - 400.0 - 200.0)
    assert straight(zone_vel=(-100.0, 0.0)) == pytest.approx(1000.0 - 400.0 - 200.0)  # a zone coming closer
    assert straight(zone_vel=(0.0, 1000.0)) > 600.0  # one moving away


def test_clearance_counts_the_plane_edge_and_a_turn_that_curves_into_a_zone():
    edge = clearance(np.zeros((1, 1, 2)), np.array([[9500.0, 4000.0]]), np.zeros(1), np.array([100.0]), LEADER_LIMITS,
                     np.zeros((1, 0, 2)), np.zeros((1, 0, 2)), np.zeros((1, 0)), plane=(10_000.0, 8_000.0), dt=0.1, horizon=2.0)
    assert edge[0, 0] == pytest.approx(300.0)  # 500 m from the edge, 200 m flown
    # a zone to the left of the path: turning left (+1) closes on it, turning right (-1) opens.
    turns = np.array([[[0.0, 1.0], [0.0, 0.0], [0.0, -1.0]]])
    gaps = clearance(turns, np.array([[5000.0, 4000.0]]), np.zeros(1), np.array([200.0]), LEADER_LIMITS,
                     np.array([[[5600.0, 4500.0]]]), np.zeros((1, 1, 2)), np.array([[200.0]]),
                     plane=(10_000.0, 8_000.0), dt=0.1, horizon=4.0)[0]
    assert gaps[0] < gaps[1] < gaps[2]


def test_primitives_start_with_the_command_then_every_turn_with_its_acceleration_and_braking():
    a = np.array([[0.3, -0.2], [-0.5, 0.9]])
    cand = primitives(a)
    assert cand.shape == (2, 1 + 2 * TURNS.size, 2)
    np.testing.assert_array_equal(cand[:, 0], a)
    np.testing.assert_array_equal(cand[0, 1:1 + TURNS.size, 0], 0.3)
    np.testing.assert_array_equal(cand[1, 1 + TURNS.size:, 0], -1.0)
    np.testing.assert_array_equal(cand[1, 1 + TURNS.size:, 1], TURNS)


def fly_straight(horizon: float):
    """The issue's line placement (leader and wingman heading straight at a zone), flown with
    zero actions at dt 0.1 to the episode's end; returns its record and the env."""
    env = make_env(auto_reset=False, dt=0.1, shield_horizon=horizon)
    env.reset(scenario=scenario())
    while not env.done.all():
        res = env.step(np.zeros((1, 2, 2)))
    return res.episodes, env


def test_the_shield_turns_uavs_away_from_a_zone_they_would_fly_into():
    rec, env = fly_straight(0.0)
    assert rec.outcome[0] == M.LEADER_COLLISION and env.shield_overrides == 0
    rec, env = fly_straight(2.0)
    assert rec.outcome[0] != M.LEADER_COLLISION and rec.wingmen_lost[0] == 0 and rec.collisions[0] == 0
    assert env.shield_overrides > 0


def test_a_shield_fraction_shields_that_share_of_the_episodes_and_only_those():
    env = make_env(n_envs=64, auto_reset=False, dt=0.1, shield_horizon=2.0, shield_fraction=0.5)
    env.reset(scenario=scenario())  # every episode flies straight at the zone
    shielded = env.shielded.copy()
    assert 16 < shielded.sum() < 48
    parts = []
    while not env.done.all():
        res = env.step(np.zeros((64, 2, 2)))
        parts.append(res.episodes) if res.episodes is not None else None
    rec = M.EpisodeRecords.concat(parts)
    hit = np.zeros(64, bool)
    hit[rec.env] = rec.outcome == M.LEADER_COLLISION
    np.testing.assert_array_equal(hit, ~shielded)


@pytest.mark.parametrize("roles, shielded", [("leader", 0), ("wingmen", 1)])
def test_shield_roles_filter_only_that_role_and_leave_the_other_on_its_own_commands(roles, shielded):
    plain, part = make_env(auto_reset=False, dt=0.1), make_env(auto_reset=False, dt=0.1, shield_horizon=2.0, shield_roles=roles)
    plain.reset(scenario=scenario()), part.reset(scenario=scenario())  # both UAVs fly straight at the zone
    other, moved = 1 - shielded, False
    while not (plain.done.any() or part.done.any()):
        plain.step(np.zeros((1, 2, 2))), part.step(np.zeros((1, 2, 2)))
        if plain.alive[0, other] and part.alive[0, other]:
            np.testing.assert_array_equal(part.pos[0, other], plain.pos[0, other])  # flies its command
        moved |= bool((part.pos[0, shielded] != plain.pos[0, shielded]).any())
    assert moved and part.shield_overrides > 0


def test_a_shield_cost_takes_its_price_from_each_overridden_uav_and_changes_nothing_else():
    plain = make_env(auto_reset=False, dt=0.1, shield_horizon=2.0)
    costly = make_env(auto_reset=False, dt=0.1, shield_horizon=2.0, overrides=["reward.shield_cost=7"])
    plain.reset(scenario=scenario()), costly.reset(scenario=scenario())
    charged = 0
    while not plain.done.all():
        r1, r2 = plain.step(np.zeros((1, 2, 2))), costly.step(np.zeros((1, 2, 2)))
        np.testing.assert_array_equal(r1.next_obs, r2.next_obs)
        gap = r2.reward - r1.reward
        assert np.isin(np.round(gap, 9), (0.0, -7.0)).all()
        charged += int((np.round(gap, 9) == -7.0).sum())
    assert charged == plain.shield_overrides > 0


def test_a_wingman_factor_scales_only_the_wingmen_price():
    plain = make_env(auto_reset=False, dt=0.1, shield_horizon=2.0)
    costly = make_env(auto_reset=False, dt=0.1, shield_horizon=2.0,
                      overrides=["reward.shield_cost=7", "reward.shield_cost_wingman_factor=3"])
    plain.reset(scenario=scenario()), costly.reset(scenario=scenario())
    paid = np.zeros(2)
    while not plain.done.all():
        gap = np.round(plain.step(np.zeros((1, 2, 2))).reward - costly.step(np.zeros((1, 2, 2))).reward, 9)[0]
        assert gap[0] in (0.0, 7.0) and gap[1] in (0.0, 21.0)
        paid += gap > 0
    assert paid.sum() == plain.shield_overrides and paid.min() > 0  # both roles were overridden and charged


def test_the_shield_leaves_safe_commands_bit_for_bit_alone():
    far = scenario(obstacles=[{"x": 1000.0, "y": 7000.0, "radius": 200.0}])
    plain, shielded = make_env(auto_reset=False, dt=0.1), make_env(auto_reset=False, dt=0.1, shield_horizon=3.0)
    plain.reset(scenario=far), shielded.reset(scenario=far)
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = rng.uniform(-1, 1, (1, 2, 2))
        r1, r2 = plain.step(a), shielded.step(a)
        np.testing.assert_array_equal(r1.next_obs, r2.next_obs)
        np.testing.assert_array_equal(r1.reward, r2.reward)
    assert shielded.shield_overrides == 0


@pytest.mark.parametrize("override", ["env.shield_horizon=-1", "env.shield_margin=-5", "env.shield_fraction=1.5",
                                      "env.shield_roles=pilots", "reward.shield_cost_wingman_factor=-1"])
def test_bad_shield_settings_name_the_key(override):
    with pytest.raises(ConfigError, match=override.split("=")[0].replace(".", r"\.")):
        load_config(None, [override])
