"""The agent's updates on replay samples, as the loop runs them (docs/DESIGN.md, Data flow).

One update samples `batch_size` windows of `seq_len` steps from the replay, runs the agent's update
on them and, for an agent that stores beliefs (`Agent.latent`), writes its fresher posteriors back
into the rows it replayed. A phase is `n` of them in a `lax.scan`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp

from elvis_mjx import replay as RB
from elvis_mjx.agents.base import Agent
from elvis_mjx.config import Config


@dataclasses.dataclass(frozen=True)
class Updates:
    """The agent's updates on replay samples. once(state, replay, key, fn=agent.update) -> (state,
    replay, metrics); phase(state, replay, key, n=updates_per_train, fn) runs n of them in a scan
    and returns the last one's metrics; names: the metric names every update returns."""

    once: Callable
    phase: Callable
    names: tuple[str, ...]

    def zeros(self) -> dict:
        return _zeros(self.names)


def _zeros(names) -> dict:
    """The metrics of a phase that runs no update."""
    return {k: jnp.float32(0.0) for k in names}


def make_updates(cfg: Config, agent: Agent, replay_like: RB.Replay) -> Updates:
    """`replay_like`: any replay (or its shapes) holding at least one window, to name the metrics."""

    def once(agent_state, replay, key, fn=None):
        """With stored latents, the update's posteriors go back into the rows it replayed."""
        k_s, k_u = jax.random.split(key)
        t, env_idx = RB.sample_index(replay, k_s, agent.batch_size, agent.seq_len)
        agent_state, metrics, posts = (fn or agent.update)(agent_state, RB.gather(replay, t, env_idx), k_u)
        if agent.latent is not None:
            to_batch = lambda x: jnp.swapaxes(x, 0, 1)  # [T, B, ...] -> [B, T, ...]
            stoch_idx = jnp.argmax(posts.stoch, -1)
            replay = RB.write_latents(replay, t, env_idx, to_batch(posts.deter), to_batch(stoch_idx))
        return agent_state, replay, metrics

    # The metric names, abstractly (no compute): a phase that runs no update reports zeros for them.
    probe = lambda rb: once(agent.init(jax.random.PRNGKey(0)), rb, jax.random.PRNGKey(1))[2]
    names = tuple(sorted(jax.eval_shape(probe, replay_like)))

    def phase(agent_state, replay, key, n=None, fn=None):
        n = cfg.updates_per_train if n is None else n
        if n == 0:  # traced (lax.cond traces both branches) but never run
            return agent_state, replay, _zeros(names)

        def one(carry, k):
            st, rb, m = once(*carry, k, fn)
            return (st, rb), m

        (agent_state, replay), metrics = jax.lax.scan(one, (agent_state, replay), jax.random.split(key, n))
        return agent_state, replay, jax.tree.map(lambda x: x[-1], metrics)

    return Updates(once, phase, names)
