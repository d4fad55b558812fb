"""What runs around the chunk's program (chunk.make_chunk): the seed pretraining before it, once,
and, with host updates, the update phases that fell due in it after it (docs/DESIGN.md, Data flow).

The seed pretraining runs between chunks, as a program of its own: the seed phase lasts to the end
of the chunk in which `seed_steps` is reached, and the next chunk starts with the pretraining. Inside
the chunk's scan it would be a whole world-model update in a `lax.cond`, compiled into every chunk
program and run once (docs/BENCHMARKS.md, "Compile time").
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from elvis_mjx import replay_buffer
from elvis_mjx.agents.base import Agent
from elvis_mjx.config import Config
from elvis_mjx.training.chunk import TrainCarry
from elvis_mjx.training.updates import Updates


def make_host_loop(per_seed: Callable) -> Callable:
    """host_loop(once_jit, agent_state, replay, key, fold, n) -> (agent_state, replay, [metrics]):
    n top-level calls of a jitted update, with the keys split(fold_in(key, fold), n) (each seed's
    own in a multi-seed run); eager, since n changes from call to call."""

    def host_loop(once_jit, agent_state, replay, key, fold: int, n: int):
        split = lambda k: jax.random.split(jax.random.fold_in(k, fold), max(n, 1))  # noqa: E731
        keys = per_seed(split)(key)  # [n, 2] / [seeds, n, 2]
        metrics = []
        for i in range(n):
            agent_state, replay, m = once_jit(agent_state, replay, keys[..., i, :])
            metrics.append(m)
        return agent_state, replay, metrics

    return host_loop


def make_pretrain(
    cfg: Config, agent: Agent, updates: Updates, host_updates: bool, per_seed: Callable, host_loop: Callable
) -> Callable:
    """pretrain(carry) -> (carry, updates run): the seed pretraining if it is due (the seed phase's
    agent steps taken, not pretrained yet, `seq_len` rows in the replay), else the carry as it is.
    Its `n` updates of `agent.pretrain` take the keys an in-scan phase of them would (from the
    carry's key, folded with 2): top-level calls with host updates, one jitted phase otherwise."""
    n = cfg.pretrain_update_count
    once_jit = jax.jit(per_seed(lambda st, rb, k: updates.once(st, rb, k, agent.pretrain)), donate_argnums=(0, 1))
    phase_jit = jax.jit(
        per_seed(lambda st, rb, k: updates.phase(st, rb, k, n, agent.pretrain)[:2]), donate_argnums=(0, 1)
    )
    replay_size = jax.jit(per_seed(replay_buffer.size))

    def pretrain(carry: TrainCarry) -> tuple[TrainCarry, int]:
        if bool(carry.pretrained) or int(carry.env_steps) < cfg.train.seed_steps:
            return carry, 0
        if int(jnp.min(replay_size(carry.replay))) < agent.seq_len:
            return carry, 0  # the replay holds no whole window yet: random acting goes on
        if host_updates:  # the keys the phase would split its key into
            agent_state, replay, _ = host_loop(once_jit, carry.agent, carry.replay, carry.key, 2, n)
        else:
            key = per_seed(lambda k: jax.random.fold_in(k, 2))(carry.key)
            agent_state, replay = phase_jit(carry.agent, carry.replay, key)
        # The flag keeps its placement on the run's mesh: the chunk's program is traced for that type.
        done = jax.device_put(np.bool_(True), carry.pretrained.sharding)
        return carry.replace(agent=agent_state, replay=replay, pretrained=done), n

    return pretrain


def make_run_chunk(
    cfg: Config, agent: Agent, chunk: Callable, updates: Updates, host_updates: bool, per_seed: Callable
) -> Callable:
    """run_chunk(carry) -> (carry, summary): the seed pretraining if due (make_pretrain), the jitted
    chunk (donating its carry), then, with host updates, the update phases that fell due in it as
    top-level jitted updates. Summary values are floats, or lists of one float per seed in a
    multi-seed run."""
    host_loop = make_host_loop(per_seed)
    pretrain = make_pretrain(cfg, agent, updates, host_updates, per_seed, host_loop)
    chunk_jit = jax.jit(chunk, donate_argnums=0)
    update_jit = jax.jit(per_seed(updates.once), donate_argnums=(0, 1))

    def run_chunk(carry: TrainCarry) -> tuple[TrainCarry, dict]:
        carry, n_pretrained = pretrain(carry)
        carry, out = chunk_jit(carry)
        summary = {**out.metrics, "train/pretrain_updates": np.float32(n_pretrained)}
        if host_updates:
            n = int(out.update_phases) * cfg.train.updates_per_train
            # Keys from the carry's key (already advanced by the chunk): resumes stay exact.
            agent_state, replay, metrics = host_loop(update_jit, carry.agent, carry.replay, carry.key, 1, n)
            carry = carry.replace(agent=agent_state, replay=replay)
            if metrics:
                summary.update({k: jnp.mean(jnp.stack([m[k] for m in metrics]), 0) for k in updates.names})
            summary["train/updates_skipped_total"] = carry.agent.skipped.astype(jnp.float32)
        return carry, {k: jax.device_get(v).tolist() for k, v in summary.items()}

    return run_chunk
