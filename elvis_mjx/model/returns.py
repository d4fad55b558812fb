"""The shared return of ELVIS: a λ-return with a time-varying, UCB-gated λ_t (paper Eq. 10-12).

    G_t     = r_t + γ ((1 - λ_t) μ_{t+1} + λ_t G_{t+1}),     G_{T-1} = μ_{T-1}
    λ_t     = max(λ_max (1 - sigmoid(10 (norm_t - 0.5))), λ_min)          (reference code)
    norm_t  = (x_t - offset) / value,   x = UCB = μ + β σ  (σ: population std over the critics)

The same `G` is the critics' TD target, the actor's objective, and the planner's score. `offset`
and `value` are the reference's RunningScale of x on real states: EMAs of the 5th percentile and
of max(P95 - P5, 1). Until an evaluation return passes a threshold, x is the critics' relative
spread 1 + σ/|μ| instead of UCB (`LambdaScales`). `linear` maps norm as the paper's equation.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from elvis_mjx.shapes import expect


def lambda_return(rewards, values, lambdas, discount) -> jax.Array:
    """λ-return over the last axis.

    rewards, values, lambdas: [..., T]; discount: scalar or [..., T] (γ, times continue flags).
    Returns G [..., T] with G_{T-1} = values_{T-1} and
    G_t = r_t + γ_t ((1 - λ_t) v_{t+1} + λ_t G_{t+1}).
    """
    rewards = jnp.asarray(rewards)
    values = jnp.asarray(values, rewards.dtype)
    expect("values", values, rewards.shape)  # one value per reward's state
    lambdas = jnp.broadcast_to(jnp.asarray(lambdas, rewards.dtype), rewards.shape)
    gamma = jnp.broadcast_to(jnp.asarray(discount, rewards.dtype), rewards.shape)
    # Scan backwards over time (time moved to the front for lax.scan).
    r = jnp.moveaxis(rewards, -1, 0)[:-1]
    v_next = jnp.moveaxis(values, -1, 0)[1:]
    lam = jnp.moveaxis(lambdas, -1, 0)[:-1]
    g = jnp.moveaxis(gamma, -1, 0)[:-1]
    last = jnp.moveaxis(values, -1, 0)[-1]

    def body(g_next, x):
        r_t, v_t1, lam_t, gamma_t = x
        g_t = r_t + gamma_t * ((1 - lam_t) * v_t1 + lam_t * g_next)
        return g_t, g_t

    _, out = jax.lax.scan(body, last, (r, v_next, lam, g), reverse=True)
    out = jnp.concatenate([out, last[None]], axis=0)
    return jnp.moveaxis(out, 0, -1)


class NormState(struct.PyTreeNode):
    """Running 5th/95th-percentile range (EMA, the first batch copied): TD-MPC2's Q scale. Scalars float32 []."""

    low: jax.Array
    high: jax.Array
    initialised: jax.Array  # bool []: the first update copies the batch statistics

    @classmethod
    def create(cls) -> NormState:
        return cls(jnp.float32(0.0), jnp.float32(1.0), jnp.bool_(False))


def update_norm(norm_state: NormState, x, rate: float = 0.01, update: bool = True) -> NormState:
    """EMA of the 5th and 95th percentiles of x (all elements); no-op when update is False."""
    if not update:
        return norm_state
    x = jax.lax.stop_gradient(x)
    lo, hi = jnp.percentile(x, 5.0), jnp.percentile(x, 95.0)
    init = norm_state.initialised
    new_lo = jnp.where(init, (1 - rate) * norm_state.low + rate * lo, lo)
    new_hi = jnp.where(init, (1 - rate) * norm_state.high + rate * hi, hi)
    return NormState(new_lo.astype(jnp.float32), new_hi.astype(jnp.float32), jnp.bool_(True))


class RunningScale(struct.PyTreeNode):
    """EMA of a batch's 5th percentile (`offset`) and of max(P95 - P5, 1) (`value`), both at one rate.

    The reference code's RunningScale: it starts at offset 0, value 1 and moves towards each batch's
    statistics with `x <- x + rate (batch - x)` (no first-batch copy), so a handful of early,
    unrepresentative batches cannot set the scale. Scalars float32 [].
    """

    offset: jax.Array
    value: jax.Array

    @classmethod
    def create(cls) -> RunningScale:
        return cls(jnp.float32(0.0), jnp.float32(1.0))


def update_scale(scale: RunningScale, x, rate: float) -> RunningScale:
    """One EMA step of `scale` towards the 5th percentile and max(P95 - P5, 1) of all of x."""
    x = jax.lax.stop_gradient(jnp.asarray(x, jnp.float32))
    lo, hi = jnp.percentile(x, 5.0), jnp.percentile(x, 95.0)
    width = jnp.maximum(hi - lo, 1.0)
    return RunningScale(scale.offset + rate * (lo - scale.offset), scale.value + rate * (width - scale.value))


class LambdaScales(struct.PyTreeNode):
    """The two running scales that normalise the λ_t gate, and which one is in force.

    ucb: of UCB = μ + β σ; spread: of the critics' relative spread 1 + σ / |μ|. The reference gates
    λ_t by the relative spread until an evaluation's mean return exceeds a threshold (`ucb_on`
    becomes True, and stays), then by UCB: before the critics know any return, their UCB is noise
    around a flat value, while their relative disagreement already says where they are unsure.
    Both scales are updated from the critics on the real (posterior) states of each update's batch.
    """

    ucb: RunningScale
    spread: RunningScale
    ucb_on: jax.Array  # bool []

    @classmethod
    def create(cls) -> LambdaScales:
        return cls(RunningScale.create(), RunningScale.create(), jnp.bool_(False))


def ensemble_population_moments(values_ens) -> tuple[jax.Array, jax.Array]:
    """Mean and population std (ddof 0, as the reference) over the leading ensemble axis E."""
    mu = jnp.mean(values_ens, axis=0)
    return mu, jnp.sqrt(jnp.mean((values_ens - mu) ** 2, axis=0))


def gate_signals(values_ens, beta: float) -> tuple[jax.Array, jax.Array]:
    """(UCB μ + β σ, relative spread 1 + σ / (|μ| + 1e-6)) of an ensemble [E, ...], both [...]."""
    mu, sigma = ensemble_population_moments(jax.lax.stop_gradient(values_ens))
    return mu + beta * sigma, 1.0 + sigma / (jnp.abs(mu) + 1e-6)


def update_lambda_scales(scales: LambdaScales, values_ens, beta: float, rate: float) -> LambdaScales:
    """Both running scales updated with the gate signals of values_ens [E, ...] (real states)."""
    ucb, spread = gate_signals(values_ens, beta)
    return scales.replace(ucb=update_scale(scales.ucb, ucb, rate), spread=update_scale(scales.spread, spread, rate))


def lambda_map(norm, lam_min: float, lam_max: float, schedule: str = "sigmoid", centre=0.5, slope=10.0):
    """λ_t from the normalised gate signal: high norm (uncertain, valuable) -> small λ.

    sigmoid (reference code): max(λ_max (1 - sigmoid(slope (norm - centre))), λ_min);
    linear (the paper's equation): λ_max - (λ_max - λ_min) clip(norm, 0, 1).
    """
    if schedule == "sigmoid":
        return jnp.maximum(lam_max * (1.0 - jax.nn.sigmoid(slope * (norm - centre))), lam_min)
    if schedule == "linear":
        return lam_max - (lam_max - lam_min) * jnp.clip(norm, 0.0, 1.0)
    raise ValueError(f"lambda_schedule must be 'linear' or 'sigmoid', got {schedule!r}")


def gate_norm(values_ens, beta: float, scales: LambdaScales) -> jax.Array:
    """norm = (x - offset) / (value + 1e-6) [...] of the gate signal in force (UCB once
    `scales.ucb_on`, else the relative spread) over an ensemble [E, ...]; scales not updated."""
    ucb, spread = gate_signals(values_ens, beta)
    norm_ucb = (ucb - scales.ucb.offset) / (scales.ucb.value + 1e-6)
    norm_spread = (spread - scales.spread.offset) / (scales.spread.value + 1e-6)
    return jnp.where(scales.ucb_on, norm_ucb, norm_spread)


def ucb_lambdas(
    values_ens,
    beta: float,
    lam_min: float,
    lam_max: float,
    scales: LambdaScales,
    schedule: str = "sigmoid",
) -> tuple[jax.Array, jax.Array]:
    """(λ_t [...] in [lam_min, lam_max], the gate norm [...]) from an ensemble of values [E, ...]
    (reference code).

    The map of `gate_norm`: with flat critics (early training) x sits near the scale's offset and
    λ_t near λ_max: look far ahead until the critics have something to say.
    """
    norm = gate_norm(values_ens, beta, scales)
    return lambda_map(norm, lam_min, lam_max, schedule), norm


def fixed_lambdas(like, lam: float) -> jax.Array:
    """The fixed-λ ablation: λ_t ≡ lam."""
    return jnp.full(like.shape, lam, like.dtype)
