"""The agents, one module each: what makes the agent (its docstring), its own settings (DEFAULTS,
applied over the presets by elvis_mjx.presets) and `make(cfg, task)`, which builds it into the
contract `agents.base.Agent`. Reading the defaults loads no JAX. Adding an agent: a module with
DEFAULTS and `make`, and one line here."""

from __future__ import annotations

from typing import TYPE_CHECKING

from elvis_mjx.agents import dreamerv3, elvis, swept, tdmpc2

if TYPE_CHECKING:
    from elvis_mjx.agents.base import Agent

REGISTRY = {"elvis": elvis, "dreamerv3": dreamerv3, "tdmpc2": tdmpc2}


def _module(name: str):
    if name not in REGISTRY:
        raise ValueError(f"unknown agent {name!r}; valid: {', '.join(REGISTRY)}")
    return REGISTRY[name]


def defaults(name: str) -> dict:
    """The settings agent `name` brings with it, by dotted path."""
    return dict(_module(name).DEFAULTS)


def make(cfg, task) -> Agent:
    """The agent `cfg.agent` for `task` (with --sweep, each run's at its own point: agents.swept)."""
    build = _module(cfg.agent).make
    return swept.make(cfg, task, build) if cfg.sweep else build(cfg, task)


__all__ = ["REGISTRY", "defaults", "make"]
