"""A local planner's safe heading for every UAV: the "relative-tgo-plan" observation (not in the paper).

The paper's observation shows one zone, the nearest; among ten zones a policy that sees one
at a time must plan a route it cannot see. This planner does that part for it, and the
actor only has to learn to follow (docs/model.md deviation 38, docs/learning.md session 30):
each UAV's target is the goal for the leader and the leader for a wingman (so the wingmen
learn nothing of their formation slots, as in MASAC-CA). From the bearing b to the target
the planner tries the headings b, b + 5 deg, b - 5 deg, b + 10 deg, ... round to b + 180
deg and keeps the first whose straight ray of length reach = clip(distance to target,
PLAN_MIN_REACH, PLAN_REACH) keeps PLAN_MARGIN clear of every zone rim (zones at their
present positions) and ends inside the plane; with none such, the clearest. A greedy
vector-field-histogram step, decentralised (a UAV uses its own position, its target and
the zone map), batched over environments, UAVs, headings and zones with no Python loop.

    heading = planned_heading(pos, target, zones, radius, plane=(W, H))   # (k, N) rad
"""

from __future__ import annotations

import numpy as np

from swarmctl.env.geometry import norm2

PLAN_STEP = np.deg2rad(5.0)  # rad between candidate headings
PLAN_REACH = 2000.0  # m: longest ray tested
PLAN_MIN_REACH = 500.0  # m: shortest ray tested (a target close by still sees the zone behind it)
PLAN_MARGIN = 150.0  # m a free ray keeps from every zone rim
OFFSETS = np.array([0.0] + [s * i * PLAN_STEP for i in range(1, 36) for s in (1.0, -1.0)] + [np.pi])  # (73,) rad, by |offset|


def planned_heading(pos: np.ndarray, target: np.ndarray, zones: np.ndarray, radius: np.ndarray, *,
                    plane: tuple[float, float]) -> np.ndarray:
    """The planned heading (k, N) in rad (counter-clockwise from +x, not wrapped) of N UAVs in
    k environments.

    pos, target (k, N, 2) m; zones (k, M, 2) zone centres in m (parked zones far off the plane
    are never in the way); radius (k, M) m; plane (width, height) m.
    """
    to_target = target - pos
    dist = norm2(to_target)  # (k, N)
    heading = np.arctan2(to_target[..., 1], to_target[..., 0])[..., None] + OFFSETS  # (k, N, C)
    reach = np.clip(dist, PLAN_MIN_REACH, PLAN_REACH)[..., None]  # (k, N, 1)
    ux, uy = np.cos(heading), np.sin(heading)
    width, height = plane
    ex, ey = pos[..., 0:1] + reach * ux, pos[..., 1:2] + reach * uy  # (k, N, C) the rays' ends
    inside = (ex >= 0.0) & (ex <= width) & (ey >= 0.0) & (ey <= height)
    if zones.shape[1] == 0:
        return heading[..., 0]
    rel = zones[:, None, :, :] - pos[:, :, None, :]  # (k, N, M, 2) zone centres from each UAV
    d2 = rel[..., 0] ** 2 + rel[..., 1] ** 2  # (k, N, M)
    along = ux[..., None] * rel[:, :, None, :, 0] + uy[..., None] * rel[:, :, None, :, 1]  # (k, N, C, M) m
    t = np.clip(along, 0.0, reach[..., None])  # the closest point of the ray to each centre, m from the UAV
    near2 = d2[:, :, None, :] - t * (2.0 * along - t)  # squared closest approach, m^2
    free = inside & (near2 >= ((radius + PLAN_MARGIN) ** 2)[:, None, None, :]).all(axis=-1)  # (k, N, C)
    pick = np.argmax(free, axis=-1)  # the free heading closest to the bearing (0 where none is free)
    stuck = ~free.any(axis=-1)
    if stuck.any():  # no free heading: the clearest one that ends inside the plane
        gap = (np.sqrt(np.maximum(near2[stuck], 0.0)) - radius[np.nonzero(stuck)[0]][:, None, :]).min(axis=-1)
        pick[stuck] = np.argmax(np.where(inside[stuck], gap, -np.inf), axis=-1)
    return np.take_along_axis(heading, pick[..., None], axis=-1)[..., 0]
