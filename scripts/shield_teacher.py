"""The geofence shield as a teacher: train behind the shield (`env.shield_horizon`) and, after
every SAC update, take one supervised step that pulls each actor's mean action toward what
the shield flew wherever it overrode that role's command (behaviour cloning of the
overrides, in the spirit of DAgger: the expert labels the states the learner's own policy
reaches). The aim is a policy that flies without the shield: the price per override
(`reward.shield_cost`) tells the critics an override is bad, but the actors never see the
safe command itself, since the replay keeps the command they gave.

    python scripts/shield_teacher.py [--lr-scale X] [--batch B] train --workers 0 \
        --config configs/shield.toml --set reward.shield_cost=30 --seed 0 --run /tmp/teach-s0
    swarmctl eval --run /tmp/teach-s0 --shield 0 --wingmen 1,3 --obstacles 10 --perturb-goal \
        --episodes 100 --seed 2026 --no-save

    --lr-scale X   the supervised step's Adam learning rate, X times `sac.actor_lr` (default 1)
    --batch B      overridden UAV-steps per role in each supervised step (default 128)
    --min-rows M   a role's supervised steps start once it has M rows (default 256)

What the step sees: every UAV-step the shield changed (the observation the actor acted on
and the action the shield let it fly, in [-1, 1]), kept per role in a ring of 20,000 rows
(the wingmen's rows train the shared wingman actor). Loss per role: the mean over B rows of
|tanh(mean(obs)) - flown|^2, on its own Adam optimiser (not checkpointed: a resumed study
run does not repeat bit for bit; a fresh one repeats from its seed). It starts once a role
has `--min-rows` rows. Everything else is `swarmctl train` unchanged (in process only: the patches do
not reach Ray workers). On exit the script prints a JSON line: episodes trained, the env's
override count, overridden rows per role, supervised steps and the last 1000 steps' mean loss per role.
Used for docs/learning.md, session 29 (not adopted unless that section says so).
"""

from __future__ import annotations

import json
import sys
from collections import deque

import numpy as np
import torch

import swarmctl.env.core as core
from swarmctl.actors.rollout import Rollout
from swarmctl.cli import main
from swarmctl.env.shield import shield_actions
from swarmctl.learner.nets import actor_head
from swarmctl.learner.sac import SacLearner
from swarmctl.training import Trainer

from shield_study import _fail, check_in_process_train  # scripts/ is on sys.path when run as a script

CAPACITY = 20_000
STUDY = {"lr_scale": 1.0, "batch": 128, "min_rows": 256, "episodes": 0, "steps": 0, "losses": deque(maxlen=1000), "shield_overrides": 0}
_step, _update, _run = Rollout.step, SacLearner.update, Trainer.run


class TeacherBuffer:
    """Per-role ring of (observation (D,), flown action (2,)) rows of overridden UAV-steps."""

    def __init__(self, obs_dim: int):
        self.obs = np.zeros((2, CAPACITY, obs_dim), np.float32)
        self.act = np.zeros((2, CAPACITY, 2), np.float32)
        self.total = np.zeros(2, np.int64)  # rows ever added per role

    def add(self, role: int, obs: np.ndarray, act: np.ndarray) -> None:
        """Append rows obs (m, D), act (m, 2) for `role` (0 leader, 1 wingman)."""
        m = len(obs)
        if m == 0:
            return
        rows = (self.total[role] + np.arange(m)) % CAPACITY
        self.obs[role, rows], self.act[role, rows] = obs, act
        self.total[role] += m

    def sample(self, batch: int, rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """obs (2, B, D), flown (2, B, 2) and weight (2,) (0 for a role with fewer than `--min-rows` rows)."""
        size = np.minimum(self.total, CAPACITY)
        idx = [rng.integers(0, max(int(s), 1), batch) for s in size]
        obs = np.stack([self.obs[r, idx[r]] for r in range(2)])
        act = np.stack([self.act[r, idx[r]] for r in range(2)])
        return torch.from_numpy(obs), torch.from_numpy(act), torch.from_numpy((size >= STUDY["min_rows"]).astype(np.float32))


def teaching_shield(env, a: np.ndarray) -> np.ndarray:
    """swarmctl.env.shield.shield_actions, keeping the command and the flown actions on the env."""
    flown = shield_actions(env, a)
    env.teacher_step = (a.astype(np.float32), flown.astype(np.float32))
    return flown


def step(self, policy, *, explore: bool = False):
    """Rollout.step, then the UAV-steps the shield overrode go to the teacher buffer."""
    obs = self.obs
    self.env.teacher_step = None
    batch = _step(self, policy, explore=explore)
    if self.env.teacher_step is not None:
        cmd, flown = self.env.teacher_step
        over = (cmd != flown).any(axis=-1)  # (n, N), as the env counts overrides
        buf = STUDY.setdefault("buffer", TeacherBuffer(obs.shape[-1]))
        buf.add(0, obs[:, 0][over[:, 0]], flown[:, 0][over[:, 0]])
        buf.add(1, obs[:, 1:][over[:, 1:]], flown[:, 1:][over[:, 1:]])
    return batch


def update(self, b):
    """SacLearner.update, then one supervised step of the actors toward the shield's actions."""
    stats = _update(self, b)
    buf = STUDY.get("buffer")
    if buf is None or buf.total.max() < STUDY["min_rows"]:
        return stats
    if "opt" not in STUDY:
        STUDY["opt"] = torch.optim.Adam(self.actor.parameters(), lr=STUDY["lr_scale"] * self.cfg.actor_lr)
        STUDY["rng"] = np.random.default_rng(int(STUDY["seed"]) + 7919)
    obs, flown, weight = buf.sample(STUDY["batch"], STUDY["rng"])
    mean, _ = actor_head(self.actor(obs))  # (2, B, 2)
    loss = ((torch.tanh(mean) - flown) ** 2).sum(-1).mean(-1)  # (2,) per role
    opt = STUDY["opt"]
    opt.zero_grad(set_to_none=True)
    (loss * weight).sum().backward()
    opt.step()
    opt.zero_grad(set_to_none=True)  # the SAC step computes its own gradients
    STUDY["steps"] += 1
    STUDY["losses"].append(loss.detach().numpy() * weight.numpy())  # the last 1000 kept
    return stats


def run(self, *args, **kwargs):
    try:
        return _run(self, *args, **kwargs)
    finally:
        STUDY["episodes"], STUDY["shield_overrides"] = self.episodes, self.env.shield_overrides


def _parse(argv: list[str]) -> list[str]:
    """Take the study's own flags off the front of argv; the rest goes to swarmctl."""
    rest = list(argv)
    while rest and rest[0] in ("--lr-scale", "--batch", "--min-rows"):
        flag = rest.pop(0)
        try:
            value = float(rest.pop(0)) if flag == "--lr-scale" else int(rest.pop(0))
        except (IndexError, ValueError):
            sys.exit(_fail(f"{flag} takes a number"))
        if not value > 0:
            sys.exit(_fail(f"{flag} must be > 0"))
        STUDY[flag[2:].replace("-", "_")] = value
    check_in_process_train(rest)
    seeds = [rest[i + 1] for i, a in enumerate(rest[:-1]) if a == "--seed"]
    STUDY["seed"] = int(seeds[-1]) if seeds and seeds[-1].isdigit() else 0
    return rest


if __name__ == "__main__":
    sys.argv[1:] = _parse(sys.argv[1:])
    core.shield_actions = teaching_shield
    Rollout.step, SacLearner.update, Trainer.run = step, update, run
    try:
        main()
    finally:
        buf = STUDY.get("buffer")
        last = np.mean(list(STUDY["losses"]), axis=0).round(4).tolist() if STUDY["losses"] else None
        print(json.dumps({"episodes": STUDY["episodes"], "shield_overrides": STUDY["shield_overrides"],
                          "overridden_rows": None if buf is None else buf.total.tolist(),
                          "supervised_steps": STUDY["steps"], "loss_last_1000": last}))
