"""The paper's reward constants and hand-built states shared by the reward tests.

Table 2 in metres (1 px = 10 m) and Section 5.1; expected values in the tests are computed from
these and the paper's equations, never by calling `swarmctl.env.rewards`.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from swarmctl.config import TERMS, EnvConfig, RewardConfig, unit_weights
from swarmctl.env import SwarmEnv
from tests.helpers import hand_wrap

REL = 1e-9
T = {name: i for i, name in enumerate(TERMS)}

# Table 2 (lengths x 10 m) and Section 5.1.
W, H = 10_000.0, 8_000.0
R_O = 200.0  # obstacle radius
D1 = 400.0  # arrival threshold
D2 = 500.0  # proximity threshold
S1 = 200.0  # basic safety boundary threshold
C1 = -50.0  # basic boundary penalty coefficient
P1 = -500.0  # collision penalty (Table 2)
P1_ROLE = {0: P1, 1: -1500.0}  # the wingman's is -1500 by default (deviation 35, docs/model.md)
C2 = {"leader": 10.0, "wingman": 5.0}
C3 = {"leader": 300.0, "wingman": 400.0}
C4 = {"leader": 0.1, "wingman": 1.0}
C5 = {"leader": -0.6, "wingman": -0.5}
C6 = 20.0  # m/s
C7 = 100.0
D = 300.0
SIGMA = 150.0
D3 = 500.0
P = {"leader": 2000.0, "wingman": 1000.0}
P2, P3 = 1500.0, 1000.0
T_MAX = 10  # steps
TGO_CAP = 10.0  # s (the library's bound on |dt_go|; the paper leaves it unbounded)
TGO_FLOOR = 100.0  # m/s (the library's floor on the closing speed V_C; the paper has none)
LEADER = dict(v_min=100.0, v_max=200.0, a_max=3.0, w_max=0.6)
WINGMAN = dict(v_min=100.0, v_max=500.0, a_max=8.0, w_max=1.2)
FAR_OBSTACLE = ((1000.0, 1000.0, 200.0),)


# ----------------------------------------------------------------------------- helpers


def uav(x, y, heading=0.0, speed=150.0):
    return {"x": float(x), "y": float(y), "heading": float(heading), "speed": float(speed)}


def scenario(leader, wingmen, goal=(9000.0, 4000.0), obstacles=FAR_OBSTACLE):
    return {
        "leader": leader,
        "wingmen": list(wingmen),
        "goal": {"x": float(goal[0]), "y": float(goal[1])},
        "obstacles": [{"x": float(x), "y": float(y), "radius": float(r)} for x, y, r in obstacles],
    }


UNIT = unit_weights(RewardConfig())  # the reward as written: every weight 1


def make_env(wingmen=1, reward_cfg: RewardConfig | None = None, **env_overrides) -> SwarmEnv:
    """env_overrides are EnvConfig fields (dt, reward="masac", ...); reward_cfg the RewardConfig
    (default: the paper's coefficients with unit weights)."""
    cfg = replace(EnvConfig(), wingmen=wingmen, **env_overrides)
    return SwarmEnv(cfg, reward_cfg if reward_cfg is not None else UNIT, n_envs=1, auto_reset=False)


def zeros(n_uavs):
    return np.zeros((1, n_uavs, 2))


def euler(x, y, psi, v, action=(0.0, 0.0), role=LEADER, dt=1.0):
    """Eq. (2): the state after one explicit-Euler step."""
    a = min(max(action[0], -1.0), 1.0) * role["a_max"]
    w = min(max(action[1], -1.0), 1.0) * role["w_max"]
    return (
        x + v * math.cos(psi) * dt,
        y + v * math.sin(psi) * dt,
        hand_wrap(psi + w * dt),
        min(max(v + a * dt, role["v_min"]), role["v_max"]),
    )


def heading_error(x, y, psi, goal):
    """phi = psi - theta, theta the bearing to the goal (Eq. 8, Figure 3a), wrapped to (-pi, pi]."""
    return hand_wrap(psi - math.atan2(goal[1] - y, goal[0] - x))


def gauss(d):
    """exp(-d^2 / (2 sigma^2)) of Eq. (9)."""
    return math.exp(-(d * d) / (2.0 * SIGMA * SIGMA))


def term(res, i, name):
    return float(res.terms[0, i, T[name]])


def slots(leader_xy, n_wingmen):
    """Q_i = L + D (cos a_i, sin a_i), a_i = (i - 1) 2 pi / N, N = n_wingmen + 1 UAVs."""
    n = n_wingmen + 1
    return [
        (leader_xy[0] + D * math.cos((i - 1) * 2.0 * math.pi / n), leader_xy[1] + D * math.sin((i - 1) * 2.0 * math.pi / n))
        for i in range(1, n_wingmen + 1)
    ]
