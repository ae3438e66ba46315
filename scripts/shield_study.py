"""Ways tried to train behind the geofence shield (`env.shield_horizon`) and still get a
policy that flies without it: `swarmctl train --workers 0` with any of

    --shield-off-after N   the shield flies episodes 1..N only; from episode N + 1 on the UAVs
                           fly on their own (a curriculum: the shield makes the zones learnable,
                           the rest of the run learns to avoid them unaided)
    --relabel              the replay stores the action the shield let each UAV fly, not the
                           policy's command (the learner sees only safe actions taken)
    --cost-after N C       `reward.shield_cost` becomes C from episode N + 1 on (the price per
                           overridden UAV-step, once the shielded learning has converged)
    --roles-after N R      `env.shield_roles` becomes R ("leader", "wingmen" or "all") from
                           episode N + 1 on (e.g. the wingmen meet the zones on their own once
                           the shielded swarm has learned the mission)

    python scripts/shield_study.py --shield-off-after 400 train --workers 0 --config configs/shield.toml --seed 1 --run /tmp/cur400-s1
    python scripts/shield_study.py --relabel train --workers 0 --config configs/shield.toml --seed 1 --run /tmp/rl-s1
    python scripts/shield_study.py --roles-after 400 leader train --workers 0 --config configs/shield.toml --seed 1 --run /tmp/ra-s1
    python scripts/shield_study.py --cost-after 400 30 train --workers 0 --config configs/shield.toml --seed 1 --run /tmp/ca-s1
    swarmctl eval --run /tmp/cur400-s1 --shield 0 --wingmen 1..5 --episodes 100 --seed 2026 --no-save

Everything else is `swarmctl train` unchanged (in process only: the patches do not reach Ray
workers), so a run repeats from its seed. The saved config keeps `env.shield_horizon`, so pass
`--shield 0` / `--shield 2` to `swarmctl eval` to pick the regime. On exit the script prints a
JSON line: episodes trained, UAV-steps the shield overrode, the episode the shield went off,
the one the price came in and the one the roles changed.
Used for docs/learning.md, sessions 26 and 28 (none is adopted).
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace

import numpy as np

from swarmctl.actors.rollout import Rollout
from swarmctl.cli import main
from swarmctl.config import SHIELD_ROLES
from swarmctl.env.shield import shield_actions
from swarmctl.training import Trainer

STUDY = {"off_after": None, "relabel": False, "off_at": None, "overrides": 0, "relabelled": 0, "episodes": 0,
         "cost_after": None, "cost": 0.0, "cost_at": None, "roles_after": None, "roles": None, "roles_at": None}
_record, _step, _run = Trainer.record, Rollout.step, Trainer.run


def record(self, rec, extra=None) -> int:
    """Trainer.record, then the shield off once `--shield-off-after` episodes are recorded."""
    n = _record(self, rec, extra)
    if STUDY["cost_after"] is not None and STUDY["cost_at"] is None and self.episodes >= STUDY["cost_after"]:
        self.env.reward_cfg = replace(self.env.reward_cfg, shield_cost=STUDY["cost"])  # read at every step
        STUDY["cost_at"] = self.episodes
    if STUDY["roles_after"] is not None and STUDY["roles_at"] is None and self.episodes >= STUDY["roles_after"]:
        self.env.cfg = replace(self.env.cfg, shield_roles=STUDY["roles"])  # read by the shield at every step
        STUDY["roles_at"] = self.episodes
    if STUDY["off_after"] is not None and STUDY["off_at"] is None and self.episodes >= STUDY["off_after"]:
        STUDY["overrides"] = self.env.shield_overrides
        self.env.cfg = replace(self.env.cfg, shield_horizon=0.0)  # the env reads it at every step
        STUDY["off_at"] = self.episodes
    return n


def step(self, policy, *, explore: bool = False):
    """Rollout.step with the shield applied before the env: the transitions carry the flown
    actions (n, N, 2) in [-1, 1]; the env's own shield then passes them through unchanged."""
    def flown(obs: np.ndarray) -> np.ndarray:
        a = np.asarray(policy(obs), dtype=np.float32)
        if explore and self.noise is not None:  # as Rollout.step: the same draws in the same order
            a = np.clip(a + self.noise(), -1.0, 1.0).astype(np.float32)
        if self.env.cfg.shield_horizon > 0:
            safe = shield_actions(self.env, np.clip(a.astype(np.float64), -1.0, 1.0)).astype(np.float32)
            STUDY["relabelled"] += int((safe != a).any(axis=-1).sum())  # the env's shield will see safe ones only
            a = safe
        return a
    return _step(self, flown, explore=False)


def run(self, *args, **kwargs):
    try:
        return _run(self, *args, **kwargs)
    finally:
        STUDY["episodes"] = self.episodes
        if STUDY["off_at"] is None:
            STUDY["overrides"] = self.env.shield_overrides


def _parse(argv: list[str]) -> list[str]:
    """Take the study's own flags off the front of argv; the rest goes to swarmctl."""
    rest = list(argv)
    while rest and rest[0] in ("--shield-off-after", "--relabel", "--cost-after", "--roles-after"):
        flag = rest.pop(0)
        if flag == "--relabel":
            STUDY["relabel"] = True
            continue
        if flag == "--cost-after":
            try:
                STUDY["cost_after"], STUDY["cost"] = int(rest.pop(0)), float(rest.pop(0))
            except (IndexError, ValueError):
                sys.exit(_fail("--cost-after takes a number of episodes and a price, e.g. --cost-after 400 30"))
            if STUDY["cost_after"] < 1 or not STUDY["cost"] >= 0:
                sys.exit(_fail("--cost-after takes episodes >= 1 and a price >= 0"))
            continue
        if flag == "--roles-after":
            try:
                STUDY["roles_after"], STUDY["roles"] = int(rest.pop(0)), rest.pop(0)
            except (IndexError, ValueError):
                sys.exit(_fail("--roles-after takes a number of episodes and the roles, e.g. --roles-after 400 leader"))
            if STUDY["roles_after"] < 1 or STUDY["roles"] not in SHIELD_ROLES:
                sys.exit(_fail(f"--roles-after takes episodes >= 1 and one of {', '.join(SHIELD_ROLES)}"))
            continue
        if not rest or not rest[0].isdigit() or int(rest[0]) < 1:
            sys.exit(_fail("--shield-off-after takes a number of episodes >= 1"))
        STUDY["off_after"] = int(rest.pop(0))
    if STUDY["off_after"] is None and not STUDY["relabel"] and STUDY["cost_after"] is None and STUDY["roles_after"] is None:
        sys.exit(_fail("give --shield-off-after N, --relabel, --cost-after N C and/or --roles-after N R before the swarmctl command"))
    check_in_process_train(rest)
    return rest


def check_in_process_train(args: list[str]) -> None:
    """Exit 2 with a one-line error unless `args` is a `swarmctl train` in process (the
    study patches do not reach Ray workers). Shared with scripts/shield_teacher.py."""
    if not args or args[0] != "train":
        sys.exit(_fail("the swarmctl command must be train"))
    workers = [args[i + 1] for i, a in enumerate(args[:-1]) if a == "--workers"]
    workers += [a.split("=", 1)[1] for a in args if a.startswith("--workers=")]
    if any(w != "0" for w in workers):  # swarmctl train's default is 0
        sys.exit(_fail("the study patches run in process: pass --workers 0"))


def _fail(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.argv[1:] = _parse(sys.argv[1:])
    Trainer.record, Trainer.run = record, run
    if STUDY["relabel"]:
        Rollout.step = step
    try:
        main()
    finally:
        overrides = int(STUDY["overrides"]) + STUDY["relabelled"]  # UAV-steps flown other than commanded
        print(json.dumps({"episodes": STUDY["episodes"], "shield_overrides": overrides,
                          "shield_off_after": STUDY["off_at"], "relabel": STUDY["relabel"],
                          "cost_after": STUDY["cost_at"], "cost": STUDY["cost"] if STUDY["cost_at"] else None,
                          "roles_after": STUDY["roles_at"], "roles": STUDY["roles"] if STUDY["roles_at"] else None}))
