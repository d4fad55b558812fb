"""The agents, one module each, all built from the run's config and task into the contract
`agents.base.Agent`. Adding an agent: a module with `make(cfg, task)` and one line here."""

from __future__ import annotations

from elvis_mjx.agents import dreamerv3, elvis, tdmpc2
from elvis_mjx.agents.base import Agent, AgentState

REGISTRY = {"elvis": elvis.make, "dreamerv3": dreamerv3.make, "tdmpc2": tdmpc2.make}


def make(cfg, task) -> Agent:
    """The agent `cfg.agent` for `task`."""
    if cfg.agent not in REGISTRY:
        raise ValueError(f"unknown agent {cfg.agent!r}; valid: {', '.join(REGISTRY)}")
    return REGISTRY[cfg.agent](cfg, task)


__all__ = ["REGISTRY", "Agent", "AgentState", "make"]
