"""Actor prior and critic ensemble trained in imagination with the shared UCB-gated λ-return.

    actor:   bounded Gaussian a = clip(tanh(m) + σ ε, -1, 1), σ in [min_std, max_std]
    critics: E two-hot value heads with stacked params (one `nn.vmap`), plus a slow EMA copy
             that provides the bootstrap values μ_t, σ_t of the return.

`imagined_return` is the single place where the return is computed; the planner's score function
(`planner.make_world_model_score`) calls the same code on action sequences.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import linen as nn
from flax import struct

from elvis_mjx import returns as R
from elvis_mjx.networks import MLP, TwoHot, ensemble
from elvis_mjx.rssm import Belief, WorldModel, WorldModelConfig, features


@dataclasses.dataclass(frozen=True)
class ActorCriticConfig:
    """Imagination, return and loss settings (paper / reference-code defaults)."""

    horizon: int = 16  # imagination horizon H for actor-critic learning
    critics: int = 5  # ensemble size E
    hidden: int = 512
    layers: int = 2
    discount: float = 0.985  # γ (DreamerV3: 1 - 1/333)
    lambda_mode: str = "ucb"  # "ucb" (ELVIS) or "fixed" (ablation and DreamerV3)
    lambda_fixed: float = 0.95  # λ when lambda_mode == "fixed"
    lambda_schedule: str = "sigmoid"  # "linear" (paper equation) or "sigmoid" (reference code)
    lambda_min: float = 0.1
    lambda_max: float = 0.95
    ucb_beta: float = 0.1  # UCB = μ + β σ
    norm_rate: float = 0.01  # EMA rate of the UCB normaliser
    entropy: float = 3e-4  # actor entropy bonus η (on normalised returns)
    min_std: float = 0.1
    max_std: float = 1.0
    slow_critic_rate: float = 0.02  # EMA rate of the slow critics
    return_norm_rate: float = 0.01  # EMA rate of the return scale S (5..95 percentile range)

    def __post_init__(self):
        if self.lambda_mode not in ("ucb", "fixed"):
            raise ValueError(f"lambda_mode must be 'ucb' or 'fixed', got {self.lambda_mode!r}")
        if self.lambda_schedule not in ("linear", "sigmoid"):
            raise ValueError(f"lambda_schedule must be 'linear' or 'sigmoid', got {self.lambda_schedule!r}")
        if self.critics < 1:
            raise ValueError("critics must be >= 1")


class Actor(nn.Module):
    action_size: int
    hidden: int
    layers: int
    min_std: float
    max_std: float
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, feat):
        out = MLP(self.hidden, self.layers, 2 * self.action_size, self.dtype, out_scale=0.01)(feat)
        mean, std = jnp.split(out, 2, -1)
        mean = jnp.tanh(mean)
        std = (self.max_std - self.min_std) * jax.nn.sigmoid(std + 2.0) + self.min_std
        return mean, std


class Critics(nn.Module):
    """E value heads over features [..., F] -> two-hot logits [E, ..., bins]."""

    critics: int
    hidden: int
    layers: int
    num_bins: int
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, feat):
        return ensemble(MLP, self.critics)(self.hidden, self.layers, self.num_bins, self.dtype, 0.0)(feat)


def sample_action(mean, std, key):
    """Reparameterised sample of the bounded Gaussian; returns (action, entropy [...])."""
    a = jnp.clip(mean + std * jax.random.normal(key, mean.shape), -1.0, 1.0)
    entropy = jnp.sum(jnp.log(std) + 0.5 * jnp.log(2 * jnp.pi * jnp.e), -1)
    return a, entropy


@struct.dataclass
class ACNorms:
    """Running statistics carried with the agent: UCB normaliser and return scale."""

    ucb: R.NormState
    ret: R.NormState

    @classmethod
    def create(cls):
        return cls(R.NormState.create(), R.NormState.create())


@dataclasses.dataclass(frozen=True)
class Nets:
    """The flax modules (static) that the pure functions below apply to params."""

    wm: WorldModel
    actor: Actor
    critics: Critics
    two_hot: TwoHot
    wm_cfg: WorldModelConfig
    ac_cfg: ActorCriticConfig


def make_nets(wm_cfg: WorldModelConfig, ac_cfg: ActorCriticConfig) -> Nets:
    dt = wm_cfg.jnp_dtype
    return Nets(
        wm=WorldModel(wm_cfg),
        actor=Actor(wm_cfg.action_size, ac_cfg.hidden, ac_cfg.layers, ac_cfg.min_std, ac_cfg.max_std, dt),
        critics=Critics(ac_cfg.critics, ac_cfg.hidden, ac_cfg.layers, wm_cfg.num_bins, dt),
        two_hot=TwoHot(wm_cfg.num_bins, wm_cfg.bin_limit),
        wm_cfg=wm_cfg,
        ac_cfg=ac_cfg,
    )


def critic_values(nets: Nets, critic_params, feat):
    """Decoded values of every head: [E, ...]."""
    return nets.two_hot.mean(nets.critics.apply(critic_params, feat))


def imagined_return(nets: Nets, params, feats, norms: ACNorms, update_norm: bool):
    """The shared return along imagined features [T, ...] (T = H + 1 states s_0..s_H).

    rewards r_t = reward head at s_{t+1}, discount γ·cont(s_{t+1}), values from the slow critics.
    Returns (G [T-1, ...] for s_0..s_{T-2}, lambdas, values_mean [T, ...], weights, new norms).
    """
    c = nets.ac_cfg
    wm_params, slow = params["wm"], params["slow_critic"]
    reward = nets.two_hot.mean(nets.wm.apply(wm_params, feats, method=WorldModel.reward_logits))
    cont = jax.nn.sigmoid(nets.wm.apply(wm_params, feats, method=WorldModel.cont_logit))
    values_ens = critic_values(nets, slow, feats)  # [E, T, ...]
    # Time to the last axis for the return functions.
    last = lambda x: jnp.moveaxis(x, 0, -1)
    values_ens_l = jnp.moveaxis(values_ens, 1, -1)
    if c.lambda_mode == "ucb":
        lambdas, ucb_norm = R.ucb_lambdas(
            values_ens_l,
            c.ucb_beta,
            c.lambda_min,
            c.lambda_max,
            norms.ucb,
            c.lambda_schedule,
            c.norm_rate,
            update_norm,
        )
    else:
        lambdas, ucb_norm = R.fixed_lambdas(values_ens_l[0], c.lambda_fixed), norms.ucb
    mu = values_ens_l.mean(0)
    # Index t: r_t and γ_t describe the step s_t -> s_{t+1}.
    r_next = jnp.concatenate([last(reward)[..., 1:], jnp.zeros_like(mu[..., :1])], -1)
    g_next = c.discount * jnp.concatenate([last(cont)[..., 1:], jnp.ones_like(mu[..., :1])], -1)
    ret = R.lambda_return(r_next, mu, lambdas, g_next)
    # Weight of each imagined state: probability that the episode is still running.
    weight = jnp.cumprod(jnp.concatenate([jnp.ones_like(mu[..., :1]), g_next[..., :-1] / c.discount], -1), -1)
    first = lambda x: jnp.moveaxis(x, -1, 0)
    return (
        first(ret)[:-1],
        first(lambdas),
        first(mu),
        jax.lax.stop_gradient(first(weight)),
        norms.replace(ucb=ucb_norm),
    )


def imagine_with_actor(nets: Nets, params, start: Belief, key):
    """Roll the prior for H steps under the actor from start [N]; features [H+1, N, F]."""
    c = nets.ac_cfg

    def step(carry, k):
        b = carry
        k_a, k_s = jax.random.split(k)
        mean, std = nets.actor.apply(params["actor"], jax.lax.stop_gradient(features(b)))
        a, ent = sample_action(mean, std, k_a)
        nb = nets.wm.apply(params["wm"], b, a, k_s, method=WorldModel.img_step)
        return nb, (features(nb), a, ent)

    _, (feats, actions, ents) = jax.lax.scan(step, start, jax.random.split(key, c.horizon))
    feats = jnp.concatenate([features(start)[None], feats], 0)
    return feats, actions, ents


def actor_loss(nets: Nets, actor_params, params, start: Belief, norms: ACNorms, key):
    """Dynamics backprop through the world model (its params frozen) into the actor."""
    c = nets.ac_cfg
    p = {**params, "actor": actor_params, "wm": jax.lax.stop_gradient(params["wm"])}
    p["slow_critic"] = jax.lax.stop_gradient(params["slow_critic"])
    feats, _, ents = imagine_with_actor(nets, p, start, key)
    ret, lambdas, _, weight, norms = imagined_return(nets, p, feats, norms, update_norm=True)
    ret_norm = R.update_norm(norms.ret, ret, c.return_norm_rate)
    scale = jnp.maximum(1.0, ret_norm.high - ret_norm.low)
    objective = ret / jax.lax.stop_gradient(scale) + c.entropy * ents
    loss = -jnp.mean(weight[:-1] * objective)
    aux = {
        "feats": jax.lax.stop_gradient(feats),
        "ret": jax.lax.stop_gradient(ret),
        "weight": weight,
        "norms": norms.replace(ret=ret_norm),
        "metrics": {
            "loss/actor": loss,
            "train/imag_return": jnp.mean(ret),
            "train/lambda_mean": jnp.mean(lambdas),
            "train/actor_entropy": jnp.mean(ents),
            "train/return_scale": scale,
        },
    }
    return loss, aux


def critic_loss(nets: Nets, critic_params, feats, ret, weight):
    """Every head regresses sg(G) by two-hot cross-entropy on s_0..s_{H-1}."""
    logits = nets.critics.apply(critic_params, jax.lax.stop_gradient(feats[:-1]))  # [E, H, N, bins]
    ce = nets.two_hot.loss(logits, jnp.broadcast_to(ret, logits.shape[:-1]))
    loss = jnp.mean(weight[:-1] * ce)
    return loss, {"loss/critic": loss}
