"""Configuration: frozen dataclasses whose defaults are the paper's values (in SI units),
plus the tuned reward weights the paper does not give (docs/learning.md).

`configs/paper.toml` spells out the same values with the paper's symbols; a test keeps the
two equal, so no file is needed to run. Lengths from the paper's Table 2 are in 10 m pixels
and appear here multiplied by 10 (see docs/model.md).

    cfg = load_config("configs/paper.toml", overrides=["env.dt=0.1"])

Unknown keys, wrong types and out-of-range values raise `ConfigError` naming the key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

from swarmctl.errors import ConfigError

TERMS = (
    "edge",
    "obs",
    "goal",
    "follow",
    "stagnation",
    "time_penalty",
    "speed",
    "reachstep",
    "termination",
    "dtgo",
)
"""Names of the reward terms of Section 3.3, in the column order of `rewards.terms`."""

SCENARIOS = ("paper", "random")
ALGOS = ("masac-ca", "masac-ca+", "masac", "maddpg", "random")
MAX_SEED = 2**63 - 1  # seeds: 0 .. 2^63 - 1 (the workers' own are 63-bit, actors/worker.py; numpy and torch take them all)
SAC_ALGOS = ALGOS[:3]  # the ones SacLearner trains (`sac.policy_avg_tau` applies to them)
REWARDS = ("masac-ca", "masac-ca+", "masac")
OBSERVATIONS = ("paper", "plus", "relative", "relative-plus", "relative-tgo", "relative-tgo2", "relative-tgo-plan", "relative-tgo-plan-ttc",
                "relative-tgo-plan-ttc-plus")
PLAN_TARGETS = ("leader", "goal", "goal-wait", "goal-wait-track", "goal-wait-hold", "slot", "slot-clear")  # env.plan_target: what a wingman's planner steers toward ("relative-tgo-plan")
SHIELD_ROLES = ("all", "leader", "wingmen")  # env.shield_roles: whose commands the geofence shield filters
BACKWARDS = ("autograd", "fused", "compiled")  # how SacLearner computes gradients (sac.backward)
# observation widths per layout: swarmctl.env.observations.obs_dim (10 for the paper's, 12-16 for the others)


def _check(ok: bool, key: str, message: str) -> None:
    if not ok:
        raise ConfigError(key, message)


def _positive(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        _check(math.isfinite(value) and value > 0, name, f"must be > 0, got {value!r}")


def _non_negative(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        _check(math.isfinite(value) and value >= 0, name, f"must be >= 0, got {value!r}")


def _non_positive(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        _check(math.isfinite(value) and value <= 0, name, f"must be <= 0 (a penalty), got {value!r}")


@dataclass(frozen=True, kw_only=True)
class RoleLimits:
    """Kinematic limits of one role (Section 5.1). Speeds m/s, accel m/s^2, turn rate rad/s."""

    speed_min: float
    speed_max: float
    accel_max: float
    turn_rate_max: float

    def __post_init__(self) -> None:
        _positive(self, "speed_min", "speed_max", "accel_max", "turn_rate_max")
        _check(self.speed_min <= self.speed_max, "speed_min", f"must be <= speed_max ({self.speed_max})")


@dataclass(frozen=True, kw_only=True)
class EnvConfig:
    """The simulated world (Section 5.1, Table 2). Lengths m, times s, steps counted."""

    width: float = 10_000.0  # plane x extent (m)
    height: float = 8_000.0  # plane y extent (m)
    dt: float = 1.0  # Delta t of Eq. (2) in training (s)
    eval_dt: float = 0.1  # Delta t in evaluation (s)
    wingmen: int = 1  # K = N - 1
    obstacles: int = 1  # number of circular zones
    obstacles_max: int = 0  # > 0: each episode draws its zone count from obstacles..obstacles_max (not in the paper)
    obstacle_radius: float = 200.0  # R_O / d_O (20 px)
    obstacle_speed: float = 0.0  # m/s; > 0 makes obstacles move (dynamic obstacle)
    goal_radius: float = 400.0  # D1 (40 px)
    max_steps: int = 1000  # leader timeout (steps)
    arrival_window: float = 10.0  # T_max (s): wingmen must arrive within this time of the leader
    scenario: str = "paper"  # "paper" | "random"
    reward: str = "masac-ca"  # "masac-ca" | "masac-ca+" | "masac"
    observation: str = "relative-tgo-plan-ttc"  # one of OBSERVATIONS (widths and columns: swarmctl/env/observations.py, docs/model.md); "relative-tgo" before session 42
    plan_target: str = "goal-wait"  # "relative-tgo-plan" wingmen plan toward: "leader" (s30; the default before s42), "goal" (31), "goal-wait" (33), "goal-wait-track", "slot", "slot-clear" (39), "goal-wait-hold" (40)
    plan_margin: float = 150.0  # m the planner's path keeps from every zone rim ("relative-tgo-plan"; swarmctl/env/planner.py)
    plan_turn_cost: float = 1.0  # rad/rad: the planner's weight on a candidate's turn from own heading (0: nearest the bearing; the default before s42)
    plan_saturate: bool = False  # a planned heading behind the UAV (more than 90 deg off) reads sin = +-1, the turn's side (s40)
    goal_perturb: bool = False  # robustness test of Section 5.3.3
    goal_perturb_start: int = 80  # first perturbed frame (step)
    goal_perturb_end: int = 180  # last perturbed frame (step)
    goal_perturb_sigma: float = 100.0  # m, std of the goal offset in perturbed frames
    shield_horizon: float = 0.0  # s; > 0: the geofence shield looks this far ahead (env/shield.py; not in the paper)
    shield_margin: float = 100.0  # m the shield keeps from every zone rim and plane edge
    shield_fraction: float = 1.0  # share of training episodes flown with the shield (drawn per episode)
    shield_roles: str = "all"  # UAVs the shield flies: "all" | "leader" | "wingmen" (the others fly their own commands)
    leader: RoleLimits = field(
        default_factory=lambda: RoleLimits(speed_min=100.0, speed_max=200.0, accel_max=3.0, turn_rate_max=0.6)
    )
    wingman: RoleLimits = field(
        default_factory=lambda: RoleLimits(speed_min=100.0, speed_max=500.0, accel_max=8.0, turn_rate_max=1.2)
    )

    def __post_init__(self) -> None:
        _positive(self, "width", "height", "dt", "eval_dt", "obstacle_radius", "goal_radius", "plan_margin")
        _non_negative(self, "obstacle_speed", "goal_perturb_sigma", "shield_horizon", "shield_margin", "plan_turn_cost")
        _check(self.wingmen >= 1, "wingmen", f"must be >= 1, got {self.wingmen}")
        _check(self.obstacles >= 0, "obstacles", f"must be >= 0, got {self.obstacles}")
        _check(self.obstacles_max == 0 or self.obstacles_max >= self.obstacles, "obstacles_max",
               f"must be 0 (off) or >= obstacles ({self.obstacles}), got {self.obstacles_max}")
        _check(self.obstacles_max == 0 or self.obstacles >= 1, "obstacles", "must be >= 1 when obstacles_max > 0")
        _check(self.max_steps >= 1, "max_steps", f"must be >= 1, got {self.max_steps}")
        _check(0.0 <= self.shield_fraction <= 1.0, "shield_fraction", f"must be in [0, 1], got {self.shield_fraction}")
        _check(self.shield_roles in SHIELD_ROLES, "shield_roles", f"must be one of {SHIELD_ROLES}, got {self.shield_roles!r}")
        _check(self.arrival_window > 0, "arrival_window", f"must be > 0, got {self.arrival_window}")
        _check(self.scenario in SCENARIOS, "scenario", f"must be one of {SCENARIOS}, got {self.scenario!r}")
        _check(self.reward in REWARDS, "reward", f"must be one of {REWARDS}, got {self.reward!r}")
        _check(self.observation in OBSERVATIONS, "observation", f"must be one of {OBSERVATIONS}, got {self.observation!r}")
        _check(self.plan_target in PLAN_TARGETS, "plan_target", f"must be one of {PLAN_TARGETS}, got {self.plan_target!r}")
        _check(
            0 <= self.goal_perturb_start <= self.goal_perturb_end,
            "goal_perturb_start",
            f"must satisfy 0 <= start <= goal_perturb_end ({self.goal_perturb_end})",
        )

    @property
    def zone_slots(self) -> int:
        """M, the zone arrays' width: `obstacles`, or `obstacles_max` when counts vary."""
        return max(self.obstacles, self.obstacles_max)


@dataclass(frozen=True, kw_only=True)
class TermWeights:
    """The weights w of Eq. (15) and of the wingman reward; the paper gives none, so all start at 1."""

    edge: float = 1.0
    obs: float = 1.0
    goal: float = 1.0
    follow: float = 1.0
    stagnation: float = 1.0
    time_penalty: float = 1.0
    speed: float = 1.0
    reachstep: float = 1.0
    termination: float = 1.0
    dtgo: float = 1.0

    def __post_init__(self) -> None:
        for name in TERMS:
            value = getattr(self, name)
            _check(math.isfinite(value), name, f"must be finite, got {value!r}")

    def vector(self) -> tuple[float, ...]:
        """Weights in `TERMS` order."""
        return tuple(getattr(self, name) for name in TERMS)


# The weights swarmctl trains with (docs/learning.md records how they were chosen). The paper
# gives none; TermWeights() (all 1) is the reward exactly as written, see unit_weights().
LEADER_WEIGHTS = TermWeights(
    edge=0.1, obs=0.1, goal=0.02, follow=0.001, stagnation=0.01, time_penalty=0.01,
    speed=0.01, reachstep=0.1, termination=0.05, dtgo=1.0,
)
WINGMAN_WEIGHTS = TermWeights(
    edge=0.1, obs=0.1, goal=0.01, follow=0.05, stagnation=0.01, time_penalty=0.01,
    speed=1.0, reachstep=0.5, termination=1.0, dtgo=0.003,
)


@dataclass(frozen=True, kw_only=True)
class RoleReward:
    """Per-role coefficients of Table 2. Penalties are stored with their sign."""

    goal_reward: float  # P: reward on arrival
    collision_penalty: float = -500.0  # P1
    boundary_coef: float = -50.0  # C1
    boundary_threshold: float = 200.0  # S1 (m, 20 px)
    heading_coef: float  # C2: goal term is -C2 |phi| (phi in rad) before arrival
    formation_coef: float  # C3
    stagnation_coef: float  # C4: stagnation term is -C4 N_S
    time_coef: float  # C5 (negative)
    tgo_coef: float = 0.0  # C7: dtgo term is -C7 |t_go,k - t_go,0| (wingmen only)
    weights: TermWeights = field(default_factory=TermWeights)

    def __post_init__(self) -> None:
        _non_positive(self, "collision_penalty", "boundary_coef", "time_coef")
        _non_negative(self, "goal_reward", "heading_coef", "formation_coef", "stagnation_coef", "tgo_coef")
        _positive(self, "boundary_threshold")


@dataclass(frozen=True, kw_only=True)
class MasacReward:
    """Coefficients of the baseline MASAC reward (Fang et al. 2024), see docs/model.md."""

    goal_distance_coef: float = 1e-3  # per m: goal term is -coef * d_G before arrival
    formation_distance: float = 500.0  # m (50 px): constant formation reward inside
    formation_reward: float = 1.0  # per wingman per step inside formation_distance
    formation_distance_coef: float = 1e-3  # per m: penalty -coef * l_i outside it
    speed_bonus: float = 1.0  # per step when within formation_distance and |dv| < speed_tolerance

    def __post_init__(self) -> None:
        _non_negative(self, "goal_distance_coef", "formation_reward", "formation_distance_coef", "speed_bonus")
        _positive(self, "formation_distance")


@dataclass(frozen=True, kw_only=True)
class RewardConfig:
    """Table 2's reward parameters shared by both roles, plus each role's own."""

    proximity_threshold: float = 500.0  # D2 (m, 50 px): edge penalty halves inside it
    formation_distance: float = 300.0  # D (m, 30 px): ideal leader-slot distance
    formation_sigma: float = 150.0  # sigma (m, 15 px)
    coordination_distance: float = 500.0  # D3 (m, 50 px)
    speed_tolerance: float = 20.0  # C6 (m/s, 2 px/s)
    stagnation_distance: float = 50.0  # N_max (m per 1 s of flight, 5 px)
    formation_reward: float = 1500.0  # P2
    mission_reward: float = 1000.0  # P3
    reachstep_max: float = 200.0  # r_reachstep = max - slope * dt_i
    reachstep_slope: float = 20.0
    tgo_cap: float = 10.0  # s: |t_go difference| is clipped to this in the dtgo reward (the paper leaves it unbounded)
    tgo_obs_cap: float = 10.0  # s: the "relative-tgo" observation's t_go gap is clipped to +- this and divided by it
    tgo_speed_floor: float = 100.0  # m/s: closing speed floor in t_go = d / V_C (the slowest UAV speed; 1 m/s before session 22)
    slot_shaping: float = 0.05  # masac-ca+ only: the follow term also has -slot_shaping * |P_k - Q_k| (per m)
    slot_zone_gate: bool = False  # masac-ca+ only: no slot pull while the wingman is within 2 R_O of a zone centre (session 38)
    shield_cost: float = 0.0  # reward taken from a UAV per step the geofence shield overrides it (not in the paper)
    shield_cost_wingman_factor: float = 1.0  # a wingman pays this multiple of shield_cost per override
    leader: RoleReward = field(
        default_factory=lambda: RoleReward(
            goal_reward=2000.0, heading_coef=10.0, formation_coef=300.0, stagnation_coef=0.1, time_coef=-0.6,
            weights=LEADER_WEIGHTS,
        )
    )
    wingman: RoleReward = field(
        default_factory=lambda: RoleReward(
            goal_reward=1000.0,
            collision_penalty=-1500.0,  # NOT Table 2's -500 (deviation 35): wingmen flew into the zone
            heading_coef=5.0,
            formation_coef=400.0,
            stagnation_coef=1.0,
            time_coef=-0.5,
            tgo_coef=100.0,
            weights=WINGMAN_WEIGHTS,
        )
    )
    masac: MasacReward = field(default_factory=MasacReward)

    def __post_init__(self) -> None:
        _positive(
            self,
            "proximity_threshold",
            "formation_distance",
            "formation_sigma",
            "coordination_distance",
            "speed_tolerance",
            "stagnation_distance",
            "tgo_cap",
            "tgo_obs_cap",
            "tgo_speed_floor",
        )
        _non_negative(self, "slot_shaping", "shield_cost", "shield_cost_wingman_factor")
        _non_negative(self, "formation_reward", "mission_reward", "reachstep_max", "reachstep_slope")


@dataclass(frozen=True, kw_only=True)
class SacConfig:
    """Table 1 and Section 5.1: the SAC learner's hyperparameters."""

    actor_lr: float = 1e-3
    critic_lr: float = 3e-3
    alpha_lr: float = 3e-4
    tau: float = 0.01
    gamma: float = 0.9
    batch_size: int = 128
    hidden: tuple[int, ...] = (256, 256)
    init_std: float = 0.1  # weights ~ N(0, 0.1), read as std (torch.nn.init.normal_)
    initial_alpha: float = 1.0
    target_entropy: float = -2.0  # -|A|; the paper gives none
    ou_sigma: float = 0.1
    ou_theta: float = 0.1
    ou_dt: float = 0.01
    ou_episodes: int = 20  # OU noise only in the first episodes
    n_step: int = 3  # n-step targets; 1 is Eq. (17) as written (not in the paper; docs/learning.md)
    policy_avg_tau: float = 0.001  # > 0: a Polyak-averaged actor, updated at this rate, is the evaluated policy (not in the paper)
    critic_norm: bool = True  # layer normalisation in the critics' hidden layers (not in the paper; False is the paper's)
    bf16: bool = False  # bfloat16 matmuls (weights, optimiser, losses stay fp32): every product with autograd, the hidden ones with "compiled"
    backward: str = "fused"  # "fused" | "autograd" | "compiled": hand-written backward passes, the same update, faster; "compiled" runs them through torch.compile (learner/fused.py)
    mirror: bool = False  # reflect a random half of each sampled batch (y -> H - y; learner/mirror.py); one wingman only (not in the paper)
    lr_final: float = 1.0  # < 1: actor and critic learning rates fall linearly over the run's episodes to this fraction (alpha's stays; not in the paper)

    def __post_init__(self) -> None:
        _positive(self, "actor_lr", "critic_lr", "alpha_lr", "init_std", "initial_alpha", "ou_dt")
        _non_negative(self, "ou_sigma", "ou_theta")
        _check(0 < self.tau <= 1, "tau", f"must be in (0, 1], got {self.tau}")
        _check(0 <= self.gamma < 1, "gamma", f"must be in [0, 1), got {self.gamma}")
        _check(self.batch_size >= 1, "batch_size", f"must be >= 1, got {self.batch_size}")
        _check(len(self.hidden) >= 1 and all(h >= 1 for h in self.hidden), "hidden", "must be positive sizes")
        _check(self.ou_episodes >= 0, "ou_episodes", f"must be >= 0, got {self.ou_episodes}")
        _check(self.n_step >= 1, "n_step", f"must be >= 1, got {self.n_step}")
        _check(0 <= self.policy_avg_tau <= 1, "policy_avg_tau", f"must be in [0, 1], got {self.policy_avg_tau}")
        _check(self.backward in BACKWARDS, "backward", f"must be one of {BACKWARDS}, got {self.backward!r}")
        _check(0 <= self.lr_final <= 1, "lr_final", f"must be in [0, 1], got {self.lr_final}")
        _check(self.lr_final == 1 or self.backward != "compiled", "lr_final", "needs sac.backward = 'fused' or 'autograd' (the compiled step is specialised to its learning rates)")
        _check(not (self.bf16 and self.backward == "fused"), "bf16", "needs sac.backward = 'autograd' or 'compiled' (the fused update is float32)")


@dataclass(frozen=True, kw_only=True)
class TrainConfig:
    """The training schedule (Table 1, Algorithm 1)."""

    algo: str = "masac-ca"  # "masac-ca" | "masac-ca+" | "masac" (baseline reward) | "maddpg" | "random"
    episodes: int = 800  # Maxepisode
    replay_capacity: int = 20_000  # replay buffer B
    learning_starts: int = 128  # updates begin once the replay holds M = batch transitions
    updates_per_step: float = 1.0  # update-to-data ratio (Algorithm 1: one per env step)
    envs: int = 1  # sub-environments stepped together by one rollout (1: the paper's sequential loop)
    checkpoint_every: int = 50  # episodes between `latest` checkpoints
    snapshot_every: int = 0  # > 0: episodes between policy snapshots checkpoints/snapshots/ep<N>.pt (evaluation only)
    maddpg_noise: float = 0.1  # std of MADDPG's Gaussian exploration noise (normalised actions)
    seed: int = 0

    def __post_init__(self) -> None:
        _check(self.algo in ALGOS, "algo", f"must be one of {ALGOS}, got {self.algo!r}")
        _check(0 <= self.seed <= MAX_SEED, "seed", f"must be in [0, {MAX_SEED}], got {self.seed}")
        _check(self.envs >= 1, "envs", f"must be >= 1, got {self.envs}")
        _check(self.checkpoint_every >= 1, "checkpoint_every", f"must be >= 1, got {self.checkpoint_every}")
        _check(self.snapshot_every >= 0, "snapshot_every", f"must be >= 0, got {self.snapshot_every}")
        _non_negative(self, "maddpg_noise")
        _check(self.episodes >= 1, "episodes", f"must be >= 1, got {self.episodes}")
        _check(self.replay_capacity >= 1, "replay_capacity", f"must be >= 1, got {self.replay_capacity}")
        _check(self.learning_starts >= 1, "learning_starts", f"must be >= 1, got {self.learning_starts}")
        _check(self.updates_per_step > 0, "updates_per_step", f"must be > 0, got {self.updates_per_step}")


@dataclass(frozen=True, kw_only=True)
class DistributedConfig:
    """Ray rollout workers (`swarmctl train --workers N`, docs/scaling.md). Not in the paper."""

    envs_per_worker: int = 2  # sub-environments each worker steps together (2: half the wake-ups per update, docs/scaling.md)
    fragment_steps: int = 1  # env steps per fragment a worker sends (x envs_per_worker transitions)
    broadcast_every: int = 1  # learner updates between weight broadcasts (at most one ray.put each, at the next request)
    max_policy_lag: int = 8  # most weight versions a fragment's policy may be behind the learner
    rate_tolerance: float = 1.0  # fragments per worker the inserts may run ahead of the updates
    cpus_per_worker: float = 1.0  # Ray CPUs reserved per worker
    max_restarts: int = 20  # worker restarts before training gives up
    start_timeout: float = 60.0  # s to wait for workers to start (cluster without room: an error)
    transport: str = "auto"  # "auto": shared memory for workers on the learner's node, Ray's objects otherwise; "ray": always Ray's
    deterministic: bool = True  # fragments inserted in a fixed order with fixed weight versions: the same seed, the same run (docs/scaling.md)

    def __post_init__(self) -> None:
        for name in ("envs_per_worker", "fragment_steps", "broadcast_every", "max_policy_lag"):
            _check(getattr(self, name) >= 1, name, f"must be >= 1, got {getattr(self, name)}")
        _positive(self, "rate_tolerance", "cpus_per_worker", "start_timeout")
        _check(self.max_restarts >= 0, "max_restarts", f"must be >= 0, got {self.max_restarts}")
        _check(self.transport in ("auto", "ray"), "transport", f"must be 'auto' or 'ray', got {self.transport!r}")


@dataclass(frozen=True, kw_only=True)
class Config:
    """The whole resolved configuration of a run."""

    env: EnvConfig = field(default_factory=EnvConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    sac: SacConfig = field(default_factory=SacConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    distributed: DistributedConfig = field(default_factory=DistributedConfig)


def unit_weights(rc: RewardConfig) -> RewardConfig:
    """`rc` with every reward weight 1: the paper's reward exactly as written (Eq. 15)."""
    return replace(rc, leader=replace(rc.leader, weights=TermWeights()), wingman=replace(rc.wingman, weights=TermWeights()))


# Loading and writing TOML live in swarmctl.configfile; re-exported here for one import path,
# lazily (PEP 562), so that importing swarmctl.configfile first is no import cycle.
_FROM_CONFIGFILE = ("config_from_dict", "load_config", "to_dict", "to_toml")


def __getattr__(name: str):
    if name in _FROM_CONFIGFILE:
        from swarmctl import configfile

        return getattr(configfile, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["Config", "DistributedConfig", "EnvConfig", "RewardConfig", "SacConfig", "TrainConfig", "TermWeights", "RoleLimits",
           "RoleReward", "MasacReward", "TERMS", "ALGOS", "load_config", "config_from_dict", "to_dict", "to_toml", "unit_weights"]
