"""Initial conditions: the paper's geometry, uniform random layouts, and exact placements.

A `Layout` holds the initial state of k episodes as batched arrays (metres, radians
counter-clockwise from +x, m/s, y up). Generators draw from a numpy Generator, vectorised
over episodes; rejection sampling loops over attempts, never over episodes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from swarmctl.config import EnvConfig
from swarmctl.errors import ScenarioError
from swarmctl.env.geometry import wrap_angle

# Clearances used by the generators (m), documented in docs/model.md.
START_CLEARANCE = 300.0  # obstacle rim to any UAV start
GOAL_CLEARANCE = 200.0  # obstacle rim to the goal circle
PLANE_MARGIN = 500.0  # starts and goals stay this far inside the plane
MIN_GOAL_DISTANCE = 3000.0  # random scenario: leader start to goal
WINGMAN_RING = (300.0, 1000.0)  # random scenario: wingman start distance from the leader

PARKED = -1.0e9  # m: both coordinates of a zone slot an episode does not use (varying counts)

KIND_NFZ, KIND_JAMMING = 0, 1
KINDS = {"nfz": KIND_NFZ, "jamming": KIND_JAMMING}


@dataclass
class Layout:
    """Initial state of k episodes with N = K + 1 UAVs (UAV 0 the leader) and M obstacles.

    pos (k, N, 2) m; heading (k, N) rad in (-pi, pi]; speed (k, N) m/s; goal (k, 2) m;
    obst_pos (k, M, 2) m; obst_radius (k, M) m; obst_vel (k, M, 2) m/s; obst_kind (k, M) int8.
    """

    pos: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    goal: np.ndarray
    obst_pos: np.ndarray
    obst_radius: np.ndarray
    obst_vel: np.ndarray
    obst_kind: np.ndarray

    def repeat(self, k: int) -> "Layout":
        """This single-episode layout (k = 1) repeated for k episodes."""
        return Layout(**{name: np.repeat(value, k, axis=0) for name, value in vars(self).items()})


def _uniform_box(rng: np.random.Generator, shape: tuple[int, ...], x: tuple[float, float], y: tuple[float, float]):
    out = np.empty(shape + (2,))
    out[..., 0] = rng.uniform(x[0], x[1], shape)
    out[..., 1] = rng.uniform(y[0], y[1], shape)
    return out


def _initial_motion(rng: np.random.Generator, k: int, cfg: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    n = cfg.wingmen + 1
    heading = wrap_angle(rng.uniform(0.0, 2.0 * math.pi, (k, n)))
    lo = np.array([cfg.leader.speed_min] + [cfg.wingman.speed_min] * cfg.wingmen)
    hi = np.array([cfg.leader.speed_max] + [cfg.wingman.speed_max] * cfg.wingmen)
    speed = lo + (hi - lo) * rng.random((k, n))
    return heading, speed


def _place_obstacles(
    rng: np.random.Generator,
    count: int,
    starts: np.ndarray,
    goal: np.ndarray,
    radius: float,
    box_x: tuple[float, float],
    box_y: tuple[float, float],
    goal_radius: float,
) -> np.ndarray:
    """(k, count, 2) obstacle centres in the box, clear of every start and of the goal circle.

    Each obstacle is drawn independently by rejection among 32 candidates per attempt.
    """
    k = starts.shape[0]
    out = np.empty((k, count, 2))
    todo = np.ones((k, count), dtype=bool)
    for _ in range(64):
        rows, cols = np.nonzero(todo)
        if rows.size == 0:
            return out
        cand = _uniform_box(rng, (rows.size, 32), box_x, box_y)  # (r, C, 2)
        d_start = np.linalg.norm(cand[:, :, None, :] - starts[rows][:, None, :, :], axis=-1).min(axis=-1)
        d_goal = np.linalg.norm(cand - goal[rows][:, None, :], axis=-1)
        ok = (d_start >= radius + START_CLEARANCE) & (d_goal >= radius + goal_radius + GOAL_CLEARANCE)
        has = ok.any(axis=1)
        first = ok.argmax(axis=1)
        out[rows[has], cols[has]] = cand[has, first[has]]
        todo[rows[has], cols[has]] = False
    raise ScenarioError(f"could not place {count} obstacles of radius {radius} m clear of starts and goal")


def _obstacle_motion(rng: np.random.Generator, k: int, m: int, cfg: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    direction = rng.uniform(0.0, 2.0 * math.pi, (k, m)) if cfg.obstacle_speed > 0 else np.zeros((k, m))
    vel = cfg.obstacle_speed * np.stack([np.cos(direction), np.sin(direction)], axis=-1)
    kind = rng.integers(0, 2, (k, m)).astype(np.int8)
    return vel, kind


def paper_layout(rng: np.random.Generator, k: int, cfg: EnvConfig) -> Layout:
    """The original geometry (units note), y up: start band low, goal band high, one obstacle between.

    Leader x 3000-4000, y 2500-3000; wingmen x 4000-5000, y 2500-3000; goal x 3000-5000,
    y 6000-6500; the first obstacle at x 3500, y 3500-4000. Extra obstacles (density sweeps)
    are uniform in x 1000-7000, y 2000-7000, clear of starts and goal.
    """
    n, m = cfg.wingmen + 1, cfg.zone_slots
    pos = np.empty((k, n, 2))
    pos[:, 0] = _uniform_box(rng, (k,), (3000.0, 4000.0), (2500.0, 3000.0))
    pos[:, 1:] = _uniform_box(rng, (k, n - 1), (4000.0, 5000.0), (2500.0, 3000.0))
    goal = _uniform_box(rng, (k,), (3000.0, 5000.0), (6000.0, 6500.0))
    heading, speed = _initial_motion(rng, k, cfg)
    obst = np.empty((k, m, 2))
    if m >= 1:
        obst[:, 0, 0] = 3500.0
        obst[:, 0, 1] = rng.uniform(3500.0, 4000.0, k)
    if m >= 2:
        obst[:, 1:] = _place_obstacles(
            rng, m - 1, pos, goal, cfg.obstacle_radius, (1000.0, 7000.0), (2000.0, 7000.0), cfg.goal_radius
        )
    vel, kind = _obstacle_motion(rng, k, m, cfg)
    return Layout(pos, heading, speed, goal, obst, np.full((k, m), cfg.obstacle_radius), vel, kind)


def random_layout(rng: np.random.Generator, k: int, cfg: EnvConfig) -> Layout:
    """Uniform layouts over the plane with minimum separations (docs/model.md).

    Leader and goal uniform inside the plane less PLANE_MARGIN, at least MIN_GOAL_DISTANCE
    apart; wingmen 300-1000 m from the leader; obstacles uniform over the plane, their rims
    START_CLEARANCE from every start and GOAL_CLEARANCE from the goal circle.
    """
    n, m = cfg.wingmen + 1, cfg.zone_slots
    bx = (PLANE_MARGIN, cfg.width - PLANE_MARGIN)
    by = (PLANE_MARGIN, cfg.height - PLANE_MARGIN)
    if math.hypot(bx[1] - bx[0], by[1] - by[0]) < MIN_GOAL_DISTANCE:
        raise ScenarioError(f"plane {cfg.width} x {cfg.height} m is too small for the random scenario")
    leader = _uniform_box(rng, (k,), bx, by)
    goal = np.empty((k, 2))
    todo = np.ones(k, dtype=bool)
    for _ in range(64):
        idx = np.flatnonzero(todo)
        if idx.size == 0:
            break
        cand = _uniform_box(rng, (idx.size, 32), bx, by)
        ok = np.linalg.norm(cand - leader[idx][:, None], axis=-1) >= MIN_GOAL_DISTANCE
        has = ok.any(axis=1)
        goal[idx[has]] = cand[has, ok.argmax(axis=1)[has]]
        todo[idx[has]] = False
    else:
        raise ScenarioError("could not place the goal far enough from the leader")
    # Wingmen on a ring around the leader, clipped into the plane margin.
    ang = rng.uniform(0.0, 2.0 * math.pi, (k, n - 1))
    rad = rng.uniform(*WINGMAN_RING, (k, n - 1))
    pos = np.empty((k, n, 2))
    pos[:, 0] = leader
    pos[:, 1:, 0] = np.clip(leader[:, None, 0] + rad * np.cos(ang), *bx)
    pos[:, 1:, 1] = np.clip(leader[:, None, 1] + rad * np.sin(ang), *by)
    heading, speed = _initial_motion(rng, k, cfg)
    obst = _place_obstacles(rng, m, pos, goal, cfg.obstacle_radius, (0.0, cfg.width), (0.0, cfg.height), cfg.goal_radius)
    vel, kind = _obstacle_motion(rng, k, m, cfg)
    return Layout(pos, heading, speed, goal, obst, np.full((k, m), cfg.obstacle_radius), vel, kind)


GENERATORS = {"paper": paper_layout, "random": random_layout}


def generate(rng: np.random.Generator, k: int, cfg: EnvConfig) -> Layout:
    """k episodes of `cfg.scenario`. With `cfg.obstacles_max` > 0 each episode keeps the first
    c ~ U{obstacles .. obstacles_max} of its M = obstacles_max zones and parks the rest at
    (PARKED, PARKED) m, still and out of reach (never nearest, never hit, never observed while
    one zone is in play); with 0 the draws are exactly those of a fixed count."""
    layout = GENERATORS[cfg.scenario](rng, k, cfg)
    if cfg.obstacles_max > 0:
        counts = rng.integers(cfg.obstacles, cfg.obstacles_max + 1, k)
        unused = np.arange(cfg.zone_slots)[None, :] >= counts[:, None]  # (k, M)
        layout.obst_pos[unused] = PARKED
        layout.obst_vel[unused] = 0.0
    return layout


# ----------------------------------------------------------------------------- placement


def _number(obj: Mapping[str, Any], key: str, where: str) -> float:
    if not isinstance(obj, Mapping):
        raise ScenarioError(f"{where}: expected a mapping, got {obj!r}")
    if key not in obj:
        raise ScenarioError(f"{where}: missing field '{key}'")
    value = obj[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ScenarioError(f"{where}.{key}: expected a finite number, got {value!r}")
    return float(value)


def layout_from_placement(scenario: Mapping[str, Any], cfg: EnvConfig) -> Layout:
    """A one-episode Layout that places every object exactly as `scenario` says.

    scenario = {"leader": {x, y, heading, speed}, "wingmen": [{x, y, heading, speed}, ...],
    "goal": {x, y}, "obstacles": [{x, y, radius[, kind, vx, vy]}, ...]} in m, rad, m/s.
    Raises ScenarioError for a missing field, a wrong wingman count, a speed outside the
    role's range, an object outside the plane, or a UAV starting inside an obstacle.
    """
    if not isinstance(scenario, Mapping):
        raise ScenarioError(f"scenario: expected a mapping, got {type(scenario).__name__}")
    for key in ("leader", "wingmen", "goal", "obstacles"):
        if key not in scenario:
            raise ScenarioError(f"scenario: missing field '{key}'")
    wingmen = scenario["wingmen"]
    obstacles = scenario["obstacles"]
    if not isinstance(wingmen, (list, tuple)) or len(wingmen) != cfg.wingmen:
        raise ScenarioError(f"scenario.wingmen: expected a list of {cfg.wingmen} wingmen, got {wingmen!r}")
    if not isinstance(obstacles, (list, tuple)):
        raise ScenarioError(f"scenario.obstacles: expected a list, got {obstacles!r}")
    uavs = [("scenario.leader", scenario["leader"], cfg.leader)] + [
        (f"scenario.wingmen[{i}]", w, cfg.wingman) for i, w in enumerate(wingmen)
    ]
    n, m = len(uavs), len(obstacles)
    pos, heading, speed = np.empty((1, n, 2)), np.empty((1, n)), np.empty((1, n))
    for i, (where, uav, limits) in enumerate(uavs):
        pos[0, i] = _number(uav, "x", where), _number(uav, "y", where)
        heading[0, i] = _number(uav, "heading", where)
        speed[0, i] = _number(uav, "speed", where)
        if not limits.speed_min <= speed[0, i] <= limits.speed_max:
            raise ScenarioError(
                f"{where}.speed: {speed[0, i]} m/s outside [{limits.speed_min}, {limits.speed_max}]"
            )
    goal = np.array([[_number(scenario["goal"], "x", "scenario.goal"), _number(scenario["goal"], "y", "scenario.goal")]])
    obst, radius = np.empty((1, m, 2)), np.empty((1, m))
    vel, kind = np.zeros((1, m, 2)), np.zeros((1, m), dtype=np.int8)
    for j, ob in enumerate(obstacles):
        where = f"scenario.obstacles[{j}]"
        obst[0, j] = _number(ob, "x", where), _number(ob, "y", where)
        radius[0, j] = _number(ob, "radius", where)
        if radius[0, j] <= 0:
            raise ScenarioError(f"{where}.radius: must be > 0, got {radius[0, j]}")
        vel[0, j] = float(ob.get("vx", 0.0)), float(ob.get("vy", 0.0))
        name = ob.get("kind", "nfz")
        if name not in KINDS:
            raise ScenarioError(f"{where}.kind: must be one of {sorted(KINDS)}, got {name!r}")
        kind[0, j] = KINDS[name]
    inside = lambda p: 0.0 <= p[0] <= cfg.width and 0.0 <= p[1] <= cfg.height  # noqa: E731
    for i, (where, _, _) in enumerate(uavs):
        if not inside(pos[0, i]):
            raise ScenarioError(f"{where}: position {tuple(pos[0, i])} outside the {cfg.width} x {cfg.height} m plane")
        for j in range(m):
            if np.linalg.norm(pos[0, i] - obst[0, j]) < radius[0, j]:
                raise ScenarioError(f"{where}: starts inside scenario.obstacles[{j}]")
    if not inside(goal[0]):
        raise ScenarioError(f"scenario.goal: position {tuple(goal[0])} outside the plane")
    return Layout(pos, wrap_angle(heading), speed, goal, obst, radius, vel, kind)
