"""Samples-per-insert rate limiting between rollout workers and the learner (after Reverb).

The learner owes `updates_per_insert` updates for every transition inserted into the
replay once it holds `min_size`; `owed` counts them. Inserts may run ahead of the updates by
at most `tolerance` owed updates (counting the transitions already requested from workers),
so the data-to-update ratio of Algorithm 1 holds whatever the number of workers: adding
workers changes throughput, not the algorithm.

    limiter = RateLimiter(updates_per_insert=1.0, min_size=128, tolerance=100.0)
    limiter.inserted(n, replay_size)      # after adding n transitions
    while limiter.can_update(): learner.update(...); limiter.updated()
    limiter.can_request(pending)          # may a worker be asked for `pending` more transitions?
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RateStats:
    """What the limiter has seen: transitions inserted, updates done and owed, blocked requests."""

    inserted: int
    updates: int
    owed: float
    blocked_requests: int


class RateLimiter:
    """Keyword-only: updates_per_insert (> 0, the update-to-data ratio), min_size (replay
    transitions before updates start), tolerance (owed updates that inserts may run ahead)."""

    def __init__(self, *, updates_per_insert: float, min_size: int, tolerance: float, owed: float = 0.0):
        if updates_per_insert <= 0 or tolerance <= 0 or min_size < 0:
            raise ValueError("updates_per_insert and tolerance must be > 0, min_size >= 0")
        self.ratio, self.min_size, self.tolerance = updates_per_insert, min_size, tolerance
        self.owed = owed  # updates due and not yet done (carried across a resume)
        self.learning = False
        self.n_inserted = self.n_updates = self.n_blocked = 0

    def inserted(self, n: int, replay_size: int) -> None:
        """Account for `n` transitions just inserted into a replay now holding `replay_size`."""
        self.n_inserted += n
        if replay_size >= self.min_size:
            self.learning = True
            self.owed += self.ratio * n

    def can_update(self) -> bool:
        """True while an update is due (one whole owed update)."""
        return self.learning and self.owed >= 1.0

    def updated(self) -> None:
        """Account for one update done."""
        self.owed -= 1.0
        self.n_updates += 1

    def can_request(self, pending: int) -> bool:
        """May a worker be asked for more data, with `pending` transitions already requested and
        not yet inserted (the new request's included)? Before learning starts, always."""
        ok = not self.learning or self.owed + self.ratio * pending <= self.tolerance
        self.n_blocked += not ok
        return ok

    def stats(self) -> RateStats:
        """A snapshot of the counters."""
        return RateStats(self.n_inserted, self.n_updates, self.owed, self.n_blocked)
