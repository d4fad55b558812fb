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

from elvis_mjx import replay as buffer
from elvis_mjx.agents.base import Agent
from elvis_mjx.placement import abstract_on
from elvis_mjx.shapes import expect


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """The replay and the schedule of updates on it (the `train` section of a run's config)."""

    replay_capacity: int = 1_000_000  # replay capacity in transitions (all envs together)
    batch_size: int = 16  # sequences per update
    seq_len: int = 64  # sequence length per update
    seed_steps: int = 5_000
    """agent steps (all envs) of uniform random actions before learning; with seed pretraining, up to
    the end of the chunk they end in (and until the replay holds a seq_len window), since the
    pretraining runs between chunks"""
    pretrain_updates: int = -1
    """updates on the seed data before the first policy action, right before the chunk after the seed
    phase (world model only for elvis/dreamerv3; -1 = seed_steps x the run's updates per agent step,
    the reference's seed pretraining; 0 = none)"""
    train_every: int = 1  # loop steps between update phases
    updates_per_train: int = 1  # gradient updates per update phase
    update_placement: str = "auto"
    """where update phases run: scan (inside the chunk's lax.scan, as docs/DESIGN.md, Data flow) | host
    (the chunk's due updates as top-level jitted calls right after it; XLA:CPU runs an update ~3x
    slower inside lax.scan) | auto (host on CPU, scan on GPU/TPU)"""
    warm_windows: bool = True
    """replay stores each step's posterior belief and replayed windows start from it (refreshed by
    every update, as the reference's update_latents_inplace); false: windows start from a zero belief"""

    def __post_init__(self):
        for name in ("batch_size", "seq_len", "train_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.updates_per_train < 0 or self.seed_steps < 0:
            raise ValueError("updates_per_train and seed_steps must be >= 0")
        if self.pretrain_updates < -1:
            raise ValueError(f"pretrain_updates must be >= -1 (-1 = automatic), got {self.pretrain_updates}")
        if self.update_placement not in ("auto", "scan", "host"):
            raise ValueError(f"update_placement must be auto, scan or host, got {self.update_placement!r}")

    def replay_ratio(self, num_envs: int) -> float:
        """Replayed sequence steps per agent env step."""
        return self.updates_per_train * self.batch_size * self.seq_len / (self.train_every * num_envs)

    def updates_per_step(self, num_envs: int) -> float:
        """Gradient updates per agent env step."""
        return self.updates_per_train / (self.train_every * num_envs)

    def pretrain_update_count(self, num_envs: int) -> int:
        """Seed pretraining updates: the explicit count, or seed_steps x updates per agent step."""
        if self.pretrain_updates >= 0 or self.updates_per_train == 0:
            return max(self.pretrain_updates, 0)
        return round(self.seed_steps * self.updates_per_train / (self.train_every * num_envs))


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


def make_updates(cfg: TrainConfig, agent: Agent, replay_like: buffer.Replay, mesh: Mesh) -> Updates:
    """`replay_like`: the run's replay or its shapes (`jax.eval_shape`), to name the metrics; `mesh`:
    the run's (a probe off the mesh would trace the update a second time: ~1.5 s of a warm tiny
    run's 30 on a 2-core CPU)."""

    # One update is its own jitted function (fn static): the names probe below, the in-scan phase
    # and the host update all call it with the same shapes, so it is traced once, not three times
    # (~5 s per trainer on a 2-core CPU for the tiny preset). XLA inlines it where it is called.
    @functools.partial(jax.jit, static_argnums=3)
    def update_once(agent_state, replay, key, fn):
        """With stored latents, the update's posteriors go back into the rows it replayed."""
        k_s, k_u = jax.random.split(key)
        t, env_idx = buffer.sample_index(replay, k_s, agent.batch_size, agent.seq_len)
        batch = buffer.gather(replay, t, env_idx)
        expect("batch.reward", batch.reward, (agent.batch_size, agent.seq_len))  # the agent's own sizes
        agent_state, metrics, posts = fn(agent_state, batch, k_u)
        if agent.latent is not None:
            expect("posteriors.deter", posts.deter, (agent.seq_len, agent.batch_size, agent.latent[0]))
            to_batch = lambda x: jnp.swapaxes(x, 0, 1)  # [T, B, ...] -> [B, T, ...]
            stoch_idx = jnp.argmax(posts.stoch, -1)
            replay = buffer.write_latents(replay, t, env_idx, to_batch(posts.deter), to_batch(stoch_idx))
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
