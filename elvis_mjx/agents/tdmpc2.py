"""TD-MPC2 (Hansen et al., 2024) in this pipeline, as a baseline: its own latent model (a conv
encoder of 3 stacked frames into a SimNorm latent, no decoder, no recurrent memory), Q-ensemble and
MPPI over H=3 (tdmpc2_learner.py), set by the `tdmpc2` section of the run's config (TD-MPC2's
published defaults where they apply to 64 x 64 pixels).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from elvis_mjx.agents.base import Agent
    from elvis_mjx.config import Config

DEFAULTS: dict = {}  # its settings are its own section's (`--tdmpc2.*`)


def make(cfg: Config, task) -> Agent:
    from elvis_mjx.agents import tdmpc2_learner  # JAX loads here, not when the defaults are read

    return tdmpc2_learner.build(cfg, task)
