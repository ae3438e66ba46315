"""The paper's 10-dimensional observations (Section 3.3 (1)), normalised to about [-1, 1],
and masac-ca+'s 16-dimensional ones (`env.observation = "plus"`, not in the paper).

Leader:  [x, y, psi, v, x_G, y_G, x_O, y_O, of, win]
Wingman: [x, y, psi, v, x_G, y_G, x_O, y_O, x_0, y_0]

"plus" appends six values to each (relative vectors in units of REL_SCALE = 2 km):
Leader:  six zeros (the leader keeps the paper's observation: anything it saw of its
         wingmen would change with their number, and the policy must fly any swarm size)
Wingman: [own slot Q_k - self (2), nearest other UAV - self (2), leader v (scaled as the
          leader's own), leader psi / pi]

"relative-plus" (masac-ca+ on the "relative" layout): the same six values with the slot and
the nearest UAV in the wingman's body frame (forward, left) / REL_SCALE and the leader's
heading relative to the wingman's own, wrapped to (-pi, pi], / pi.

"relative-tgo" (not in the paper): the "relative" layout and two more values, zeros for the
leader; for a wingman the leader's speed (scaled as the leader's own) and the t_go gap of
Eq. (16), (t_go,leader - t_go,self) clipped to +-tgo_obs_cap and divided by it: what the
wingman's dtgo reward compares, which the paper's wingman cannot see (> 0: the leader needs
longer, slow down or wait).

"relative-tgo2" (not in the paper): "relative-tgo" and two more values for every UAV: the
centre of the zone with the second-nearest rim in the body frame (forward, left) /
REL_SCALE, the nearest zone again when only one is in play (so one zone reads as "no other
zone", never as a zone at the UAV's position): with several zones the policy sees the next
one before the nearest switches to it.

"relative-tgo-plan" (not in the paper): "relative-tgo" and two more values for every UAV: the
cosine and sine of the local planner's heading (swarmctl.env.planner: around the zones toward
the goal for the leader; for a wingman toward the leader, the goal, or with env.plan_target =
"goal-wait" the goal turned by the angle that makes an early wingman arrive with the leader,
`wait_angle`, or with "slot" its own formation slot until the leader has arrived, with
"slot-clear" only while the slot is env.plan_margin clear of the zones) minus the UAV's own heading;
with env.plan_saturate (session 40) the sine reads +-1, the planner's turn side, where the plan
is behind the UAV (cosine < 0), since the sine alone fades to 0 there.

"relative-tgo-plan-ttc" (not in the paper, session 34): "relative-tgo-plan" and one more value
for every UAV, how soon it must turn: 1 - t / TTC_CAP, t the time (s) until, flying straight
on, it comes within env.plan_margin of a zone rim (swarmctl.env.planner.time_to_zone), clipped
to [0, 1] (0: nothing ahead within TTC_CAP s, 1: now).

"relative-tgo-plan-ttc-plus" (masac-ca+ on the planner layout, session 38): "relative-tgo-plan-ttc"
and five more values, zeros for the leader; for a wingman "relative-plus"'s slot and nearest
UAV in its body frame / REL_SCALE and the leader's heading relative to its own / pi (the
leader's speed is column 10 already).

"relative" (not in the paper; same 10 columns) replaces the goal's and the nearest zone's
plane coordinates (columns 4-7) by their offsets from the UAV in its body frame
(forward, left), the goal's divided by GOAL_SCALE = 5 km, the zone centre's by REL_SCALE:
a zone straight ahead reads the same wherever it lies on the plane (docs/learning.md,
session 6).

Scaling (docs/model.md): x -> 2x/W - 1, y -> 2y/H - 1 (plane to [-1, 1]); psi -> psi/pi;
v -> 2 (v - v_min)/(v_max - v_min) - 1 with the role's range; flags stay 0/1. (x_O, y_O) is
the centre of the zone whose rim is nearest; with no zones it is (0, 0) and of = 0. Values
are clipped to [-OBS_BOUND, OBS_BOUND] (only a UAV that just left the plane gets near it).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from swarmctl.env.geometry import norm2, time_to_go, wrap_angle
from swarmctl.env.planner import planned_heading, time_to_zone
from swarmctl.env.scenarios import PARKED

if TYPE_CHECKING:
    from swarmctl.env.core import SwarmEnv

OBS_DIM = 10
PLUS_DIM = 16
TGO_DIM = 12
TGO2_DIM = 14
TTC_DIM = 15
PLAN_PLUS_DIM = 20
TTC_CAP = 10.0  # s: "relative-tgo-plan-ttc" reads 0 for a zone further ahead than this
OBS_BOUND = 1.5
REL_SCALE = 2000.0  # m: relative vectors of the "plus" observation are divided by this
GOAL_SCALE = 5000.0  # m: the "relative" observation's goal offset is divided by this
LEADER_FIELDS = ("x", "y", "heading", "speed", "goal_x", "goal_y", "obstacle_x", "obstacle_y", "of", "win")
WINGMAN_FIELDS = ("x", "y", "heading", "speed", "goal_x", "goal_y", "obstacle_x", "obstacle_y", "leader_x", "leader_y")
LEADER_PLUS = ("zero_10", "zero_11", "zero_12", "zero_13", "zero_14", "zero_15")
WINGMAN_PLUS = ("slot_dx", "slot_dy", "nearest_dx", "nearest_dy", "leader_speed", "leader_heading")
WINGMAN_RELATIVE_PLUS = ("slot_forward", "slot_left", "nearest_forward", "nearest_left", "leader_speed", "leader_heading_rel")
LEADER_TGO = ("zero_10", "zero_11")
WINGMAN_TGO = ("leader_speed", "tgo_gap")
SECOND_ZONE = ("obstacle2_forward", "obstacle2_left")  # "relative-tgo2": columns 12, 13 of every UAV
PLAN = ("plan_cos", "plan_sin")  # "relative-tgo-plan": columns 12, 13 of every UAV
TTC = ("plan_ttc",)  # "relative-tgo-plan-ttc": column 14 of every UAV
PLAN_PLUS = "relative-tgo-plan-ttc-plus"  # masac-ca+ on the planner layout: columns 15-19
LEADER_PLAN_PLUS = ("zero_15", "zero_16", "zero_17", "zero_18", "zero_19")
WINGMAN_PLAN_PLUS = WINGMAN_RELATIVE_PLUS[:4] + WINGMAN_RELATIVE_PLUS[5:]  # slot, nearest, leader_heading_rel
TTC_LAYOUTS = ("relative-tgo-plan-ttc", PLAN_PLUS)  # layouts with the time-to-zone column 14
PLAN_LAYOUTS = ("relative-tgo-plan",) + TTC_LAYOUTS  # layouts with the planner's columns 12, 13
RELATIVE = ("goal_forward", "goal_left", "obstacle_forward", "obstacle_left")  # replace columns 4-7
BODY_FRAME = ("relative", "relative-plus", "relative-tgo", "relative-tgo2") + PLAN_LAYOUTS  # layouts with the goal and zone in the body frame
PLUS_LAYOUTS = ("plus", "relative-plus")  # masac-ca+'s 16-value layouts (its planner layout is PLAN_PLUS)
TGO_LAYOUTS = ("relative-tgo", "relative-tgo2") + PLAN_LAYOUTS  # layouts with the wingman's t_go columns 10, 11


def plus_layout(observation: str) -> str:
    """masac-ca+'s layout on top of a base layout: PLAN_PLUS (20 values) for the planner's
    "relative-tgo-plan-ttc" (and itself), "relative-plus" (16) for the other body-frame layouts,
    "plus" (16) for the paper's."""
    if observation in TTC_LAYOUTS:
        return PLAN_PLUS
    return "relative-plus" if observation in BODY_FRAME else "plus"


def obs_dim(observation: str) -> int:
    """Values per UAV observation: 10 for "paper" and "relative", 12 for "relative-tgo", 14 for
    "relative-tgo2" and "relative-tgo-plan", 15 for "relative-tgo-plan-ttc", 16 for the plus layouts,
    20 for PLAN_PLUS."""
    return {"relative-tgo": TGO_DIM, "relative-tgo2": TGO2_DIM, "relative-tgo-plan": TGO2_DIM, "relative-tgo-plan-ttc": TTC_DIM,
            "plus": PLUS_DIM, "relative-plus": PLUS_DIM, PLAN_PLUS: PLAN_PLUS_DIM}.get(observation, OBS_DIM)


def obs_fields(observation: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(leader fields, wingman fields) of an observation layout, in column order."""
    if observation == "plus":
        return LEADER_FIELDS + LEADER_PLUS, WINGMAN_FIELDS + WINGMAN_PLUS
    if observation == "relative":
        return LEADER_FIELDS[:4] + RELATIVE + LEADER_FIELDS[8:], WINGMAN_FIELDS[:4] + RELATIVE + WINGMAN_FIELDS[8:]
    if observation == "relative-plus":
        leader, wingman = obs_fields("relative")
        return leader + LEADER_PLUS, wingman + WINGMAN_RELATIVE_PLUS
    if observation == "relative-tgo":
        leader, wingman = obs_fields("relative")
        return leader + LEADER_TGO, wingman + WINGMAN_TGO
    if observation == "relative-tgo2":
        leader, wingman = obs_fields("relative-tgo")
        return leader + SECOND_ZONE, wingman + SECOND_ZONE
    if observation == "relative-tgo-plan":
        leader, wingman = obs_fields("relative-tgo")
        return leader + PLAN, wingman + PLAN
    if observation == "relative-tgo-plan-ttc":
        leader, wingman = obs_fields("relative-tgo-plan")
        return leader + TTC, wingman + TTC
    if observation == PLAN_PLUS:
        leader, wingman = obs_fields("relative-tgo-plan-ttc")
        return leader + LEADER_PLAN_PLUS, wingman + WINGMAN_PLAN_PLUS
    return LEADER_FIELDS, WINGMAN_FIELDS


def nearest_obstacle(obst_dist: np.ndarray, radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index (n, N) of the zone with the nearest rim and its centre distance (n, N) in m.

    obst_dist (n, N, M) centre distances in m; radius (n, M) in m. With M = 0 the index is 0
    and the distance +inf.
    """
    n, n_uavs, m = obst_dist.shape
    if m == 0:
        return np.zeros((n, n_uavs), dtype=np.int64), np.full((n, n_uavs), np.inf)
    if m == 1:
        return np.zeros((n, n_uavs), dtype=np.int64), obst_dist[..., 0]
    idx = np.argmin(obst_dist - radius[:, None, :], axis=-1)
    return idx, np.take_along_axis(obst_dist, idx[..., None], axis=-1)[..., 0]


def observe(env: "SwarmEnv", rows, obst_dist: np.ndarray) -> np.ndarray:
    """Observations (k, N, D) float32 of sub-environments `rows` of `env`, D = obs_dim(env.cfg.observation).

    obst_dist (k, N, M) are the UAV-to-zone centre distances of those rows, in m.
    """
    cfg = env.cfg
    pos, goal = env.pos[rows], env.goal[rows]
    obst_pos, radius = env.obst_pos[rows], env.obst_radius[rows]
    k, n_uavs = pos.shape[:2]
    sx, sy = 2.0 / cfg.width, 2.0 / cfg.height
    out = np.empty((k, n_uavs, obs_dim(cfg.observation)), dtype=np.float32)
    out[..., 0] = pos[..., 0] * sx - 1.0
    out[..., 1] = pos[..., 1] * sy - 1.0
    heading = env.heading[rows]
    out[..., 2] = heading / np.pi
    span = np.maximum(env.speed_max - env.speed_min, 1e-9)
    out[..., 3] = 2.0 * (env.speed[rows] - env.speed_min) / span - 1.0
    relative = cfg.observation in BODY_FRAME  # columns 4-7 in the body frame instead of the plane
    if relative:
        out[..., 4:6] = body_frame(goal[:, None, :] - pos, heading) / GOAL_SCALE
    else:
        out[..., 4] = goal[:, None, 0] * sx - 1.0
        out[..., 5] = goal[:, None, 1] * sy - 1.0
    idx, dist = nearest_obstacle(obst_dist, radius)
    if obst_pos.shape[1]:
        near = np.take_along_axis(obst_pos, idx[..., None], axis=1) if obst_pos.shape[1] > 1 else obst_pos[:, :1].repeat(n_uavs, 1)
        if relative:
            out[..., 6:8] = body_frame(near - pos, heading) / REL_SCALE
        else:
            out[..., 6] = near[..., 0] * sx - 1.0
            out[..., 7] = near[..., 1] * sy - 1.0
        near_r = np.take_along_axis(radius, idx[:, :1], axis=1)[:, 0]
        out[:, 0, 8] = dist[:, 0] < 2.0 * near_r
    else:
        out[..., 6:8] = 0.0
        out[:, 0, 8] = 0.0
    out[:, 0, 9] = env.arrived[rows][:, 0]
    out[:, 1:, 8] = out[:, :1, 0]
    out[:, 1:, 9] = out[:, :1, 1]
    if cfg.observation in PLUS_LAYOUTS:
        _observe_plus(env, rows, out, body=cfg.observation == "relative-plus")
    if cfg.observation in TGO_LAYOUTS:
        tgo = _observe_tgo(env, rows, out)
    if cfg.observation == "relative-tgo2":
        _observe_second_zone(env, rows, obst_dist, idx, out)
    if cfg.observation in PLAN_LAYOUTS:
        _observe_plan(env, rows, tgo, out)
    if cfg.observation in TTC_LAYOUTS:
        t = time_to_zone(pos, heading, env.speed[rows], obst_pos, radius, margin=cfg.plan_margin)  # (k, N) s
        out[..., 14] = 1.0 - np.minimum(t / TTC_CAP, 1.0)
    if cfg.observation == PLAN_PLUS:
        slot_rel, near_rel, heading_rel = _slot_and_nearest(env, rows, body=True)
        out[:, 0, 15:] = 0.0
        out[:, 1:, 15:17], out[:, 1:, 17:19], out[:, 1:, 19] = slot_rel, near_rel, heading_rel
    np.clip(out, -OBS_BOUND, OBS_BOUND, out=out)
    return out


def body_frame(vec: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Plane vectors (..., 2) in m as (forward, left) components for headings (...) in rad."""
    c, s = np.cos(heading), np.sin(heading)
    return np.stack([vec[..., 0] * c + vec[..., 1] * s, vec[..., 1] * c - vec[..., 0] * s], axis=-1)


def _observe_tgo(env: "SwarmEnv", rows, out: np.ndarray) -> np.ndarray:
    """Fill columns 10, 11 of `out` (k, N, 12): zeros for the leader; the leader's scaled speed
    and the clipped t_go gap (t_go,0 - t_go,k) / tgo_obs_cap for wingman k (Eq. 16's t_go = d / V_C,
    V_C = max(v cos(phi), tgo_speed_floor), 0 once arrived). Returns that t_go (k, N) in s."""
    rc = env.reward_cfg
    pos, heading = env.pos[rows], env.heading[rows]
    to_goal = env.goal[rows][:, None, :] - pos
    err = heading - np.arctan2(to_goal[..., 1], to_goal[..., 0])  # unwrapped: t_go only takes its cosine
    tgo = time_to_go(norm2(to_goal), env.speed[rows], err, env.arrived[rows], rc.tgo_speed_floor)  # (k, N) s
    out[:, 0, 10:12] = 0.0
    out[:, 1:, 10] = out[:, :1, 3]
    out[:, 1:, 11] = np.clip(tgo[:, :1] - tgo[:, 1:], -rc.tgo_obs_cap, rc.tgo_obs_cap) / rc.tgo_obs_cap
    return tgo


def _observe_second_zone(env: "SwarmEnv", rows, obst_dist: np.ndarray, nearest: np.ndarray, out: np.ndarray) -> None:
    """Fill columns 12, 13 of `out` (k, N, 14) with the body-frame centre / REL_SCALE of the zone
    with the second-nearest rim (the nearest, column 6-7's, when no other zone is in play).

    obst_dist (k, N, M) UAV-to-zone centre distances in m; nearest (k, N) the nearest zone's index.
    """
    obst_pos, radius = env.obst_pos[rows], env.obst_radius[rows]
    if obst_pos.shape[1] == 0:
        out[..., 12:14] = 0.0
        return
    rim = np.where((obst_pos[..., 0] > PARKED / 2)[:, None, :], obst_dist - radius[:, None, :], np.inf)  # (k, N, M)
    np.put_along_axis(rim, nearest[..., None], np.inf, axis=-1)
    second = np.argmin(rim, axis=-1)  # (k, N)
    second = np.where(np.isfinite(np.take_along_axis(rim, second[..., None], axis=-1)[..., 0]), second, nearest)
    centre = np.take_along_axis(obst_pos, second[..., None], axis=1)  # (k, N, 2)
    out[..., 12:14] = body_frame(centre - env.pos[rows], env.heading[rows]) / REL_SCALE


def _observe_plan(env: "SwarmEnv", rows, tgo: np.ndarray, out: np.ndarray) -> None:
    """Fill columns 12, 13 of `out` (k, N, 14 or 15) with cos and sin of (planned heading - own heading):
    the planner's heading around the zones toward the goal (the leader; wingmen too with
    env.plan_target = "goal" or "goal-wait"), toward the leader (wingmen, env.plan_target =
    "leader") or toward the wingman's own slot Q_k until the leader has arrived, then the goal
    (env.plan_target = "slot", session 39, for masac-ca+); "slot-clear" plans toward the slot
    only while it keeps env.plan_margin off every zone rim, else as "goal-wait". With "goal-wait" an early wingman
    plans toward the goal turned by its wait angle
    (`wait_angle`, from the Eq. (16) t_go (k, N) in s of `_observe_tgo`) to the side it is
    heading, so that its planned closing speed is the leader's; with "goal-wait-track" (session
    39) to the side of the leader's track to the goal it is on, which does not flip while it turns;
    with "goal-wait-hold" (session 40) to the side it is heading, held (`hold_side`, state in
    env.wait_side (n_envs, N - 1)) until its heading passes the other side's wait target."""
    pos = env.pos[rows]
    target = np.broadcast_to(env.goal[rows][:, None, :], pos.shape)  # (k, N, 2): the goal for every UAV
    heading = env.heading[rows]
    if env.cfg.plan_target == "leader":
        target = np.concatenate([target[:, :1], np.broadcast_to(pos[:, :1], pos[:, 1:].shape)], axis=1)
    elif env.cfg.plan_target in ("goal-wait", "goal-wait-track", "goal-wait-hold", "slot-clear"):
        to_goal = target[:, 1:] - pos[:, 1:]  # (k, N - 1, 2) m
        wait = wait_angle(norm2(to_goal), env.speed[rows][:, 1:], tgo[:, :1])  # (k, N - 1) rad
        if env.cfg.plan_target == "goal-wait-track":  # the side of the leader's track to the goal the wingman is on
            track, off = target[:, :1] - pos[:, :1], pos[:, 1:] - pos[:, :1]  # (k, 1, 2), (k, N - 1, 2) m
            side = np.where(track[..., 0] * off[..., 1] - track[..., 1] * off[..., 0] < 0.0, -1.0, 1.0)
        else:  # the side it is heading
            err = wrap_angle(heading[:, 1:] - np.arctan2(to_goal[..., 1], to_goal[..., 0]))  # (k, N - 1) rad
            side = np.where(err < 0.0, -1.0, 1.0)
            if env.cfg.plan_target == "goal-wait-hold":
                side = hold_side(env.wait_side[rows], side, err, wait)
                env.wait_side[rows] = side
        angle = side * wait
        turned = body_frame(to_goal, -angle)  # the goal vectors turned counter-clockwise by angle
        target = np.concatenate([target[:, :1], pos[:, 1:] + turned], axis=1)
    if env.cfg.plan_target in ("slot", "slot-clear"):  # Q_k = L + D (cos a_k, sin a_k) while the leader flies
        slot = pos[:, :1] + env.slot_offset  # (k, N - 1, 2) m
        use = np.broadcast_to(~env.arrived[rows][:, :1], slot.shape[:2])  # (k, N - 1)
        if env.cfg.plan_target == "slot-clear":  # and the slot keeps plan_margin off every rim
            zones, radius = env.obst_pos[rows], env.obst_radius[rows]  # (k, M, 2), (k, M)
            gap = norm2(slot[:, :, None] - zones[:, None]) - radius[:, None] - env.cfg.plan_margin  # (k, N - 1, M) m
            use = use & (gap >= 0.0).all(axis=-1)
        target = np.concatenate([target[:, :1], np.where(use[..., None], slot, target[:, 1:])], axis=1)
    plan = planned_heading(pos, heading, env.speed[rows], env.turn_max, target, env.obst_pos[rows], env.obst_radius[rows],
                           plane=(env.cfg.width, env.cfg.height), margin=env.cfg.plan_margin,
                           turn_cost=env.cfg.plan_turn_cost)
    rel = plan - heading
    out[..., 12] = np.cos(rel)
    out[..., 13] = np.sin(rel)
    if env.cfg.plan_saturate:  # behind the UAV: the side of the turn at full strength (sin alone fades to 0 at 180 deg)
        np.copyto(out[..., 13], np.copysign(1.0, out[..., 13]), where=out[..., 12] < 0.0)  # the sine's sign, not sin again


def hold_side(held: np.ndarray, side: np.ndarray, err: np.ndarray, wait: np.ndarray) -> np.ndarray:
    """env.plan_target = "goal-wait-hold" (session 40): the side (+1 counter-clockwise, -1) of the
    bearing to the goal toward which an early wingman waits, with hysteresis. `held` (k, K) the
    side kept so far (0: none yet, a fresh episode), `side` (k, K) the side it is heading now,
    `err` (k, K) its heading minus the bearing to the goal (rad, wrapped), `wait` (k, K) its wait
    angle (rad, `wait_angle`). The held side is kept until the heading lies beyond the other
    side's wait target (err * held < -wait): a heading that crosses the bearing to the goal no
    longer flips the target from one side to the other ("goal-wait" does, and a fast early
    wingman flying near the bearing loops)."""
    flip = (held == 0.0) | (err * held < -wait)
    return np.where(flip, side, held)


def wait_angle(dist: np.ndarray, speed: np.ndarray, tgo_leader: np.ndarray) -> np.ndarray:
    """The angle in rad (in [0, pi/2]) off the bearing to the goal at which a wingman at `dist`
    (m) from it, flying at `speed` (m/s), closes on the goal at dist / tgo_leader, so that it
    arrives when the leader's Eq. (16) t_go `tgo_leader` (s) says the leader will: arccos of
    that closing speed over `speed`, 0 for a wingman that is not early (dist / speed >=
    tgo_leader) or once the leader has arrived (tgo_leader = 0). Shapes broadcast, e.g.
    (k, N - 1) with (k, 1)."""
    need = dist / np.maximum(tgo_leader, 1e-9)  # m/s: the closing speed that arrives with the leader
    return np.where(tgo_leader > 0.0, np.arccos(np.clip(need / np.maximum(speed, 1e-9), 0.0, 1.0)), 0.0)


def _slot_and_nearest(env: "SwarmEnv", rows, *, body: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each wingman's own slot Q_k - P_k (k, K, 2) and nearest other flying UAV (k, K, 2), both /
    REL_SCALE (zeros with nobody else flying), in the plane or, if `body`, in the wingman's
    (forward, left) frame; and the leader's heading (k, K) / pi, relative to the wingman's own
    (wrapped to (-pi, pi]) if `body`, else absolute."""
    pos, alive = env.pos[rows], env.alive[rows]
    n_uavs = pos.shape[1]
    rel = pos[:, None, :, :] - pos[:, 1:, None, :]  # (k, K, N, 2): UAV j relative to wingman k
    dist = np.hypot(rel[..., 0], rel[..., 1])
    others = ~np.eye(n_uavs, dtype=bool)[1:]  # (K, N): wingman k is not its own neighbour
    dist = np.where(alive[:, None, :] & others, dist, np.inf)
    near = np.argmin(dist, axis=-1)  # (k, K)
    near_rel = np.take_along_axis(rel, near[..., None, None], axis=2)[:, :, 0]
    slot_rel = pos[:, :1] + env.slot_offset - pos[:, 1:]  # (k, K, 2) Q_k - P_k, m
    heading = env.heading[rows]  # (k, N) rad
    if body:
        slot_rel, near_rel = body_frame(slot_rel, heading[:, 1:]), body_frame(near_rel, heading[:, 1:])
        lead = wrap_angle(heading[:, :1] - heading[:, 1:]) / np.pi
    else:
        lead = np.broadcast_to(heading[:, :1] / np.pi, heading[:, 1:].shape)
    near_rel = np.where(np.isfinite(dist.min(axis=-1))[..., None], near_rel / REL_SCALE, 0.0)
    return slot_rel / REL_SCALE, near_rel, lead


def _observe_plus(env: "SwarmEnv", rows, out: np.ndarray, *, body: bool) -> None:
    """Fill columns 10..15 of `out` (k, N, 16) with the "plus" values, in the wingmen's body
    frame if `body` ("relative-plus"; see the module docstring)."""
    slot_rel, near_rel, lead = _slot_and_nearest(env, rows, body=body)
    out[:, 0, 10:] = 0.0
    out[:, 1:, 14] = out[:, :1, 3]
    out[:, 1:, 15] = lead
    out[:, 1:, 10:12] = slot_rel
    out[:, 1:, 12:14] = near_rel
