"""Building blocks (flax.linen): MLPs, the pixel encoder/decoder, a LayerNorm GRU, and the
symlog two-hot distribution used for rewards and values (DreamerV3).

Every module takes `dtype` (compute) and keeps float32 parameters, so bfloat16 compute is a switch.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import linen as nn


def symlog(x):
    return jnp.sign(x) * jnp.log1p(jnp.abs(x))


def symexp(x):
    return jnp.sign(x) * jnp.expm1(jnp.abs(x))


class TwoHot:
    """Categorical over fixed bins in symlog space; `mean` decodes, `loss` is two-hot CE."""

    def __init__(self, num_bins: int = 255, limit: float = 20.0):
        self.bins = jnp.asarray(np.linspace(-limit, limit, num_bins), jnp.float32)

    def mean(self, logits):
        probs = jax.nn.softmax(logits.astype(jnp.float32), -1)
        return symexp(jnp.sum(probs * self.bins, -1))

    def target(self, x):
        """Two-hot encoding [..., num_bins] of symlog(x) between its two neighbouring bins."""
        y = jnp.clip(symlog(x.astype(jnp.float32)), self.bins[0], self.bins[-1])
        idx = jnp.clip(jnp.searchsorted(self.bins, y, side="right") - 1, 0, len(self.bins) - 2)
        lo, hi = self.bins[idx], self.bins[idx + 1]
        w_hi = jnp.clip((y - lo) / (hi - lo), 0.0, 1.0)
        n = len(self.bins)
        return jax.nn.one_hot(idx, n) * (1 - w_hi)[..., None] + jax.nn.one_hot(idx + 1, n) * w_hi[..., None]

    def loss(self, logits, x):
        """Cross-entropy of logits [..., bins] against two-hot(x) [...]."""
        logp = jax.nn.log_softmax(logits.astype(jnp.float32), -1)
        return -jnp.sum(jax.lax.stop_gradient(self.target(x)) * logp, -1)


class MLP(nn.Module):
    """`layers` x (Dense -> LayerNorm -> SiLU), then an optional output Dense."""

    hidden: int
    layers: int
    out: int | None = None
    dtype: jnp.dtype = jnp.float32
    out_scale: float = 1.0  # 0.0 initialises the output layer at zero (DreamerV3 heads)

    @nn.compact
    def __call__(self, x):
        x = x.astype(self.dtype)
        for _ in range(self.layers):
            x = nn.Dense(self.hidden, dtype=self.dtype, use_bias=False)(x)
            x = nn.LayerNorm(dtype=self.dtype)(x)
            x = nn.silu(x)
        if self.out is not None:
            init = (
                nn.initializers.zeros
                if self.out_scale == 0.0
                else nn.initializers.variance_scaling(self.out_scale, "fan_avg", "uniform")
            )
            x = nn.Dense(self.out, dtype=self.dtype, kernel_init=init)(x)
        return x.astype(jnp.float32)


def ensemble(module: type[nn.Module], size: int):
    """`size` independent copies of `module` (stacked params, one call): outputs gain a leading
    axis [size, ...]; every copy sees the same inputs."""
    return nn.vmap(
        module,
        variable_axes={"params": 0},
        split_rngs={"params": True},
        in_axes=None,
        out_axes=0,
        axis_size=size,
    )


class Encoder(nn.Module):
    """uint8 [..., S, S, 3] -> float [..., (S/16)^2 * 8 * depth] (4 stride-2 convs, LayerNorm, SiLU; S: 64)."""

    depth: int = 32
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, obs):
        lead = obs.shape[:-3]
        x = obs.reshape((-1,) + obs.shape[-3:]).astype(self.dtype) / 255.0 - 0.5
        for mult in (1, 2, 4, 8):
            x = nn.Conv(
                self.depth * mult,
                (4, 4),
                strides=2,
                padding="SAME",
                dtype=self.dtype,
                use_bias=False,
            )(x)
            x = nn.LayerNorm(dtype=self.dtype)(x)
            x = nn.silu(x)
        return x.reshape(lead + (-1,)).astype(jnp.float32)


class Decoder(nn.Module):
    """features [..., F] -> image mean [..., S, S, 3] in [-0.5, 0.5] units (pixels/255 - 0.5; S = image_size)."""

    depth: int = 32
    image_size: int = 64
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, feat):
        lead = feat.shape[:-1]
        base = self.image_size // 16
        x = nn.Dense(base * base * self.depth * 8, dtype=self.dtype)(
            feat.reshape(-1, feat.shape[-1]).astype(self.dtype)
        )
        x = x.reshape(-1, base, base, self.depth * 8)
        for mult in (4, 2, 1):
            x = nn.ConvTranspose(
                self.depth * mult,
                (4, 4),
                strides=(2, 2),
                padding="SAME",
                dtype=self.dtype,
                use_bias=False,
            )(x)
            x = nn.LayerNorm(dtype=self.dtype)(x)
            x = nn.silu(x)
        x = nn.ConvTranspose(3, (4, 4), strides=(2, 2), padding="SAME", dtype=self.dtype)(x)
        return x.reshape(lead + x.shape[1:]).astype(jnp.float32)


class LayerNormGRU(nn.Module):
    """DreamerV3's GRU: one Dense over [input, h] -> LayerNorm -> reset/candidate/update gates,
    with the update gate biased towards keeping memory (-1)."""

    size: int
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x, h):
        parts = nn.Dense(3 * self.size, dtype=self.dtype, use_bias=False)(
            jnp.concatenate([x, h], -1).astype(self.dtype)
        )
        parts = nn.LayerNorm(dtype=self.dtype)(parts).astype(jnp.float32)
        reset, cand, update = jnp.split(parts, 3, -1)
        reset = jax.nn.sigmoid(reset)
        cand = jnp.tanh(reset * cand)
        update = jax.nn.sigmoid(update - 1.0)
        return update * cand + (1 - update) * h
