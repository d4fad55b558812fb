"""The agent contract the training loop knows, and what every agent shares.

An agent is built from the run's config and task (`make(cfg, task) -> Agent`, one module per agent
in this package, registered in `agents/__init__.py`). The loop sees only this contract: it never
reads an agent's networks or configs (docs/DESIGN.md, Contracts).

    state = agent.init(key)                                         # AgentState
    state, metrics, posts = agent.update(state, batch, key)         # batch: replay.Step [B, T]
    a_state = agent.init_act_state(num_envs)                        # has prev_action [N, A]
    action, a_state, info = agent.act(state, a_state, obs, first, key, explore)

A non-finite loss or gradient skips the whole update (`guarded_step`): parameters and optimiser
states are kept and the skip is counted, so a NaN never reaches a checkpoint.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Generic, Protocol, TypeVar

import jax
import jax.numpy as jnp
from flax import struct

if TYPE_CHECKING:  # types only: the contract's batch and beliefs
    from elvis_mjx.model.rssm import Belief
    from elvis_mjx.replay_buffer import Step


NormsT = TypeVar("NormsT")


class AgentState(struct.PyTreeNode, Generic[NormsT]):
    """A learner's whole state. params / opt: {part: pytree} (each agent names its parts: ELVIS "wm",
    "actor", "critic", "slow_critic"; TD-MPC2 "model", "policy", "target_q"); norms: the agent's
    running scales, its type the parameter (AgentState[actor_critic.ACNorms] for the RSSM learner,
    AgentState[returns.NormState] for TD-MPC2)."""

    params: dict[str, Any]
    opt: dict[str, Any]
    norms: NormsT
    updates: jax.Array  # int32 [] successful updates
    skipped: jax.Array  # int32 [] updates skipped for a non-finite loss
    # {dotted path: f32 []}: the settings a sweep varies, this run's (elvis_mjx.agents.swept); empty otherwise
    settings: dict[str, jax.Array] = struct.field(default_factory=dict)


Metrics = dict[str, jax.Array]  # {name: f32 []}: what an update reports for the log (docs/METRICS.md)
Images = dict[str, jax.Array]  # {name: uint8 image [S, S, 3] or frames [T, S, S, 3]}: what `report` shows


class ActingState(Protocol):
    """An agent's per-env acting state [N, ...] (a flax struct): what the loop reads of it."""

    prev_action: jax.Array  # f32 [N, A] the action that led to the current observation

    def replace(self, **changes: Any) -> ActingState: ...


class InitFn(Protocol):
    def __call__(self, key: jax.Array, /) -> AgentState:
        """Fresh parameters, optimiser states and norms from a PRNG key [2]."""
        ...


class UpdateFn(Protocol):
    def __call__(self, state: AgentState, batch: Step, key: jax.Array, /) -> tuple[AgentState, Metrics, Belief | None]:
        """One update on a replay batch [B, T] (B = batch_size, T = seq_len): the new state, its
        metrics, and the posteriors Belief [T, B] to store in the replay when `latent`, else None."""
        ...


class InitActStateFn(Protocol):
    def __call__(self, num_envs: int, /) -> ActingState:
        """The acting state of `num_envs` envs before their first step."""
        ...


class ActFn(Protocol):
    def __call__(
        self, state: AgentState, act_state: Any, obs: jax.Array, first: jax.Array, key: jax.Array, explore: bool, /
    ) -> tuple[jax.Array, ActingState, dict[str, jax.Array]]:
        """Actions f32 [N, A] in [-1, 1] for obs uint8 [N, S, S, 3] (first bool [N]: a new episode
        starts), the next acting state, and info: the planner's PlanResult fields per env [N, ...]
        when `plans`, else {}. `explore` while training (sampling and exploration noise as the
        agent's config sets them), not in evaluation."""
        ...


class ReportFn(Protocol):
    def __call__(self, state: AgentState, act_state: Any, info: dict[str, jax.Array], key: jax.Array, /) -> Images:
        """What the agent can show of env 0 after an act (act_state and info: that act's): ELVIS and
        DreamerV3 "recon" (the decoder's image of the belief, uint8 [S, S, 3]) and, when planning,
        "imagined" (the decoded imagination along the chosen mode, [H, S, S, 3]); {} for an agent
        without a decoder (TD-MPC2). Rollout files, videos and the viewer show what is there."""
        ...


class NoteEvalFn(Protocol):
    def __call__(self, state: AgentState, mean_return: jax.Array, /) -> AgentState:
        """What an agent learns from an evaluation's mean return f32 []."""
        ...


@dataclasses.dataclass(frozen=True)
class Agent:
    """What the loop calls (each function's Protocol above says its arguments and shapes): N envs,
    A action size, S the image size of the run's task."""

    init: InitFn
    update: UpdateFn
    pretrain: UpdateFn  # the seed-data pretraining update (ELVIS, DreamerV3: the world model alone)
    init_act_state: InitActStateFn
    act: ActFn
    report: ReportFn
    note_eval: NoteEvalFn
    batch_size: int  # sequences per update
    seq_len: int  # steps per sequence
    latent: tuple[int, int] | None  # (deter, stoch) of the belief each replay row stores, or None
    plans: bool  # act's info holds planner outputs (written to rollout files)
    parts: Any = None  # the agent's own modules and configs, for benchmarks and probes only


def tree_finite(tree) -> jax.Array:
    """bool []: every leaf of `tree` is finite."""
    leaves = jax.tree.leaves(tree)
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))


def nonfinite_parts(grads: dict, losses: dict, parts: tuple[str, ...]) -> Metrics:
    """train/nonfinite_PART f32 [] for each of `parts`: 1 where that part's loss or gradient holds a
    non-finite number (any one skips the whole update, `guarded_step`), 0 for a part that did not
    train in this update (absent from `grads`)."""
    out = {}
    for part in parts:
        bad = ~(tree_finite(grads[part]) & jnp.isfinite(losses[part])) if part in grads else jnp.bool_(False)
        out[f"train/nonfinite_{part}"] = bad.astype(jnp.float32)
    return out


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
        settings=state.settings,
    )
    return new_state, finite


def to_uint8(img):
    """A decoder's image (centred at 0, [-0.5, 0.5]) -> uint8."""
    return jnp.clip((img + 0.5) * 255.0, 0, 255).astype(jnp.uint8)
