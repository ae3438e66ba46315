"""The batched swarm environment: n_envs independent episodes stepped as arrays.

State is held as arrays shaped (n_envs, n_uavs, ...) with UAV 0 the leader and 1..K the
wingmen. `step` has no Python loop over environments or UAVs. Finished sub-environments
reset in place (auto-reset), so training can step forever; `StepResult.next_obs` keeps the
true final observation of the finished episodes for the replay.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, NamedTuple

import numpy as np

from swarmctl.config import EnvConfig, RewardConfig
from swarmctl.env import metrics as M
from swarmctl.env.geometry import norm2, segment_distance, time_to_go, wrap_angle
from swarmctl.env.observations import nearest_obstacle, obs_dim, observe
from swarmctl.env.rewards import REWARD_FUNCTIONS, StepContext, per_role
from swarmctl.env.scenarios import Layout, generate, layout_from_placement
from swarmctl.env.shield import shield_actions
from swarmctl.errors import ActionError


class StepResult(NamedTuple):
    """One step of all sub-environments.

    obs (n, N, D) float32: observations to act on next (freshly reset where `done`); D =
        obs_dim(cfg.observation): 12 by default, 10 "paper" / "relative", 14 "relative-tgo2" /
        "relative-tgo-plan", 15 "relative-tgo-plan-ttc", 16 the "plus" layouts, 20
        "relative-tgo-plan-ttc-plus";
    next_obs (n, N, D) float32: observations right after this step, before any reset;
    reward (n, N) float64: weighted reward per UAV; terms (n, N, len(TERMS)) unweighted terms;
    terminated (n, N) bool: this UAV's episode ended (wingman lost, or the episode ended);
    truncated (n,) bool: time limit; done (n,) = episode over (terminated or truncated);
    valid (n, N) bool: the UAV was in the episode (flying or holding) when the step began;
    episodes: EpisodeRecords of the episodes that ended this step, or None.
    """

    obs: np.ndarray
    next_obs: np.ndarray
    reward: np.ndarray
    terms: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    done: np.ndarray
    valid: np.ndarray
    episodes: M.EpisodeRecords | None


class SwarmEnv:
    """n_envs parallel episodes of 1 leader + `env.wingmen` wingmen.

    env: EnvConfig (world, kinematics, scenario); reward: RewardConfig (terms and weights).
    seed seeds the numpy Generator that draws every scenario. With auto_reset False a
    finished sub-environment stays frozen until `reset` (used by the PettingZoo adapter).
    """

    def __init__(
        self,
        env: EnvConfig,
        reward: RewardConfig | None = None,
        *,
        n_envs: int = 1,
        seed: int | None = None,
        auto_reset: bool = True,
    ):
        if n_envs < 1:
            raise ValueError(f"n_envs must be >= 1, got {n_envs}")
        self.cfg = env
        self.reward_cfg = reward if reward is not None else RewardConfig()
        self.n_envs = n_envs
        self.n_uavs = env.wingmen + 1
        self.obs_dim = obs_dim(env.observation)  # D: 10 (the paper's) or 16 ("plus")
        self.auto_reset = auto_reset
        self.rng = np.random.default_rng(seed)
        self._reward_fn = REWARD_FUNCTIONS[env.reward]
        roles = [env.leader] + [env.wingman] * env.wingmen
        self.speed_min = np.array([r.speed_min for r in roles])
        self.speed_max = np.array([r.speed_max for r in roles])
        self.accel_max = np.array([r.accel_max for r in roles])
        self.turn_max = np.array([r.turn_rate_max for r in roles])
        rc = self.reward_cfg
        self.weights = np.array([rc.leader.weights.vector()] + [rc.wingman.weights.vector()] * env.wingmen)
        alpha = np.arange(env.wingmen) * 2.0 * math.pi / self.n_uavs  # alpha_i = (i - 1) 2 pi / N
        self.slot_offset = rc.formation_distance * np.stack([np.cos(alpha), np.sin(alpha)], axis=-1)
        # T_max is a time (Table 2: 10 s): 10 steps at the training dt = 1 s, 100 at dt = 0.1 s.
        self.window_steps = env.arrival_window / env.dt - 1e-9
        self._placement: Layout | None = None
        self.obs: np.ndarray | None = None
        self.shield_overrides = 0  # UAV-steps whose action the shield replaced (env.shield_horizon > 0)

    # ------------------------------------------------------------------ reset

    def reset(self, seed: int | None = None, scenario: Mapping[str, Any] | None = None) -> np.ndarray:
        """Start new episodes in every sub-environment; returns obs (n_envs, n_uavs, D) float32.

        seed re-seeds the scenario Generator; scenario (see `layout_from_placement`) places
        every object exactly in all sub-environments, and auto-resets reuse it until the next
        `reset` without one.
        """
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._placement = layout_from_placement(scenario, self.cfg) if scenario is not None else None
        n, N = self.n_envs, self.n_uavs
        self.pos = np.zeros((n, N, 2))
        self.heading = np.zeros((n, N))
        self.speed = np.zeros((n, N))
        self.alive = np.ones((n, N), dtype=bool)
        self.arrived = np.zeros((n, N), dtype=bool)
        self.arrive_step = np.full((n, N), -1, dtype=np.int64)
        self.stagnation = np.zeros((n, N))
        self.wait_side = np.zeros((n, N - 1))  # env.plan_target = "goal-wait-hold": each wingman's held side (-1, 0 unset, +1)
        self.t = np.zeros(n, dtype=np.int64)
        self.done = np.zeros(n, dtype=bool)
        self.shielded = np.ones(n, dtype=bool)  # episodes the shield flies (env.shield_fraction)
        self.goal = np.zeros((n, 2))
        self.goal_base = np.zeros((n, 2))
        m = self._placement.obst_pos.shape[1] if self._placement is not None else self.cfg.zone_slots
        self.obst_pos = np.zeros((n, m, 2))
        self.obst_radius = np.ones((n, m))
        self.obst_vel = np.zeros((n, m, 2))
        self.obst_kind = np.zeros((n, m), dtype=np.int8)
        self.stats = M.EpisodeAccumulator(n, N)
        self._reset_rows(np.arange(n))
        self.obs = self._observe()
        return self.obs

    def reset_done(self) -> np.ndarray:
        """Restart the finished sub-environments (with auto_reset off); returns obs (n_envs, n_uavs, D)."""
        idx = np.flatnonzero(self.done)
        if idx.size:
            self._reset_rows(idx)
            self.obs = self.obs.copy()
            self.obs[idx] = self._observe(idx)
        return self.obs

    def _reset_rows(self, idx: np.ndarray) -> None:
        k = idx.size
        layout = self._placement.repeat(k) if self._placement is not None else generate(self.rng, k, self.cfg)
        self.pos[idx] = layout.pos
        self.heading[idx] = layout.heading
        self.speed[idx] = layout.speed
        self.goal[idx] = layout.goal
        self.goal_base[idx] = layout.goal
        self.obst_pos[idx] = layout.obst_pos
        self.obst_radius[idx] = layout.obst_radius
        self.obst_vel[idx] = layout.obst_vel
        self.obst_kind[idx] = layout.obst_kind
        self.alive[idx] = True
        self.arrived[idx] = False
        self.arrive_step[idx] = -1
        self.stagnation[idx] = 0.0
        self.wait_side[idx] = 0.0
        self.t[idx] = 0
        self.done[idx] = False
        self.stats.clear(idx)
        share = self.cfg.shield_fraction
        if 0.0 < share < 1.0 and self.cfg.shield_horizon > 0:  # only then a draw: other runs stay as they were
            self.shielded[idx] = self.rng.random(k) < share
        else:
            self.shielded[idx] = share > 0.0

    # ------------------------------------------------------------------ observation

    def _observe(self, rows: np.ndarray | slice = slice(None), obst_dist: np.ndarray | None = None) -> np.ndarray:
        if obst_dist is None:
            obst_dist = norm2(self.pos[rows][:, :, None, :] - self.obst_pos[rows][:, None, :, :])
        return observe(self, rows, obst_dist)

    def state(self) -> np.ndarray:
        """Global state for the centralised critics: (n_envs, D n_uavs) float32, the concatenated obs."""
        return self.obs.reshape(self.n_envs, self.n_uavs * self.obs_dim)

    # ------------------------------------------------------------------ step

    def _check_actions(self, actions: np.ndarray) -> np.ndarray:
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.n_envs, self.n_uavs, 2):
            raise ActionError(f"actions must have shape {(self.n_envs, self.n_uavs, 2)}, got {a.shape}")
        if not np.isfinite(a).all():
            raise ActionError("actions contain NaN or inf")
        return np.clip(a, -1.0, 1.0)

    def step(self, actions: np.ndarray) -> StepResult:
        """Advance every sub-environment by dt.

        actions (n_envs, n_uavs, 2) in [-1, 1] (clipped): column 0 scales to the role's
        acceleration range, column 1 to its turn-rate range. Raises ActionError on a wrong
        shape or non-finite values. Sub-environments that are done and not auto-reset stay put.
        """
        if self.obs is None:
            raise RuntimeError("call reset() before step()")
        a = self._check_actions(actions)
        cfg, rc, dt = self.cfg, self.reward_cfg, self.cfg.dt
        overridden = None
        if cfg.shield_horizon > 0:
            flown = shield_actions(self, a)  # the autopilot's geofence (not in the paper)
            overridden, a = (flown != a).any(axis=-1), flown  # (n, N); the command itself may be the clearest
            self.shield_overrides += int(overridden.sum())
        valid = self.alive & ~self.done[:, None]
        active = valid & ~self.arrived

        # Eq. (2): explicit Euler, position moves with the speed and heading of time t.
        step_len = self.speed * dt
        new_pos = self.pos.copy()
        new_pos[..., 0] += step_len * np.cos(self.heading)
        new_pos[..., 1] += step_len * np.sin(self.heading)
        new_speed = np.clip(self.speed + a[..., 0] * self.accel_max * dt, self.speed_min, self.speed_max)
        new_heading = wrap_angle(self.heading + a[..., 1] * self.turn_max * dt)
        pos = np.where(active[..., None], new_pos, self.pos)
        speed = np.where(active, new_speed, self.speed)
        heading = np.where(active, new_heading, self.heading)
        turn = wrap_angle(heading - self.heading)  # this step's heading change (for J_A)

        # Zones (optionally moving, bouncing off the plane's edges) and the goal.
        obst = self.obst_pos
        if cfg.obstacle_speed > 0:
            obst = obst + self.obst_vel * dt
            size = np.array([cfg.width, cfg.height])
            moving = (self.obst_vel != 0.0).any(axis=-1, keepdims=True)  # parked slots stay parked
            out_lo, out_hi = (obst < 0.0) & moving, (obst > size) & moving
            self.obst_vel = np.where(out_lo | out_hi, -self.obst_vel, self.obst_vel)
            obst = np.where(out_lo, -obst, np.where(out_hi, 2.0 * size - obst, obst))
        goal = self.goal
        t_next = self.t + 1
        if cfg.goal_perturb:
            frame = (t_next >= cfg.goal_perturb_start) & (t_next <= cfg.goal_perturb_end)
            jitter = self.rng.normal(0.0, cfg.goal_perturb_sigma, goal.shape)
            goal = np.where(frame[:, None], self.goal_base + jitter, self.goal_base)
            goal = np.clip(goal, 0.0, [cfg.width, cfg.height])

        # Swept tests over the step's segment (relative to the moving zone / goal).
        rel_end = pos[:, :, None, :] - obst[:, None, :, :]
        obst_dist = norm2(rel_end)
        if obst.shape[1]:
            closest = segment_distance(self.pos[:, :, None, :] - self.obst_pos[:, None, :, :], rel_end)
            hit = (closest < self.obst_radius[:, None, :]).any(axis=-1) & active
        else:
            hit = np.zeros_like(active)
        goal_closest = segment_distance(self.pos - self.goal[:, None, :], pos - goal[:, None, :])
        arrived_now = (goal_closest <= cfg.goal_radius) & active & ~hit
        outside = (pos[..., 0] < 0) | (pos[..., 0] > cfg.width) | (pos[..., 1] < 0) | (pos[..., 1] > cfg.height)
        out = outside & active & ~hit & ~arrived_now

        # Status, arrival bookkeeping and termination (Sections 3.1, 5.1).
        lost_now = hit | out
        alive = self.alive & ~lost_now
        arrived = self.arrived | arrived_now
        arrive_step = np.where(arrived_now, t_next[:, None], self.arrive_step)
        leader_fail = lost_now[:, 0]
        leader_arr = arrived[:, 0]
        pending = (alive[:, 1:] & ~arrived[:, 1:]).any(axis=1)
        window_over = leader_arr & (t_next - arrive_step[:, 0] >= self.window_steps)
        all_in = leader_arr & ~pending
        gaps = np.abs(arrive_step[:, 1:] - arrive_step[:, :1])
        success = all_in & alive[:, 1:].all(axis=1) & (gaps < self.window_steps).all(axis=1)
        live = ~self.done
        ended = (leader_fail | all_in | window_over) & live
        truncated = ~ended & live & (((t_next >= cfg.max_steps) & ~leader_arr) | (t_next >= cfg.max_steps + self.window_steps))
        success &= ended

        # Stagnation counter N_S (Eq. 10): threshold N_max per 1 s of flight.
        stagnating = active & (step_len < rc.stagnation_distance * dt)
        stagn = np.where(active, np.where(stagnating, self.stagnation + 1.0, np.maximum(self.stagnation - 1.0, 0.0)), self.stagnation)

        # Geometry the rewards and metrics need, after the step.
        to_goal = goal[:, None, :] - pos
        dist_goal = norm2(to_goal)
        heading_error = wrap_angle(heading - np.arctan2(to_goal[..., 1], to_goal[..., 0]))
        slot_dist = norm2(pos[:, 1:] - (pos[:, :1] + self.slot_offset))
        leader_dist = norm2(pos[:, 1:] - pos[:, :1])
        near_idx, near_dist = nearest_obstacle(obst_dist, self.obst_radius)
        near_r = np.take_along_axis(self.obst_radius, near_idx[:, 0:1], axis=1)[:, 0] if obst.shape[1] else np.ones(self.n_envs)
        leader_of = near_dist[:, 0] < 2.0 * near_r
        tgo = time_to_go(dist_goal, speed, heading_error, arrived, rc.tgo_speed_floor)
        edge_dist = np.stack([pos[..., 0], cfg.width - pos[..., 0], pos[..., 1], cfg.height - pos[..., 1]], axis=-1)
        ctx = StepContext(
            pos=pos, vel=speed[..., None] * np.stack([np.cos(heading), np.sin(heading)], axis=-1), speed=speed,
            dist_goal=dist_goal, heading_error=heading_error, obst_dist=obst_dist, obst_radius=self.obst_radius,
            edge_dist=edge_dist, slot_dist=slot_dist, leader_dist=leader_dist, stagnation=stagn,
            stagnating=stagnating, leader_of=leader_of, t=t_next, valid=valid, active=active, hit=hit, left=out,
            arrived_now=arrived_now, arrived=arrived, arrive_step=arrive_step, success=success,
            leader_only=ended & leader_arr & ~success, ended=ended, tgo=tgo, dt=dt, window_steps=self.window_steps,
        )
        terms = self._reward_fn(ctx, rc)
        reward = np.einsum("nut,ut->nu", terms, self.weights)
        if overridden is not None and rc.shield_cost > 0:
            price = per_role(rc.shield_cost, rc.shield_cost * rc.shield_cost_wingman_factor, overridden.shape[1])  # (N,)
            reward = reward - price * overridden  # the price of leaning on the autopilot

        in_formation = live & (alive[:, 1:] & (slot_dist <= rc.formation_sigma)).all(axis=1)
        near_leader = live & (alive[:, 1:] & (leader_dist <= rc.coordination_distance)).all(axis=1)
        self.stats.update(
            active=active, step_len=step_len, action=a, turn=turn, hit=hit,
            in_formation=in_formation, near_leader=near_leader, reward=reward, terms=terms,
        )

        # Commit the new state.
        self.pos, self.speed, self.heading = pos, speed, heading
        self.obst_pos, self.goal = obst, goal
        self.alive, self.arrived, self.arrive_step, self.stagnation = alive, arrived, arrive_step, stagn
        self.t = np.where(live, t_next, self.t)
        done = ended | truncated
        self.done |= done
        terminated = (ended[:, None] | lost_now) & valid
        next_obs = self._observe(obst_dist=obst_dist)
        obs, episodes = next_obs, None
        if done.any():
            idx = np.flatnonzero(done)
            outcome = np.select(
                [success[idx], hit[idx, 0], out[idx, 0], truncated[idx]],
                [M.SUCCESS, M.LEADER_COLLISION, M.LEADER_OUT, M.TIMEOUT],
                M.WINGMEN_LATE,
            )
            episodes = self.stats.records(
                idx, outcome=outcome, steps=self.t[idx], arrived=arrived[idx], alive=alive[idx], arrive_step=arrive_step[idx], dt=dt
            )
            if self.auto_reset:
                self._reset_rows(idx)
                obs = next_obs.copy()
                obs[idx] = self._observe(idx)
        self.obs = obs
        return StepResult(obs, next_obs, reward, terms, terminated, truncated, done, valid, episodes)
