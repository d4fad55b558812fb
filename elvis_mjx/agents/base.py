"""The agent contract the training loop knows, and what every agent shares.

An agent is built from the run's config and task (`make(cfg, task) -> Agent`, one module per agent
in this package, registered in `agents/__init__.py`). The loop sees only this contract: it never
reads an agent's networks or configs (docs/DESIGN.md, Contracts).

    state = agent.init(key)                                         # AgentState
    state, metrics, posts = agent.update(state, batch, key)         # batch: replay.Batch [B, T]
    a_state = agent.init_act_state(num_envs)                        # has prev_action [N, A]
    action, a_state, info = agent.act(state, a_state, obs, first, key, explore)

A non-finite loss or gradient skips the whole update (`guarded_step`): parameters and optimiser
states are kept and the skip is counted, so a NaN never reaches a checkpoint.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class AgentState:
    """A learner's whole state. params / opt: per-part pytrees (each agent names its parts);
    norms: the agent's running scales (ELVIS: actor_critic.ACNorms, TD-MPC2: returns.NormState)."""

    params: dict
    opt: dict
    norms: Any
    updates: jax.Array  # int32 [] successful updates
    skipped: jax.Array  # int32 [] updates skipped for a non-finite loss


@dataclasses.dataclass(frozen=True)
class Agent:
    """What the loop calls. Shapes: N envs, A action size, H horizon, obs uint8 [N, 64, 64, 3].

    init(key) -> AgentState
    update(state, batch, key) -> (state, metrics {name: f32 []}, posteriors Belief [T, B] or None)
    pretrain(state, batch, key) -> the same, for the seed-data pretraining
    init_act_state(n) -> per-env acting state pytree [n, ...] with `prev_action` [n, A]
    act(state, act_state, obs, first [N], key, explore: bool) -> (action [N, A], act_state,
        info: the planner's PlanResult fields per env when `plans`, else {}); `explore` while training
        (sampling and exploration noise as the agent's config sets them), not in evaluation
    recon(state, act_state) -> uint8 [64, 64, 3]: env 0's reconstruction (zeros without a decoder)
    imagine(state, act_state, actions [H, A], key) -> uint8 [H, 64, 64, 3] of env 0, or None
    note_eval(state, mean_return) -> state: what an agent learns from an evaluation's mean return
    """

    init: Callable
    update: Callable
    pretrain: Callable
    init_act_state: Callable
    act: Callable
    recon: Callable
    imagine: Callable
    note_eval: Callable
    batch_size: int  # sequences per update
    seq_len: int  # steps per sequence
    latent: tuple[int, int] | None  # (deter, stoch) of the belief each replay row stores, or None
    plans: bool  # act's info holds planner outputs (written to rollout files)
    parts: Any = None  # the agent's own modules and configs, for benchmarks and probes only


def tree_finite(tree) -> jax.Array:
    """bool []: every leaf of `tree` is finite."""
    leaves = jax.tree.leaves(tree)
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))


def guarded_step(state: AgentState, grads, loss, params, opt, norms) -> tuple[AgentState, jax.Array]:
    """The next AgentState from an update's new params/opt/norms, or `state` unchanged (counted in
    `skipped`) if `grads` or `loss` holds a non-finite number. Returns (state, finite bool [])."""
    finite = tree_finite(grads) & jnp.isfinite(loss)
    pick = lambda new, old: jax.tree.map(lambda a, b: jnp.where(finite, a, b), new, old)
    new_state = AgentState(
        params=pick(params, state.params),
        opt=pick(opt, state.opt),
        norms=pick(norms, state.norms),
        updates=state.updates + finite.astype(jnp.int32),
        skipped=state.skipped + (~finite).astype(jnp.int32),
    )
    return new_state, finite


def to_uint8(img):
    """A decoder's image (centred at 0, [-0.5, 0.5]) -> uint8."""
    return jnp.clip((img + 0.5) * 255.0, 0, 255).astype(jnp.uint8)
