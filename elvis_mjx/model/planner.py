"""GMM-MPPI (paper Sec. IV-A, Alg. 1): M Gaussian modes over H-step action sequences.

`plan` is a pure function of a score function `score_fn(actions [N, H, A]) -> scores [N]`, so it runs
on analytic objectives as well as on the world model (`make_world_model_score`). It plans for ONE
env; `jax.vmap` it over envs (the score call is then one batched call over envs x modes x samples).

Per iteration: K samples per mode; G* = best score over all M*K samples; within-mode weights
w_m^k = softmax_k((1/τ) G_m^k / (G* + δ)) over each mode's top `elites` samples (the reference
code's elites; `elites=0` uses all K as the paper's equation does); per-mode weighted mean and std (+ε), clamped to
[min_std, max_std]. After L iterations the modes' means are scored and the first action of the
best one is executed.

Guard for G* <= 0 (dividing by a non-positive G* + δ would flip or blow up the ordering): weights use
(1/τ) (G - G*) / (|G*| + δ). Softmax is invariant to the constant G*/(|G*| + δ), so for G* > 0 this
is exactly the paper's formula; for G* <= 0 the denominator stays positive and the best sample
keeps the largest weight.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from elvis_mjx.config.sections import PlannerConfig
from elvis_mjx.shapes import expect


class PlannerState(struct.PyTreeNode):
    """Warm start carried across env steps: per-mode means [M, H, A] (already shifted)."""

    mean: jax.Array
    initialised: jax.Array  # bool []

    @classmethod
    def create(cls, cfg: PlannerConfig, action_size: int) -> PlannerState:
        return cls(jnp.zeros((cfg.modes, cfg.horizon, action_size)), jnp.bool_(False))


class PlanResult(struct.PyTreeNode):
    action: jax.Array  # [A] executed action
    mean: jax.Array  # [M, H, A] per-mode means after the last iteration
    std: jax.Array  # [M, H, A]
    mode_scores: jax.Array  # [M] score of each mode's final mean sequence
    best_mode: jax.Array  # int32 []
    top_samples: jax.Array  # [top_k, H, A] best samples of the last iteration
    top_scores: jax.Array  # [top_k]


def shift(mean: jax.Array) -> jax.Array:
    """Receding horizon: drop the first step, repeat the last: [M, H, A] -> [M, H, A]."""
    return jnp.concatenate([mean[:, 1:], mean[:, -1:]], axis=1)


def next_state(result: PlanResult) -> PlannerState:
    return PlannerState(shift(result.mean), jnp.bool_(True))


def mode_weights(scores: jax.Array, temperature: float, delta: float, kind: str = "paper") -> jax.Array:
    """scores [M, K] -> within-mode weights [M, K]: relative to the global best (guarded; `paper`), or
    softmax(temperature * G) within each mode (`reference`)."""
    if kind == "reference":
        return jax.nn.softmax(temperature * scores, axis=-1)
    g_star = jnp.max(scores)
    z = (scores - g_star) / (jnp.abs(g_star) + delta) / temperature
    return jax.nn.softmax(z, axis=-1)


def _elite_scores(scores: jax.Array, elites: int) -> jax.Array:
    """Keeps each mode's top-`elites` scores [M, K], the rest -inf (zero weight); 0 keeps all."""
    if elites <= 0 or elites >= scores.shape[1]:
        return scores
    kth = jax.lax.top_k(scores, elites)[0][:, -1:]
    return jnp.where(scores >= kth, scores, -jnp.inf)


def _policy_mask(cfg: PlannerConfig) -> np.ndarray:
    """[M, K] True where sample k of mode m is an actor sample (static: numpy)."""
    if cfg.policy_samples_max == 0:
        return np.zeros((cfg.modes, cfg.samples), bool)
    if cfg.modes == 1:
        counts = np.array([cfg.policy_samples_max])
    else:
        counts = np.round(np.linspace(cfg.policy_samples_min, cfg.policy_samples_max, cfg.modes)).astype(np.int32)
    return np.arange(cfg.samples)[None, :] < counts[:, None]


class Iterate(struct.PyTreeNode):
    """The GMM after one MPPI iteration: mean, std [M, H, A], and the samples [M, K, H, A] it was
    refit on with their scores [M, K] (-inf where not finite)."""

    mean: jax.Array
    std: jax.Array
    samples: jax.Array
    scores: jax.Array


def initial_means(state: PlannerState, prior_actions: jax.Array, key: jax.Array, cfg: PlannerConfig) -> jax.Array:
    """Each mode's starting mean [M, H, A]: its α-blend of the actor's prior a^π [H, A] with its own
    warm-started mean (uniform random ones before the first plan of an episode); with `init` shift, the
    warm-started mean alone with its last step 0 (zeros before the first plan)."""
    a_dim = prior_actions.shape[-1]
    if cfg.init == "shift":
        # state.mean is already shifted (its last step repeated): the reference starts that step at 0.
        return jnp.where(state.initialised, state.mean.at[:, -1].set(0.0), 0.0)
    rand = jax.random.uniform(key, (cfg.modes, cfg.horizon, a_dim), minval=-1.0, maxval=1.0)
    # The random part is each mode's own warm-started mean once one exists (modes keep identity).
    base = jnp.where(state.initialised, state.mean, rand)
    alpha = ((jnp.arange(cfg.modes) + 0.5) / cfg.modes)[:, None, None]  # α_m, evenly spaced in (0, 1)
    return alpha * prior_actions[None] + (1 - alpha) * base


def make_iteration(
    score_fn: Callable, cfg: PlannerConfig, a_dim: int, policy_samples: jax.Array | None, reuse_scores: bool = True
) -> Callable:
    """iteration(Iterate, key) -> (Iterate, None): sample K sequences per mode around its mean (the
    actor's candidates where `_policy_mask` says), score them, refit each mode on its elites.
    reuse_scores=False scores the actor's candidates in every iteration (the test's reference)."""
    m, k, h = cfg.modes, cfg.samples, cfg.horizon
    pmask = _policy_mask(cfg)
    # The actor's candidates are the same sequences in every iteration, and the score function is
    # deterministic: score them once, and each iteration only the Gaussian samples (static indices).
    reuse = policy_samples is not None and reuse_scores and pmask.any()
    if reuse:
        assert policy_samples is not None
        pol_idx, rand_idx = np.flatnonzero(pmask), np.flatnonzero(~pmask)
        pol_scores = score_fn(policy_samples.reshape(m * k, h, a_dim)[pol_idx])

    def iteration(it: Iterate, key_l) -> tuple[Iterate, None]:
        eps = jax.random.normal(key_l, (m, k, h, a_dim))
        samples = jnp.clip(it.mean[:, None] + it.std[:, None] * eps, -1.0, 1.0)
        if policy_samples is not None:
            samples = jnp.where(pmask[:, :, None, None], policy_samples, samples)
        flat = samples.reshape(m * k, h, a_dim)
        if reuse:
            scores = jnp.zeros(m * k).at[pol_idx].set(pol_scores).at[rand_idx].set(score_fn(flat[rand_idx]))
            scores = scores.reshape(m, k)
        else:
            scores = score_fn(flat).reshape(m, k)
        scores = jnp.where(jnp.isfinite(scores), scores, -jnp.inf)
        w = mode_weights(_elite_scores(scores, cfg.elites), cfg.temperature, cfg.delta, cfg.weights)
        new_mean = jnp.einsum("mk,mkha->mha", w, samples)
        var = jnp.einsum("mk,mkha->mha", w, (samples - new_mean[:, None]) ** 2) + cfg.eps
        new_std = jnp.clip(jnp.sqrt(var), cfg.min_std, cfg.max_std)
        return Iterate(new_mean, new_std, samples, scores), None

    return iteration


def select_action(it: Iterate, best_mode, k_sel, k_noise, cfg: PlannerConfig, explore_std: float) -> jax.Array:
    """The executed action [A]: the best mode's mean first action (`select` mean), or (reference code)
    the first action of one elite drawn among every mode's last-iteration elites with p ∝ exp(G - max G)
    (Gumbel-max over the raw scores), plus exploration noise with the chosen mode's first-step std
    (`explore_std` < 0) or a fixed std, clipped to [-1, 1]."""
    mode = best_mode
    if cfg.select == "mean":
        action = it.mean[best_mode, 0]
    else:
        k = cfg.samples
        top_s, top_i = jax.lax.top_k(it.scores, min(cfg.elites or k, k))  # [M, E] per mode
        pick = jnp.argmax(top_s.reshape(-1) + jax.random.gumbel(k_sel, (top_s.size,)))
        mode, elite = pick // top_s.shape[1], pick % top_s.shape[1]
        action = it.samples[mode, top_i[mode, elite], 0]
    if explore_std != 0:
        noise_std = it.std[mode, 0] if explore_std < 0 else explore_std
        action = action + noise_std * jax.random.normal(k_noise, action.shape)
    return jnp.clip(action, -1.0, 1.0)


def plan(
    score_fn: Callable[[jax.Array], jax.Array],
    state: PlannerState,
    prior_actions: jax.Array,
    key: jax.Array,
    cfg: PlannerConfig,
    policy_samples: jax.Array | None = None,
    explore_std: float = 0.0,
) -> PlanResult:
    """One GMM-MPPI call for one env.

    prior_actions [H, A]: the actor prior's action sequence a^π (e.g. its mean along an imagined
    rollout). policy_samples [M, K, H, A] (optional): actor-sampled candidates used where
    `_policy_mask` is set. explore_std: training-time Gaussian noise on the executed action, with
    this std, or when negative with the chosen mode's own std at its first step (reference code).
    """
    m, k, h = cfg.modes, cfg.samples, cfg.horizon
    a_dim = prior_actions.shape[-1]
    expect("prior_actions", prior_actions, (h, a_dim))
    expect("state.mean", state.mean, (m, h, a_dim))
    if policy_samples is not None:
        expect("policy_samples", policy_samples, (m, k, h, a_dim))
    k_init, k_loop, k_sel, k_noise = jax.random.split(key, 4)
    mean = initial_means(state, prior_actions, k_init, cfg)
    init = Iterate(mean, jnp.full((m, h, a_dim), cfg.max_std), jnp.zeros((m, k, h, a_dim)), jnp.zeros((m, k)))
    iteration = make_iteration(score_fn, cfg, a_dim, policy_samples)
    it, _ = jax.lax.scan(iteration, init, jax.random.split(k_loop, cfg.iterations))
    # Modes are ranked by the score of their own mean sequence (the sequence whose first action is
    # executed); a mode whose elites straddle two optima then cannot win with a lucky sample.
    mode_scores = score_fn(it.mean)
    mode_scores = jnp.where(jnp.isfinite(mode_scores), mode_scores, -jnp.inf)
    best_mode = jnp.argmax(mode_scores).astype(jnp.int32)
    action = select_action(it, best_mode, k_sel, k_noise, cfg, explore_std)
    top_scores, top_idx = jax.lax.top_k(it.scores.reshape(-1), min(cfg.top_k, m * k))
    top_samples = it.samples.reshape(m * k, h, a_dim)[top_idx]
    return PlanResult(action, it.mean, it.std, mode_scores, best_mode, top_samples, top_scores)
