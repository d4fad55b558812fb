"""DreamerV3 as this pipeline runs it: the RSSM learner ELVIS shares, without ELVIS's additions.

One critic (no ensemble), a fixed λ (no UCB gate), and acting with the actor alone (no planner).
DreamerV3's own optimiser, entropy, discount and KL settings are its config block
(`config.AGENT_PRESETS["dreamerv3"]`), applied before the agent is built.
"""

from __future__ import annotations

from elvis_mjx.agents import learner
from elvis_mjx.agents.base import Agent
from elvis_mjx.config import Config


def make(cfg: Config, task) -> Agent:
    return learner.build(cfg, task, ac_changes=dict(critics=1, lambda_mode="fixed"), use_planner=False)
