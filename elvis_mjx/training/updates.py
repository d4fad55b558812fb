"""The agent's updates on replay samples, as the loop runs them (docs/DESIGN.md, Data flow).

One update samples `batch_size` windows of `seq_len` steps from the replay, runs the agent's update
on them and, for an agent that stores beliefs (`Agent.latent`), writes its fresher posteriors back
into the rows it replayed. A phase is `n` of them in a `lax.scan`.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
from jax.sharding import Mesh

from elvis_mjx import replay_buffer
from elvis_mjx.agents.base import Agent
from elvis_mjx.config.sections import TrainConfig
from elvis_mjx.shapes import expect
from elvis_mjx.training.placement import abstract_on


@dataclasses.dataclass(frozen=True)
class Updates:
    """The agent's updates on replay samples. once(state, replay, key, fn=agent.update) -> (state,
    replay, metrics); phase(state, replay, key, n=updates_per_train, fn) runs n of them in a scan
    and returns the last one's metrics; names: the metric names every update returns."""

    once: Callable
    phase: Callable
    names: tuple[str, ...]

    def zeros(self) -> dict[str, jax.Array]:
        return _zeros(self.names)


def _zeros(names) -> dict[str, jax.Array]:
    """The metrics of a phase that runs no update."""
    return {k: jnp.float32(0.0) for k in names}


def make_updates(cfg: TrainConfig, agent: Agent, replay_like: replay_buffer.Replay, mesh: Mesh) -> Updates:
    """`replay_like`: the run's replay or its shapes (`jax.eval_shape`), to name the metrics; `mesh`:
    the run's (a probe off the mesh would trace the update a second time)."""

    # One update is its own jitted function (fn static): the names probe below, the in-scan phase
    # and the host update all call it with the same shapes, so it is traced once, not three times.
    # XLA inlines it where it is called.
    @functools.partial(jax.jit, static_argnums=3)
    def update_once(agent_state, replay, key, fn):
        """With stored latents, the update's posteriors go back into the rows it replayed."""
        k_s, k_u = jax.random.split(key)
        t, env_idx = replay_buffer.sample_index(replay, k_s, agent.batch_size, agent.seq_len)
        batch = replay_buffer.gather(replay, t, env_idx)
        expect("batch.reward", batch.reward, (agent.batch_size, agent.seq_len))  # the agent's own sizes
        agent_state, metrics, posts = fn(agent_state, batch, k_u)
        if agent.latent is not None:
            expect("posteriors.deter", posts.deter, (agent.seq_len, agent.batch_size, agent.latent[0]))
            to_batch = lambda x: jnp.swapaxes(x, 0, 1)  # [T, B, ...] -> [B, T, ...]
            stoch_idx = jnp.argmax(posts.stoch, -1)
            replay = replay_buffer.write_latents(replay, t, env_idx, to_batch(posts.deter), to_batch(stoch_idx))
        return agent_state, replay, metrics

    def once(agent_state, replay, key, fn=None):
        return update_once(agent_state, replay, key, fn or agent.update)

    # The metric names, abstractly (no compute): a phase that runs no update reports zeros for them.
    state_like, key_like = jax.eval_shape(agent.init, jax.random.PRNGKey(0)), jax.eval_shape(jax.random.PRNGKey, 1)
    names = tuple(sorted(jax.eval_shape(once, *abstract_on(mesh, (state_like, replay_like, key_like)))[2]))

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
