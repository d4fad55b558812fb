"""When the training driver does what it does between chunks (train.py): cadences in agent steps
and in wall-clock seconds, each one small object instead of counters kept by hand.

    evals = Every.after(cfg.eval_every, step)     # due at the next multiple of eval_every past step
    if evals.due(step): ...                       # True once per crossing; False always when every = 0
    limit = Deadline(cfg.time_limit, time.time())
    if limit.due(): ...                           # True once time_limit seconds have passed (0 = never)
"""

from __future__ import annotations

import dataclasses
import time


@dataclasses.dataclass
class Every:
    """Due each time the agent-step counter reaches `next`, which then moves on by `every`; a chunk
    that jumps several multiples makes it due once. every = 0: never due."""

    every: int
    next: int

    @classmethod
    def after(cls, every: int, step: int) -> Every:
        """The cadence whose first due step is the first multiple of `every` after `step`."""
        return cls(every, (step // every + 1) * every if every else 0)

    def due(self, step: int) -> bool:
        if not self.every or step < self.next:
            return False
        self.next += self.every
        return True


@dataclasses.dataclass(frozen=True)
class Deadline:
    """Due once `seconds` have passed since `start` (time.time()); seconds = 0: never due."""

    seconds: float
    start: float

    def due(self, now: float | None = None) -> bool:
        return bool(self.seconds) and (time.time() if now is None else now) - self.start >= self.seconds
