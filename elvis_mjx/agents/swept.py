"""A sweep's agent (train.py --sweep): every run of the program is the agent at its own point of
the sweep. The swept settings ride in the agent's state (`AgentState.settings`, {dotted path: f32
[]}, [runs] in the carry), and each call builds the agent from the config at those values, which are
tracers inside jit: one program runs every point, vmapped as seeds are, and each run computes what
its lone run at that point computes (tests/test_sweep.py)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # this package's modules load no JAX until an agent is made
    from elvis_mjx.agents.base import Agent, AgentState


def make(cfg, task, build: Callable) -> Agent:
    """The agent of `cfg`'s sweep from `build(cfg, task)`, the agent's own maker. Its init is the
    first point's (no swept setting enters an initial state); the loop gives each run its own
    (Config.run_values)."""
    import jax.numpy as jnp

    cfg = cfg.set({"wm.conv": cfg.conv_form})  # the program's form: each point alone would be a lone run
    first = cfg.points()[0]
    base = build(cfg.point(first), task)

    def at(st: AgentState) -> Agent:
        return agent_at(cfg, st.settings, task, build)

    return dataclasses.replace(
        base,
        init=lambda key: base.init(key).replace(settings={p: jnp.float32(v) for p, v in first.items()}),
        update=lambda st, batch, key: at(st).update(st, batch, key),
        pretrain=lambda st, batch, key: at(st).pretrain(st, batch, key),
        act=lambda st, *args: at(st).act(st, *args),
        report=lambda st, *args: at(st).report(st, *args),
        note_eval=lambda st, mean_return: at(st).note_eval(st, mean_return),
    )


def agent_at(cfg, values: dict, task, build: Callable) -> Agent:
    """The agent at `values` ({dotted path: number, or tracer inside jit}), its configs made
    unchecked: each value was checked as a number when the sweep was read."""
    from elvis_mjx.config.sections import unchecked

    with unchecked():
        return build(cfg.point(values), task)
