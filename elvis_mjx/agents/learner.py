"""The RSSM learner shared by ELVIS and DreamerV3, and the agent it makes with its acting.

World model, actor and critics (one or an ensemble, λ fixed or UCB-gated) learn together in one
jittable update; acting is `policy` (posterior update, then GMM-MPPI or the actor alone).
`build(cfg, task)` makes the loop's Agent from the run's config; `agents.elvis` and
`agents.dreamerv3` are the two settings of it.

    learner = make_learner(wm_cfg, ac_cfg)
    state = learner.init(key)
    state, metrics, posts = learner.update(state, batch, key)    # batch: replay.Step [B, T]
    state, metrics, posts = learner.pretrain(state, batch, key)  # the world model alone
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from elvis_mjx.agents import policy
from elvis_mjx.agents.base import Agent, AgentState, guarded_step, nonfinite_parts, to_uint8
from elvis_mjx.model import actor_critic, planner, returns
from elvis_mjx.model.optim import make_optimizer
from elvis_mjx.model.rssm import (
    Belief,
    WorldModel,
    WorldModelConfig,
    features,
    imagine_actions,
    init_world_model,
    world_model_loss,
)
from elvis_mjx.replay_buffer import Step

if TYPE_CHECKING:  # the run's config nests this package's configs
    from elvis_mjx.config import Config


@dataclasses.dataclass(frozen=True)
class Learner:
    nets: actor_critic.Nets
    optims: dict[str, optax.GradientTransformation]
    init: Callable  # key -> AgentState
    update: Callable  # (state, batch, key) -> (state, metrics, posteriors Belief [T, B])
    pretrain: Callable  # the same for the world model alone (seed pretraining)


class Grads(struct.PyTreeNode):
    """One update's losses and gradients by part ("wm", and "actor", "critic" when the actor-critic
    trains), its metrics, the norms it moved, and the batch's posteriors Belief [T, B]."""

    loss: dict[str, jax.Array]
    grads: dict[str, Any]
    metrics: dict[str, jax.Array]
    norms: actor_critic.ACNorms
    posts: Belief


def make_optims(
    wm_cfg: WorldModelConfig, ac_cfg: actor_critic.ActorCriticConfig
) -> dict[str, optax.GradientTransformation]:
    """One optax optimiser per trained part: the world model, the actor, the critics."""
    ac_opt = lambda eps: make_optimizer(ac_cfg.optimizer, ac_cfg.lr, eps, ac_cfg.clip, ac_cfg.warmup)  # noqa: E731
    return {
        "wm": make_optimizer(wm_cfg.optimizer, wm_cfg.lr, wm_cfg.eps, wm_cfg.clip, wm_cfg.warmup),
        "actor": ac_opt(ac_cfg.actor_eps),
        "critic": ac_opt(ac_cfg.eps),
    }


def make_init(
    nets: actor_critic.Nets, optims: dict[str, optax.GradientTransformation], wm_cfg: WorldModelConfig
) -> Callable:
    """init(key) -> AgentState: fresh parameters, the slow critics a copy of the critics."""

    def init(key) -> AgentState[actor_critic.ACNorms]:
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
        return AgentState(params, opt, actor_critic.ACNorms.create(), jnp.int32(0), jnp.int32(0))

    return init


def critic_loss(
    nets: actor_critic.Nets, critic_params, slow_params, aux: actor_critic.ActorLossAux, post_feats, batch: Step, key
):
    """On the imagined returns, plus (`repval` > 0) on the replayed window's own returns from the
    posteriors' features post_feats [T, B, F] (its gradient in them trains the world model when
    `repval_grad`)."""
    ac_cfg = nets.ac_cfg
    k_i, k_r = jax.random.split(key)
    loss, metrics = actor_critic.critic_loss(nets, critic_params, slow_params, aux.feats, aux.ret, aux.weight, k_i)
    if ac_cfg.repval > 0:
        t, b = post_feats.shape[:2]
        boot = aux.ret[0].reshape(t, b)  # imagination started from every posterior, T-major
        r_loss, r_metrics = actor_critic.replay_critic_loss(
            nets, critic_params, slow_params, post_feats, batch.reward, batch.cont, batch.is_first, boot, k_r
        )
        loss = loss + ac_cfg.repval * r_loss
        metrics = {**metrics, **r_metrics}
    return loss, metrics


def compute_grads(
    nets: actor_critic.Nets, state: AgentState[actor_critic.ACNorms], batch: Step, key, train_ac: bool
) -> Grads:
    """The world model's loss and gradient on the batch, then (train_ac) the actor's and the critics'
    on imagination from every posterior state of it (with `repval_grad`, the critics' replayed-state
    loss adds its gradient in the posteriors to the world model's)."""
    ac_cfg = nets.ac_cfg
    k_wm, k_ac, k_c = jax.random.split(key, 3)
    params = state.params
    value_grad = train_ac and ac_cfg.repval > 0 and ac_cfg.repval_grad

    def wm_forward(p):
        loss, (metrics, posts) = world_model_loss(nets.wm, p, batch, k_wm)
        return (loss, features(posts)), (metrics, posts)

    with jax.named_scope("world_model"):
        if value_grad:  # the pullback waits for the critics' gradient in the posteriors' features
            (wm_loss, post_feats), pullback, (wm_metrics, posts) = jax.vjp(wm_forward, params["wm"], has_aux=True)
            wm_grads = None
        else:
            (wm_loss, (wm_metrics, posts)), wm_grads = jax.value_and_grad(
                lambda p: world_model_loss(nets.wm, p, batch, k_wm), has_aux=True
            )(params["wm"])
            post_feats = features(posts)
    # Imagination starts from every posterior state of the batch (flattened to N = T * B).
    start = jax.tree.map(lambda x: jax.lax.stop_gradient(x.reshape((-1,) + x.shape[2:])), posts)
    start = Belief(start.deter, start.stoch, start.logits)
    # The λ gate's running scales follow the critics on these real states (reference order:
    # before the imagined returns that they normalise).
    lam = returns.update_lambda_scales(
        state.norms.lam,
        actor_critic.critic_values(nets, params["critic"], features(start)),
        ac_cfg.ucb_beta,
        ac_cfg.norm_rate,
    )
    out = Grads({"wm": wm_loss}, {"wm": wm_grads}, dict(wm_metrics), state.norms.replace(lam=lam), posts)
    if not train_ac:
        return out
    with jax.named_scope("actor"):
        (a_loss, aux), a_grads = jax.value_and_grad(
            lambda ap: actor_critic.actor_loss(nets, ap, params, start, out.norms, k_ac), has_aux=True
        )(params["actor"])
    with jax.named_scope("critics"):
        loss_of = lambda cp, f: critic_loss(nets, cp, params["slow_critic"], aux, f, batch, k_c)  # noqa: E731
        if value_grad:
            (c_loss, c_metrics), (c_grads, feat_grads) = jax.value_and_grad(loss_of, (0, 1), has_aux=True)(
                params["critic"], post_feats
            )
        else:
            (c_loss, c_metrics), c_grads = jax.value_and_grad(loss_of, has_aux=True)(params["critic"], post_feats)
    if value_grad:
        with jax.named_scope("world_model"):
            (wm_grads,) = pullback((jnp.ones_like(wm_loss), feat_grads))
    return out.replace(
        loss={**out.loss, "actor": a_loss, "critic": c_loss},
        grads={**out.grads, "wm": wm_grads, "actor": a_grads, "critic": c_grads},
        metrics={**out.metrics, **aux.metrics, **c_metrics},
        norms=out.norms.replace(ret=aux.ret_scale),
    )


def apply_grads(
    nets: actor_critic.Nets,
    optims: dict[str, optax.GradientTransformation],
    state: AgentState[actor_critic.ACNorms],
    g: Grads,
) -> tuple[AgentState[actor_critic.ACNorms], dict[str, jax.Array]]:
    """Each part's optimiser step, the slow critics' EMA (when the critics trained), the whole update
    kept only if every loss and gradient is finite. Returns (state, metrics incl. the health ones)."""
    params = state.params
    new_params, new_opt = dict(params), dict(state.opt)
    for k in g.grads:
        with jax.named_scope(f"optimizer_{k}"):
            upd, new_opt[k] = optims[k].update(g.grads[k], state.opt[k], params[k])
            new_params[k] = optax.apply_updates(params[k], upd)
    if "critic" in g.grads:
        rate = nets.ac_cfg.slow_critic_rate
        new_params["slow_critic"] = jax.tree.map(
            lambda s, c: (1 - rate) * s + rate * c, params["slow_critic"], new_params["critic"]
        )
    new_state, finite = guarded_step(state, g.grads, sum(g.loss.values()), new_params, new_opt, g.norms)
    metrics = dict(g.metrics)
    metrics["train/update_skipped"] = (~finite).astype(jnp.float32)
    metrics.update(nonfinite_parts(g.grads, g.loss, ("wm", "actor", "critic")))
    metrics["train/grad_norm_wm"] = optax.tree.norm(g.grads["wm"])
    lam = g.norms.lam
    metrics["train/lambda_scale"] = jnp.where(lam.ucb_on, lam.ucb.value, lam.spread.value)
    return new_state, metrics


def make_learner(wm_cfg: WorldModelConfig, ac_cfg: actor_critic.ActorCriticConfig) -> Learner:
    nets = actor_critic.make_nets(wm_cfg, ac_cfg)
    optims = make_optims(wm_cfg, ac_cfg)

    def step(state: AgentState, batch: Step, key, train_ac: bool):
        g = compute_grads(nets, state, batch, key, train_ac)
        new_state, metrics = apply_grads(nets, optims, state, g)
        return new_state, metrics, jax.lax.stop_gradient(g.posts)

    def update(state: AgentState, batch: Step, key):
        """World model, actor and critics: (state, metrics, posteriors Belief [T, B])."""
        return step(state, batch, key, True)

    def pretrain(state: AgentState, batch: Step, key):
        """The world model alone (the reference's seed pretraining): (state, metrics, posteriors)."""
        return step(state, batch, key, False)

    return Learner(nets, optims, make_init(nets, optims, wm_cfg), update, pretrain)


def configs(cfg: Config, action_size: int, episode_length: int, image_size: int | None = None):
    """The run's world-model, actor-critic and planner sections, completed from the task (its action
    size, its image size where given; the discount from its episode length when the config leaves it at 0;
    the convolutions' form from the seed count when the config leaves it at auto)."""
    wm = dataclasses.replace(
        cfg.wm, action_size=action_size, image_size=image_size or cfg.wm.image_size, conv=cfg.conv_form
    )
    return wm, cfg.ac.for_episodes(episode_length), cfg.planner


@dataclasses.dataclass(frozen=True)
class Parts:
    """ELVIS's own modules and configs (for benchmarks and probes; the loop never reads them)."""

    nets: actor_critic.Nets
    wm_cfg: WorldModelConfig
    ac_cfg: actor_critic.ActorCriticConfig
    plan_cfg: planner.PlannerConfig


def build(cfg: Config, task) -> Agent:
    """The agent from the run's config (ELVIS and DreamerV3 differ only in it: their modules' DEFAULTS)."""
    wm_cfg, ac_cfg, plan_cfg = configs(cfg, task.action_size, task.episode_length, task.observation_shape[0])
    learner = make_learner(wm_cfg, ac_cfg)
    nets = learner.nets
    use_planner = plan_cfg.enabled

    def act(st, a_st, obs, first, key, explore: bool):
        """While training (`explore`) the actor samples and the planner adds its bonus and noise."""
        noise = plan_cfg.explore_std if explore else 0.0
        return policy.act(nets, plan_cfg, use_planner, st.params, st.norms, a_st, obs, first, key, noise, explore)

    def report(st, a_st, info, key) -> dict[str, jax.Array]:
        """Env 0's reconstruction and, when planning, the decoded imagination along its chosen mode."""
        wm = st.params["wm"]
        feat0 = features(jax.tree.map(lambda x: x[0], a_st.belief))
        out = {"recon": to_uint8(nets.wm.apply(wm, feat0, method=WorldModel.decode))}
        if use_planner:
            b0 = jax.tree.map(lambda x: x[0:1], a_st.belief)
            seq = info["mean"][0, info["best_mode"][0]]  # [H, A]
            traj = imagine_actions(nets.wm, wm, b0, seq[:, None], key, mode=True)
            out["imagined"] = to_uint8(nets.wm.apply(wm, features(traj)[1:, 0], method=WorldModel.decode))
        return out

    def note_eval(st: AgentState, mean_return) -> AgentState:
        """The λ gate switches from the critics' relative spread to UCB once an eval's mean return
        exceeds `ucb_after_return` (the reference's ucb_auto_ep_return), for good."""
        lam = st.norms.lam
        on = jnp.logical_or(lam.ucb_on, jnp.bool_(mean_return > ac_cfg.ucb_after_return))
        return st.replace(norms=st.norms.replace(lam=lam.replace(ucb_on=on)))

    return Agent(
        init=learner.init,
        update=learner.update,
        pretrain=learner.pretrain,
        init_act_state=lambda n: policy.init_act_state(nets, plan_cfg, n),
        act=act,
        report=report,
        note_eval=note_eval,
        batch_size=cfg.train.batch_size,
        seq_len=cfg.train.seq_len,
        # Each step's posterior belief is stored so that replayed windows start warm.
        latent=(wm_cfg.deter, wm_cfg.stoch) if cfg.train.warm_windows else None,
        plans=use_planner,
        parts=Parts(nets, wm_cfg, ac_cfg, plan_cfg),
    )
