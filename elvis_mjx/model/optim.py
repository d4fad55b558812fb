"""The learners' optimisers: Adam with a global-norm clip (the ELVIS reference's) or LaProp with
adaptive gradient clipping (DreamerV3's, danijar/dreamerv3 `embodied/jax/opt.py`).

    opt = make_optimizer("laprop", lr=4e-5, eps=1e-20, clip=0.3, warmup=1000)

LaProp normalises each gradient by the running RMS of past gradients *before* the momentum, where
Adam normalises the momentum: u = m_hat, m = EMA_b1(g / (sqrt(v_hat) + eps)), v = EMA_b2(g²), both
bias-corrected. Adaptive gradient clipping scales each parameter tensor's gradient down to at most
`clip` times that tensor's norm (at least 1e-3): ||g|| <= clip * max(||w||, 1e-3). It is per
tensor, unlike optax's unit-wise `adaptive_grad_clip`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

from elvis_mjx.config.sections import OPTIMIZERS


def clip_by_agc(clip: float, pmin: float = 1e-3) -> optax.GradientTransformation:
    """Each tensor's gradient scaled to norm <= clip * max(||param||, pmin)."""

    def update(updates, state, params=None):
        def one(u, p):
            upper = clip * jnp.maximum(pmin, jnp.linalg.norm(p.ravel()))
            return u / jnp.maximum(1.0, jnp.linalg.norm(u.ravel()) / upper)

        return jax.tree.map(one, updates, params), state

    return optax.GradientTransformation(lambda params: optax.EmptyState(), update)


def scale_by_laprop(b1: float = 0.9, b2: float = 0.999, eps: float = 1e-20) -> optax.GradientTransformation:
    """g / (sqrt(v_hat) + eps), then a bias-corrected momentum of that."""

    def init(params):
        zeros = lambda: jax.tree.map(lambda p: jnp.zeros_like(p, jnp.float32), params)
        return optax.ScaleByAdamState(count=jnp.zeros([], jnp.int32), mu=zeros(), nu=zeros())

    def update(updates, state, params=None):
        count = optax.safe_int32_increment(state.count)
        nu = jax.tree.map(lambda v, g: b2 * v + (1 - b2) * g * g, state.nu, updates)
        t = count.astype(jnp.float32)
        scaled = jax.tree.map(lambda g, v: g / (jnp.sqrt(v / (1 - b2**t)) + eps), updates, nu)
        mu = jax.tree.map(lambda m, s: b1 * m + (1 - b1) * s, state.mu, scaled)
        return jax.tree.map(lambda m: m / (1 - b1**t), mu), optax.ScaleByAdamState(count, mu, nu)

    return optax.GradientTransformation(init, update)


def make_optimizer(kind: str, lr: float, eps: float, clip: float, warmup: int = 0) -> optax.GradientTransformation:
    """adam: global-norm clip `clip`, then Adam. laprop: AGC with ratio `clip`, then LaProp.
    `warmup` > 0 ramps the learning rate linearly from 0 over that many updates."""
    if kind not in OPTIMIZERS:
        raise ValueError(f"optimizer must be one of {', '.join(OPTIMIZERS)}, got {kind!r}")
    rate = optax.linear_schedule(0.0, lr, warmup) if warmup > 0 else lr
    if kind == "adam":
        return optax.chain(optax.clip_by_global_norm(clip), optax.adam(rate, eps=eps))
    return optax.chain(clip_by_agc(clip), scale_by_laprop(eps=eps), optax.scale_by_learning_rate(rate))
