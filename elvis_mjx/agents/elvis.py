"""ELVIS: the RSSM learner (learner.py) with ELVIS's three additions, all as the run's config sets
them (the dataclass defaults are ELVIS's):

- GMM-MPPI planning over the world model (`planner.*`, policy.py over planner.py): M modes of
  candidates, scored by the λ-return, the actor's proposals among them; `--planner.enabled false`
  acts with the actor alone;
- a critic ensemble (`ac.critics`), whose mean and spread score imagined states;
- the UCB gate of a time-varying λ_t (`ac.lambda_*`, `ac.ucb_*`; returns.py), one λ-return for
  actor-critic learning and for the planner's scores; `--ac.lambda-mode fixed` is the ablation.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from elvis_mjx.agents.base import Agent
    from elvis_mjx.config import Config

DEFAULTS: dict = {}  # the config's dataclass defaults are ELVIS's (the paper's and the reference code's)


def make(cfg: Config, task) -> Agent:
    from elvis_mjx.agents import learner  # JAX loads here, not when the defaults are read

    return learner.build(cfg, task)
