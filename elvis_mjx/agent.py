"""The learner: parameters, optimisers and one jittable update of world model + actor + critics.

    agent = make_agent(wm_cfg, ac_cfg, opt_cfg)
    state = agent.init(key)
    state, metrics, posts = agent.update(state, batch, key)     # batch: see rssm.world_model_loss
    state, metrics, posts = agent.pretrain(state, batch, key)   # the world model alone

A non-finite loss or gradient skips the whole update (parameters and optimiser states are kept)
and is counted in `state.skipped`, so a NaN never reaches a checkpoint.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import optax
from flax import struct

from elvis_mjx import actor_critic as AC
from elvis_mjx import returns as R
from elvis_mjx.rssm import Belief, WorldModelConfig, features, init_world_model, world_model_loss


@dataclasses.dataclass(frozen=True)
class OptimConfig:
    wm_lr: float = 1e-4
    actor_lr: float = 3e-5
    critic_lr: float = 3e-5
    wm_clip: float = 10.0  # global-norm gradient clipping (reference grad_clip_norm, each part its own)
    ac_clip: float = 10.0
    eps: float = 1e-8
    actor_eps: float = 1e-5  # the reference's actor Adam epsilon


@struct.dataclass
class AgentState:
    """params: {"wm", "actor", "critic", "slow_critic"}; opt: per-part optax states."""

    params: dict
    opt: dict
    norms: AC.ACNorms
    updates: jax.Array  # int32 [] successful updates
    skipped: jax.Array  # int32 [] updates skipped for a non-finite loss


@dataclasses.dataclass(frozen=True)
class Agent:
    nets: AC.Nets
    optims: dict
    init: Callable  # key -> AgentState
    update: Callable  # (state, batch, key) -> (state, metrics, posteriors Belief [T, B])
    pretrain: Callable  # the same for the world model alone (seed pretraining)


def _tree_finite(tree) -> jax.Array:
    leaves = jax.tree.leaves(tree)
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))


def guarded_step(state: AgentState, grads, loss, params, opt, norms) -> tuple[AgentState, jax.Array]:
    """The next AgentState from an update's new params/opt/norms, or `state` unchanged (counted in
    `skipped`) if `grads` or `loss` holds a non-finite number. Returns (state, finite bool [])."""
    finite = _tree_finite(grads) & jnp.isfinite(loss)
    pick = lambda new, old: jax.tree.map(lambda a, b: jnp.where(finite, a, b), new, old)
    new_state = AgentState(
        params=pick(params, state.params),
        opt=pick(opt, state.opt),
        norms=pick(norms, state.norms),
        updates=state.updates + finite.astype(jnp.int32),
        skipped=state.skipped + (~finite).astype(jnp.int32),
    )
    return new_state, finite


def make_agent(wm_cfg: WorldModelConfig, ac_cfg: AC.ActorCriticConfig, opt_cfg: OptimConfig) -> Agent:
    nets = AC.make_nets(wm_cfg, ac_cfg)
    optims = {
        "wm": optax.chain(optax.clip_by_global_norm(opt_cfg.wm_clip), optax.adam(opt_cfg.wm_lr, eps=opt_cfg.eps)),
        "actor": optax.chain(
            optax.clip_by_global_norm(opt_cfg.ac_clip),
            optax.adam(opt_cfg.actor_lr, eps=opt_cfg.actor_eps),
        ),
        "critic": optax.chain(
            optax.clip_by_global_norm(opt_cfg.ac_clip),
            optax.adam(opt_cfg.critic_lr, eps=opt_cfg.eps),
        ),
    }

    def init(key) -> AgentState:
        k_wm, k_a, k_c = jax.random.split(key, 3)
        _, wm_params = init_world_model(wm_cfg, k_wm)
        feat = jnp.zeros((1, wm_cfg.feat_size))
        actor_params = nets.actor.init(k_a, feat)
        critic_params = nets.critics.init(k_c, feat)
        params = {
            "wm": wm_params,
            "actor": actor_params,
            "critic": critic_params,
            "slow_critic": jax.tree.map(jnp.copy, critic_params),  # own buffers (donation)
        }
        opt = {k: optims[k].init(params[k]) for k in optims}
        return AgentState(params, opt, AC.ACNorms.create(), jnp.int32(0), jnp.int32(0))

    def step(state: AgentState, batch: dict, key, train_ac: bool):
        k_wm, k_ac, k_c = jax.random.split(key, 3)
        params = state.params

        (wm_loss, (wm_metrics, posts)), wm_grads = jax.value_and_grad(
            lambda p: world_model_loss(nets.wm, p, batch, k_wm), has_aux=True
        )(params["wm"])
        # Imagination starts from every posterior state of the batch (flattened to N = T * B).
        start = jax.tree.map(lambda x: jax.lax.stop_gradient(x.reshape((-1,) + x.shape[2:])), posts)
        start = Belief(start.deter, start.stoch, start.logits)
        # The λ gate's running scales follow the critics on these real states (reference order:
        # before the imagined returns that they normalise).
        lam = R.update_lambda_scales(
            state.norms.lam,
            AC.critic_values(nets, params["critic"], features(start)),
            ac_cfg.ucb_beta,
            ac_cfg.norm_rate,
        )
        norms = state.norms.replace(lam=lam)
        grads = {"wm": wm_grads}
        loss = wm_loss
        metrics = dict(wm_metrics)
        if train_ac:
            (a_loss, aux), a_grads = jax.value_and_grad(
                lambda ap: AC.actor_loss(nets, ap, params, start, norms, k_ac), has_aux=True
            )(params["actor"])
            (c_loss, c_metrics), c_grads = jax.value_and_grad(
                lambda cp: AC.critic_loss(
                    nets, cp, params["slow_critic"], aux["feats"], aux["ret"], aux["weight"], k_c
                ),
                has_aux=True,
            )(params["critic"])
            grads.update(actor=a_grads, critic=c_grads)
            loss = loss + a_loss + c_loss
            norms = norms.replace(ret=aux["ret_scale"])
            metrics.update(aux["metrics"], **c_metrics)
        new_params, new_opt = dict(params), dict(state.opt)
        for k in grads:
            upd, new_opt[k] = optims[k].update(grads[k], state.opt[k], params[k])
            new_params[k] = optax.apply_updates(params[k], upd)
        if train_ac:
            rate = ac_cfg.slow_critic_rate
            new_params["slow_critic"] = jax.tree.map(
                lambda s, c: (1 - rate) * s + rate * c, params["slow_critic"], new_params["critic"]
            )
        new_state, finite = guarded_step(state, grads, loss, new_params, new_opt, norms)
        metrics["train/update_skipped"] = (~finite).astype(jnp.float32)
        metrics["train/grad_norm_wm"] = optax.tree.norm(wm_grads)
        metrics["train/lambda_scale"] = jnp.where(lam.ucb_on, lam.ucb.value, lam.spread.value)
        return new_state, metrics, jax.lax.stop_gradient(posts)

    def update(state: AgentState, batch: dict, key):
        """World model, actor and critics: (state, metrics, posteriors Belief [T, B])."""
        return step(state, batch, key, True)

    def pretrain(state: AgentState, batch: dict, key):
        """The world model alone (the reference's seed pretraining): (state, metrics, posteriors)."""
        return step(state, batch, key, False)

    return Agent(nets, optims, init, update, pretrain)
