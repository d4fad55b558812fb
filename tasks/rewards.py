"""A JAX port of `dm_control.utils.rewards.tolerance` (same sigmoids, same edge cases)."""

from __future__ import annotations

import math

import jax.numpy as jnp

_SIGMOIDS = (
    "gaussian",
    "hyperbolic",
    "long_tail",
    "reciprocal",
    "cosine",
    "linear",
    "quadratic",
    "tanh_squared",
)


def _sigmoid(x: jnp.ndarray, value_at_1: float, kind: str) -> jnp.ndarray:
    """Maps distance-from-bounds x (in units of margin) to (0, 1], equal to value_at_1 at x = 1."""
    if kind in ("cosine", "linear", "quadratic"):
        if not 0 <= value_at_1 < 1:
            raise ValueError(f"value_at_1 must be in [0, 1) for {kind}, got {value_at_1}")
    elif not 0 < value_at_1 < 1:
        raise ValueError(f"value_at_1 must be in (0, 1) for {kind}, got {value_at_1}")
    if kind == "gaussian":
        scale = math.sqrt(-2 * math.log(value_at_1))
        return jnp.exp(-0.5 * (x * scale) ** 2)
    if kind == "hyperbolic":
        scale = math.acosh(1 / value_at_1)
        return 1 / jnp.cosh(x * scale)
    if kind == "long_tail":
        scale = math.sqrt(1 / value_at_1 - 1)
        return 1 / ((x * scale) ** 2 + 1)
    if kind == "reciprocal":
        scale = 1 / value_at_1 - 1
        return 1 / (jnp.abs(x) * scale + 1)
    if kind == "cosine":
        scale = math.acos(2 * value_at_1 - 1) / math.pi
        sx = x * scale
        return jnp.where(jnp.abs(sx) < 1, (1 + jnp.cos(jnp.pi * sx)) / 2, 0.0)
    if kind == "linear":
        sx = x * (1 - value_at_1)
        return jnp.where(jnp.abs(sx) < 1, 1 - sx, 0.0)
    if kind == "quadratic":
        sx = x * math.sqrt(1 - value_at_1)
        return jnp.where(jnp.abs(sx) < 1, 1 - sx**2, 0.0)
    if kind == "tanh_squared":
        scale = math.atanh(math.sqrt(1 - value_at_1))
        return 1 - jnp.tanh(x * scale) ** 2
    raise ValueError(f"unknown sigmoid {kind!r}; valid: {_SIGMOIDS}")


def tolerance(
    x,
    bounds: tuple[float, float] = (0.0, 0.0),
    margin: float = 0.0,
    sigmoid: str = "gaussian",
    value_at_margin: float = 0.1,
) -> jnp.ndarray:
    """1 inside `bounds`, decaying by `sigmoid` over `margin` outside them (as dm_control)."""
    lower, upper = bounds
    if lower > upper:
        raise ValueError("lower bound must be <= upper bound")
    if margin < 0:
        raise ValueError("margin must be non-negative")
    x = jnp.asarray(x)
    in_bounds = (lower <= x) & (x <= upper)
    if margin == 0:
        return jnp.where(in_bounds, 1.0, 0.0)
    # Both branches are finite for finite x; the unselected one may hold inf, which `where` drops.
    d = jnp.where(x < lower, lower - x, x - upper) / margin
    d = jnp.where(in_bounds, 0.0, d)
    return jnp.where(in_bounds, 1.0, _sigmoid(d, value_at_margin, sigmoid))
