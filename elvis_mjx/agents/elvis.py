"""ELVIS: the RSSM learner with the critic ensemble whose UCB gates λ_t, acting by GMM-MPPI over
the world model (or by the actor alone with `--planner none`), all as the run's config sets it."""

from __future__ import annotations

from typing import TYPE_CHECKING

from elvis_mjx.agents import learner
from elvis_mjx.agents.base import Agent

if TYPE_CHECKING:
    from elvis_mjx.config import Config


def make(cfg: Config, task) -> Agent:
    return learner.build(cfg, task)
