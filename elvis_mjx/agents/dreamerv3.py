"""DreamerV3 as this pipeline runs it: the RSSM learner ELVIS shares (learner.py), without ELVIS's
additions: one critic (no ensemble), a fixed λ (no UCB gate), acting with the actor alone (no
planner). Its own choices, from danijar/dreamerv3's configs.yaml: REINFORCE with entropy 3e-4 on
returns scaled by max(1, P95 - P5), no per-step ρ^t weights, a slow critic at rate 0.02, discount
1 - 1/333, the critic's extra loss on replayed states (repval 0.3, its gradient training the world
model too), rewards and values two-hot in raw space (symexp_twohot), RMSNorm in every layer, KL
scales dyn 1.0 / rep 0.1 (the dataclass defaults), and LaProp with adaptive gradient clipping 0.3,
lr 4e-5, eps 1e-20 and 1,000 warm-up updates for every part.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from elvis_mjx.agents.base import Agent
    from elvis_mjx.config import Config

# Applied over the presets, under the flags a user gives.
DEFAULTS: dict = {
    "ac.critics": 1,
    "ac.lambda_mode": "fixed",
    "planner.enabled": False,
    "ac.entropy": 3e-4,
    "ac.rho": 1.0,
    "ac.slow_critic_rate": 0.02,
    "ac.discount": 0.997,
    "ac.repval": 0.3,
    "ac.repval_grad": True,
    "wm.two_hot": "raw",
    "wm.norm": "rms",
    "ac.norm": "rms",
    **{
        f"{part}.{k}": v
        for part in ("wm", "ac")
        for k, v in {"optimizer": "laprop", "lr": 4e-5, "eps": 1e-20, "clip": 0.3, "warmup": 1000}.items()
    },
    "ac.actor_eps": 1e-20,
}


def make(cfg: Config, task) -> Agent:
    from elvis_mjx.agents import learner  # JAX loads here, not when the defaults are read

    return learner.build(cfg, task)
