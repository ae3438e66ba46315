"""The averaged actor's rate, read off one training run: `swarmctl train` with extra Polyak
averages of the actor kept beside the run's own (`sac.policy_avg_tau`), each written at every
checkpoint as a policy-only snapshot, so one run gives the evaluated policy at several rates.

    python scripts/avg_rate_study.py train --workers 0 --seed 1 --run /tmp/avg/s1
    swarmctl eval --run /tmp/avg/s1 --checkpoint ep99002 --seed 9001 --no-save --json

The averages only change which policy is evaluated, never training: the run itself is the
same, episode for episode, as `swarmctl train` with the same arguments. Snapshot names (the
`--checkpoint` of `swarmctl eval`): ep99002 (tau 2e-4), ep99005 (5e-4), ep99020 (2e-3),
ep99050 (5e-3), and, written as the learner holds them, ep99010 (the run's own average,
`sac.policy_avg_tau`, 1e-3 by default: the weights of `latest`) and ep99999 (the live actor). Used for docs/learning.md, session 20; works for the SAC variants (not MADDPG).
"""

from __future__ import annotations

import copy

import torch

from swarmctl.cli import main
from swarmctl.learner.sac import SacLearner
from swarmctl.training import Trainer

TAUS = {2e-4: "ep99002", 5e-4: "ep99005", 2e-3: "ep99020", 5e-3: "ep99050"}  # kept beside the run's own
OWN, LIVE = "ep99010", "ep99999"  # the run's average (sac.policy_avg_tau) and the live actor, written as they are

_init, _update, _checkpoint = SacLearner.__init__, SacLearner.update, Trainer.checkpoint_now


def init(self, *args, **kwargs) -> None:
    _init(self, *args, **kwargs)
    self.study_avgs = {tau: copy.deepcopy(self.actor).requires_grad_(False) for tau in TAUS}


@torch.no_grad()
def update(self, batch):
    stats = _update(self, batch)
    live = list(self.actor.parameters())
    for tau, avg in self.study_avgs.items():  # theta_bar <- (1 - tau) theta_bar + tau theta, after the step
        torch._foreach_lerp_(list(avg.parameters()), live, tau)
    return stats


def checkpoint_now(self) -> None:
    _checkpoint(self)
    from swarmctl.learner.nets import export_weights
    from swarmctl.store.reference import save_policy_only

    counters = {"episodes": self.episodes, "env_steps": self.env_steps, "updates": self.updates}
    learner, folder = self.learner, self.run_dir / "checkpoints" / "snapshots"
    states = {name: (tau, export_weights(learner.study_avgs[tau])) for tau, name in TAUS.items()}
    states[OWN] = (self.cfg.sac.policy_avg_tau, learner.policy_state(averaged=True))
    states[LIVE] = (1.0, learner.policy_state())
    for name, (tau, state) in states.items():
        save_policy_only(folder / f"{name}.pt", self.meta | {"study_avg_tau": tau}, counters, state)


SacLearner.__init__, SacLearner.update, Trainer.checkpoint_now = init, update, checkpoint_now

if __name__ == "__main__":
    main()
