"""The shared return of ELVIS: a λ-return with a time-varying, UCB-gated λ_t (paper Eq. 10-12).

    G_t     = r_t + γ ((1 - λ_t) μ_{t+1} + λ_t G_{t+1}),     G_{T-1} = μ_{T-1}
    λ_t     = λ_max - (λ_max - λ_min) · norm(UCB(s_t)),       UCB = μ + β σ  (σ: unbiased std)

The same `G` is the critics' TD target, the actor's objective, and the planner's score.
`norm` is a running statistic of UCB over recent imagined rollouts (EMA of its 5th and 95th
percentiles), mapping UCB to [0, 1] either linearly (the paper's equation) or through a sigmoid
(centre 0.5, slope 10, as the public reference code does).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


def lambda_return(rewards, values, lambdas, discount) -> jax.Array:
    """λ-return over the last axis.

    rewards, values, lambdas: [..., T]; discount: scalar or [..., T] (γ, times continue flags).
    Returns G [..., T] with G_{T-1} = values_{T-1} and
    G_t = r_t + γ_t ((1 - λ_t) v_{t+1} + λ_t G_{t+1}).
    """
    rewards = jnp.asarray(rewards)
    values = jnp.asarray(values, rewards.dtype)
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


@struct.dataclass
class NormState:
    """Running 5th/95th-percentile range of UCB values (EMA). Scalars float32 []."""

    low: jax.Array
    high: jax.Array
    initialised: jax.Array  # bool []: the first update copies the batch statistics

    @classmethod
    def create(cls) -> NormState:
        return cls(jnp.float32(0.0), jnp.float32(1.0), jnp.bool_(False))


def ensemble_moments(values_ens) -> tuple[jax.Array, jax.Array]:
    """Mean and unbiased std over the leading ensemble axis E (needs E >= 2 for σ)."""
    mu = jnp.mean(values_ens, axis=0)
    e = values_ens.shape[0]
    if e < 2:
        return mu, jnp.zeros_like(mu)
    sigma = jnp.sqrt(jnp.sum((values_ens - mu) ** 2, axis=0) / (e - 1))
    return mu, sigma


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


def normalise(norm_state: NormState, x, schedule: str = "linear", centre=0.5, slope=10.0, location=None):
    """Maps x to [0, 1]: z = clip(0.5 + (x - location) / (high - low), 0, 1), then the schedule.

    The width comes from the running 5..95 percentile range. `location` (the value mapped to 0.5)
    defaults to the range's midpoint, which makes z = (x - low) / (high - low); `ucb_lambdas` passes
    the current batch's median instead (see there). `sigmoid` squashes z around `centre` with `slope`.
    """
    scale = jnp.maximum(norm_state.high - norm_state.low, 1e-6)
    mid = (norm_state.high + norm_state.low) / 2 if location is None else location
    z = jnp.clip(0.5 + (x - mid) / scale, 0.0, 1.0)
    if schedule == "linear":
        return z
    if schedule == "sigmoid":
        return jax.nn.sigmoid(slope * (z - centre))
    raise ValueError(f"lambda_schedule must be 'linear' or 'sigmoid', got {schedule!r}")


def ucb_lambdas(
    values_ens,
    beta: float,
    lam_min: float,
    lam_max: float,
    norm_state: NormState,
    schedule: str = "linear",
    rate: float = 0.01,
    update: bool = True,
) -> tuple[jax.Array, NormState]:
    """λ_t from an ensemble of values [E, ..., T]: high UCB -> small λ (bootstrap sooner).

    The running normaliser is updated with this batch first (when `update`) and gives the width of
    the map to [0, 1]; its centre is this batch's median UCB. Why not the running range's own
    position: values drift as the critics learn, faster than a rate-0.01 EMA follows, while their
    spread across states stays small; a lagging window then puts every UCB above its top, clips
    norm to 1 and pins every λ at lam_min (measured: mean λ 0.106 over a whole CPU run). Centring
    on the batch keeps "high UCB" relative to the states being compared (the imagined batch, or
    the planner's candidates). Returns (lambdas [..., T] in [lam_min, lam_max], new norm_state).
    """
    if not 0.0 <= lam_min <= lam_max <= 1.0:
        raise ValueError(f"need 0 <= lam_min <= lam_max <= 1, got {lam_min}, {lam_max}")
    mu, sigma = ensemble_moments(values_ens)
    ucb = jax.lax.stop_gradient(mu + beta * sigma)
    norm_state = update_norm(norm_state, ucb, rate, update)
    location = jnp.median(ucb)
    lambdas = lam_max - (lam_max - lam_min) * normalise(norm_state, ucb, schedule, location=location)
    return lambdas, norm_state


def fixed_lambdas(like, lam: float) -> jax.Array:
    """The fixed-λ ablation: λ_t ≡ lam."""
    return jnp.full(like.shape, lam, like.dtype)
