"""Actor prior and critic ensemble trained in imagination with the shared UCB-gated λ-return.

    actor:   Gaussian a = bound(tanh(m) + σ ε), σ in [min_std, max_std], where bound rescales an
             action outside [-1, 1] back onto it (a gradient survives, unlike a clip's)
    critics: E two-hot value heads with stacked params (one `nn.vmap`), plus a slow EMA copy that
             regularises them (the reference's target critics)

The actor learns by REINFORCE with the online critics' mean as baseline (the reference's default,
`dynamics: false`) or by backpropagating the return through the world model (`actor_grad
dynamics`). `imagined_return` is the single place where the return is computed; the planner's
score function (`policy.make_world_model_score`) calls the same code on action sequences.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import linen as nn
from flax import struct

from elvis_mjx.config.sections import ActorCriticConfig, WorldModelConfig
from elvis_mjx.model import returns
from elvis_mjx.model.networks import MLP, TwoHot, ensemble
from elvis_mjx.model.rssm import Belief, WorldModel, features


class Actor(nn.Module):
    action_size: int
    hidden: int
    layers: int
    min_std: float
    max_std: float
    dtype: jnp.dtype = jnp.float32
    norm: str = "layer"  # networks.make_norm's kind

    @nn.compact
    def __call__(self, feat):
        out = MLP(self.hidden, self.layers, 2 * self.action_size, self.dtype, out_scale=0.01, norm=self.norm)(feat)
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
    norm: str = "layer"  # networks.make_norm's kind

    @nn.compact
    def __call__(self, feat):
        heads = ensemble(MLP, self.critics)(self.hidden, self.layers, self.num_bins, self.dtype, 0.0, self.norm)
        return heads(feat)


def bound(x):
    """Rescales each component outside [-1, 1] onto the bound, x / max(|x|, 1) with the divisor held
    constant (reference code): unlike a clip, the gradient with respect to x never vanishes."""
    return x * jax.lax.stop_gradient(1.0 / jnp.maximum(jnp.abs(x), 1.0))


def gaussian_entropy(std):
    """Entropy of the Gaussian before the bound, summed over action dims: [...]."""
    return jnp.sum(jnp.log(std) + 0.5 * jnp.log(2 * jnp.pi * jnp.e), -1)


def gaussian_logprob(x, mean, std):
    """log N(x; mean, std²) summed over action dims: [...]."""
    z = (x - mean) / std
    return jnp.sum(-0.5 * z**2 - jnp.log(std) - 0.5 * jnp.log(2 * jnp.pi), -1)


class ActorSample(struct.PyTreeNode):
    """One draw of the actor: `raw` x = mean + std ε [..., A], the Gaussian's own sample, which the
    REINFORCE score log π(x) is taken at; `action` = bound(x) [..., A], what the world model and the
    environment receive (as the replay stores real actions). Scoring bound(x) instead biases the
    score wherever |x| > 1: E[∇ log π(bound(x))] ≠ 0, so the baseline no longer cancels a mean
    advantage (tests/test_learner.py, the unbiased-gradient test)."""

    raw: jax.Array
    action: jax.Array


def sample_action(mean, std, key) -> ActorSample:
    """Reparameterised sample of the Gaussian and its bounded action."""
    raw = mean + std * jax.random.normal(key, mean.shape)
    return ActorSample(raw, bound(raw))


class ACNorms(struct.PyTreeNode):
    """Running statistics carried with the agent: the λ gate's scales and the return scale S."""

    lam: returns.LambdaScales
    ret: returns.RunningScale

    @classmethod
    def create(cls):
        return cls(returns.LambdaScales.create(), returns.RunningScale.create())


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
    dt = jnp.dtype(wm_cfg.dtype)
    return Nets(
        wm=WorldModel(wm_cfg),
        actor=Actor(wm_cfg.action_size, ac_cfg.hidden, ac_cfg.layers, ac_cfg.min_std, ac_cfg.max_std, dt, ac_cfg.norm),
        critics=Critics(ac_cfg.critics, ac_cfg.hidden, ac_cfg.layers, wm_cfg.num_bins, dt, ac_cfg.norm),
        two_hot=TwoHot(wm_cfg.num_bins, wm_cfg.bin_limit, wm_cfg.two_hot),
        wm_cfg=wm_cfg,
        ac_cfg=ac_cfg,
    )


def critic_values(nets: Nets, critic_params, feat):
    """Decoded values of every head: [E, ...]."""
    return nets.two_hot.mean(nets.critics.apply(critic_params, feat))


class ImaginedReturn(struct.PyTreeNode):
    """The shared return along T = H + 1 imagined states s_0..s_H, time-major.

    ret G [T-1, ...] for s_0..s_{T-2}; lambdas λ_t [T, ...]; mu μ_t [T, ...] (the online critics'
    mean); weight [T, ...] (the probability that the episode still runs, no gradient); norm [T, ...]
    (the normalised signal behind λ_t; zeros for fixed λ)."""

    ret: jax.Array
    lambdas: jax.Array
    mu: jax.Array
    weight: jax.Array
    norm: jax.Array


def imagined_return(nets: Nets, params, feats, lam_scales: returns.LambdaScales) -> ImaginedReturn:
    """The shared return along imagined features [T, ...] (T = H + 1 states s_0..s_H).

    rewards r_t = reward head at s_{t+1}, discount γ·cont(s_{t+1}), values μ_t = the mean of the
    online critics (the reference bootstraps from them too; the slow copy only regularises).
    """
    c = nets.ac_cfg
    wm_params = params["wm"]
    reward = nets.two_hot.mean(nets.wm.apply(wm_params, feats, method=WorldModel.reward_logits))
    cont = jax.nn.sigmoid(nets.wm.apply(wm_params, feats, method=WorldModel.cont_logit))
    values_ens = critic_values(nets, params["critic"], feats)  # [E, T, ...]
    # Time to the last axis for the return functions.
    last = lambda x: jnp.moveaxis(x, 0, -1)
    values_ens_l = jnp.moveaxis(values_ens, 1, -1)
    if c.lambda_mode == "ucb":
        lambdas, norm = returns.ucb_lambdas(
            values_ens_l, c.ucb_beta, c.lambda_min, c.lambda_max, lam_scales, c.lambda_schedule
        )
    else:
        norm = jnp.zeros_like(values_ens_l[0])
        lambdas = returns.fixed_lambdas(values_ens_l[0], c.lambda_fixed)
    mu = values_ens_l.mean(0)
    # Index t: r_t and γ_t describe the step s_t -> s_{t+1}.
    r_next = jnp.concatenate([last(reward)[..., 1:], jnp.zeros_like(mu[..., :1])], -1)
    g_next = c.discount * jnp.concatenate([last(cont)[..., 1:], jnp.ones_like(mu[..., :1])], -1)
    ret = returns.lambda_return(r_next, mu, lambdas, g_next)
    # Weight of each imagined state: probability that the episode is still running.
    weight = jnp.cumprod(jnp.concatenate([jnp.ones_like(mu[..., :1]), g_next[..., :-1] / c.discount], -1), -1)
    first = lambda x: jnp.moveaxis(x, -1, 0)
    return ImaginedReturn(first(ret)[:-1], first(lambdas), first(mu), jax.lax.stop_gradient(first(weight)), first(norm))


def imagine_with_actor(nets: Nets, params, start: Belief, key):
    """Roll the prior for H steps under the actor from start [N]: the world model steps on the
    bounded actions, the returned samples are the Gaussian's raw draws (what the score needs).

    Returns features [H+1, N, F], the samples ActorSample [H, N, A] and their entropies [H, N]."""
    c = nets.ac_cfg

    def step(carry, k):
        b = carry
        k_a, k_s = jax.random.split(k)
        mean, std = nets.actor.apply(params["actor"], jax.lax.stop_gradient(features(b)))
        draw = sample_action(mean, std, k_a)
        nb = nets.wm.apply(params["wm"], b, draw.action, k_s, method=WorldModel.img_step)
        return nb, (features(nb), draw, gaussian_entropy(std))

    unroll = nets.wm_cfg.unroll
    _, (feats, draws, ents) = jax.lax.scan(step, start, jax.random.split(key, c.horizon), unroll=unroll)
    feats = jnp.concatenate([features(start)[None], feats], 0)
    return feats, draws, ents


def reinforce_loss(mean, std, raw, adv, w, entropy_coef: float):
    """mean(w (-η H(π) - log π(sg(x)) sg(A))): mean, std, raw [..., A]; adv, w [...].

    `raw` must be the Gaussian's own samples x (ActorSample.raw), not their bounded actions: only
    then is E[∇ log π(x)] = 0, so that a constant advantage moves nothing. The samples are held
    constant: the reference feeds the rollout's (undetached, bounded) actions into the log-prob,
    where their path through the actor's mean cancels the mean's gradient exactly.
    """
    sg = jax.lax.stop_gradient
    logp = gaussian_logprob(sg(raw), mean, std)
    return jnp.mean(w * (-entropy_coef * gaussian_entropy(std) - logp * sg(adv)))


def step_weights(rho: float, horizon: int) -> jax.Array:
    """ρ^t for t = 0..horizon-1, shaped [horizon, 1] to broadcast over the batch."""
    return (rho ** jnp.arange(horizon, dtype=jnp.float32))[:, None]


class ActorLossAux(struct.PyTreeNode):
    """What the actor's loss hands on to the critics' loss and the update (no gradients): the
    imagined features feats [H+1, N, F], the return ret [H, N] and weights weight [H+1, N] the
    critics regress on, the updated return scale, and the actor's metrics {name: f32 []}."""

    feats: jax.Array
    ret: jax.Array
    weight: jax.Array
    ret_scale: returns.RunningScale
    metrics: dict[str, jax.Array]


def actor_loss(nets: Nets, actor_params, params, start: Belief, norms: ACNorms, key) -> tuple[jax.Array, ActorLossAux]:
    """The actor's loss on imagined rollouts from start [N] (world model and critics frozen).

    advantage A_t = (G_t - μ_t) / max(S, 1), S the running P95 - P5 of G_0 (reference `scale`);
    reinforce: -ρ^t (η H_t + log π(a_t | s_t) sg(A_t));  dynamics: -ρ^t (A_t + η H_t), the gradient
    flowing through the world model's rollout.
    """
    c = nets.ac_cfg
    sg = jax.lax.stop_gradient
    frozen = {**params, "wm": sg(params["wm"]), "critic": sg(params["critic"])}
    reinforce = c.actor_grad == "reinforce"
    # REINFORCE needs no gradient through the rollout: roll out with a frozen copy of the actor.
    roll_params = {**frozen, "actor": sg(actor_params) if reinforce else actor_params}
    with jax.named_scope("imagine"):
        feats, draws, ents = imagine_with_actor(nets, roll_params, start, key)
    with jax.named_scope("lambda_return"):
        imag = imagined_return(nets, roll_params, feats, norms.lam)
    ret, mu, weight = imag.ret, imag.mu, imag.weight
    ret_scale = returns.update_scale(norms.ret, ret[0], c.return_norm_rate)
    den = sg(jnp.maximum(ret_scale.value, 1.0))
    adv = (ret - sg(mu[:-1])) / den
    w = step_weights(c.rho, c.horizon) * weight[:-1]
    mean, std = nets.actor.apply(actor_params, sg(feats[:-1]))
    if reinforce:
        ents = gaussian_entropy(std)
        loss = reinforce_loss(mean, std, draws.raw, adv, w, c.entropy)
    else:
        loss = -jnp.mean(w * (adv + c.entropy * ents))
    metrics = {
        "loss/actor": loss,
        "train/imag_return": jnp.mean(ret),
        "train/advantage_abs": jnp.mean(jnp.abs(adv)),
        "train/advantage_mean": jnp.mean(adv),
        "train/actor_std": jnp.mean(std),
        "train/actor_at_bound": jnp.mean((jnp.abs(draws.raw) > 1.0).astype(jnp.float32)),
        "train/lambda_mean": jnp.mean(imag.lambdas),
        "train/actor_entropy": jnp.mean(ents),
        "train/return_scale": den,
    }
    return loss, ActorLossAux(sg(feats), sg(ret), weight, ret_scale, metrics)


def slow_value(nets: Nets, slow_params, feats, key):
    """The slow critics' value [...] at feats [..., F]: the smaller of two random heads, as the
    reference's target critics give it (the one head when E = 1)."""
    slow = critic_values(nets, slow_params, feats)  # [E, ...]
    e = slow.shape[0]
    pair = jax.random.permutation(key, e)[:2] if e >= 2 else jnp.zeros(2, jnp.int32)
    return jnp.minimum(slow[pair[0]], slow[pair[1]])


def critic_loss(nets: Nets, critic_params, slow_params, feats, ret, weight, key):
    """Every head regresses sg(G) and, weighted by `slowreg`, the slow critics' value on s_0..s_{H-1}
    (two-hot cross-entropy, ρ^t-weighted). The slow value is the smaller of two random slow heads,
    as the reference's target critics give it."""
    c = nets.ac_cfg
    sg = jax.lax.stop_gradient
    logits = nets.critics.apply(critic_params, sg(feats[:-1]))  # [E, H, N, bins]
    slow_target = slow_value(nets, slow_params, sg(feats[:-1]), key)
    ce_ret = nets.two_hot.loss(logits, jnp.broadcast_to(sg(ret), logits.shape[:-1]))
    ce_slow = nets.two_hot.loss(logits, jnp.broadcast_to(sg(slow_target), logits.shape[:-1]))
    w = step_weights(c.rho, c.horizon) * weight[:-1]
    loss = jnp.mean(w * (ce_ret + c.slowreg * ce_slow))
    return loss, {"loss/critic": jnp.mean(w * ce_ret), "loss/critic_slowreg": jnp.mean(w * ce_slow)}


def replay_return(reward, cont, is_first, boot, discount: float, lam: float):
    """DreamerV3's λ-return along replayed windows, time last: reward, cont, is_first, boot [B, T].

    Row t holds the reward on arriving at obs_t; boot_t is the imagined return from row t's
    posterior. Row t is an episode's last when row t+1 starts the next one (auto-reset stores the
    final observation, then the reset): no transition leaves it, so the return stops there and
    bootstraps fully from boot. Returns (G [B, T-1] for rows 0..T-2, weight [B, T-1]: 0 on last rows).
    """
    last = jnp.concatenate([is_first[:, 1:], jnp.zeros_like(is_first[:, :1])], 1).astype(boot.dtype)
    r_next = jnp.concatenate([reward[:, 1:], jnp.zeros_like(reward[:, :1])], 1)
    g_next = discount * jnp.concatenate([cont[:, 1:], jnp.ones_like(cont[:, :1])], 1)
    lam_next = lam * (1.0 - jnp.concatenate([last[:, 1:], jnp.zeros_like(last[:, :1])], 1))
    # The row before a last one bootstraps from the last one's boot in full (λ' = 0 there).
    ret = returns.lambda_return(r_next, boot, lam_next, g_next)
    return ret[:, :-1], 1.0 - last[:, :-1]


def replay_critic_loss(nets: Nets, critic_params, slow_params, feats, reward, cont, is_first, boot, key):
    """The critics' extra loss on the replayed states (DreamerV3's repval): every head regresses the
    replayed λ-return (`replay_return`) and, weighted by `slowreg`, the slow critics' value, on
    rows 0..T-2 that are not an episode's last. feats [T, B, F] (differentiable: the targets are
    not); reward, cont, is_first [B, T]; boot [T, B] (the imagined return from each row)."""
    c = nets.ac_cfg
    sg = jax.lax.stop_gradient
    ret, weight = replay_return(reward, cont, is_first, sg(boot.T), c.discount, c.lambda_fixed)
    feats = jnp.swapaxes(feats, 0, 1)[:, :-1]  # [B, T-1, F]
    logits = nets.critics.apply(critic_params, feats)  # [E, B, T-1, bins]
    slow_target = slow_value(nets, slow_params, sg(feats), key)
    ce_ret = nets.two_hot.loss(logits, jnp.broadcast_to(sg(ret), logits.shape[:-1]))
    ce_slow = nets.two_hot.loss(logits, jnp.broadcast_to(sg(slow_target), logits.shape[:-1]))
    loss = jnp.mean(weight * (ce_ret + c.slowreg * ce_slow))
    return loss, {"loss/critic_replay": jnp.mean(weight * ce_ret)}
