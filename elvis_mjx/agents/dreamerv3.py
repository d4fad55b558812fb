"""DreamerV3 as this pipeline runs it: the RSSM learner ELVIS shares, without ELVIS's additions.

One critic (no ensemble), a fixed λ (no UCB gate), and acting with the actor alone (no planner),
plus DreamerV3's own optimiser, entropy, discount and KL settings: all of it is its config block
(`config.AGENT_PRESETS["dreamerv3"]`), applied before the agent is built.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from elvis_mjx.agents import learner
from elvis_mjx.agents.base import Agent

if TYPE_CHECKING:
    from elvis_mjx.config import Config


def make(cfg: Config, task) -> Agent:
    return learner.build(cfg, task)
