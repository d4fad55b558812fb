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


# The output phase a in {0, 1} of a 4-tap stride-2 transposed convolution reads input offset d - 1
# (d in {0, 1, 2}) through this tap of its kernel; tap 4 is a zero.
_PHASE_TAPS = np.array([[0, 4], [2, 1], [4, 3]])


class UpConv(nn.Module):
    """flax's `nn.ConvTranspose(features, (4, 4), strides=2, padding="SAME")`, the same parameters
    and function, computed as one stride-1 3x3 convolution to 4 x features channels (each output
    phase's 2 x 2 taps of the kernel, zeros elsewhere) followed by depth-to-space.

    Why: the transposed form's kernel gradient is a convolution over a 2x-dilated input, which XLA
    runs on GPUs as a forward convolution with an image-sized window; here every gradient is a
    stride-1 convolution's (docs/BENCHMARKS.md, "The decoder")."""

    features: int
    use_bias: bool = False
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x):
        c, f = x.shape[-1], self.features
        kernel = self.param("kernel", nn.initializers.lecun_normal(), (4, 4, c, f))
        taps = jnp.pad(kernel, ((0, 1), (0, 1), (0, 0), (0, 0)))
        k = taps[_PHASE_TAPS[:, :, None, None], _PHASE_TAPS[None, None]]  # [dy, ay, dx, ax, c, f]
        k = k.transpose(0, 2, 4, 1, 3, 5).reshape(3, 3, c, 4 * f).astype(self.dtype)
        z = jax.lax.conv_general_dilated(
            x.astype(self.dtype), k, (1, 1), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC")
        )
        n, h, w, _ = z.shape
        z = z.reshape(n, h, w, 2, 2, f).transpose(0, 1, 3, 2, 4, 5).reshape(n, 2 * h, 2 * w, f)
        if self.use_bias:
            z = z + self.param("bias", nn.initializers.zeros, (f,)).astype(self.dtype)
        return z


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
        # Named as flax names ConvTranspose layers, so that parameters and their initial values
        # are those of the transposed-convolution decoder.
        for i, mult in enumerate((4, 2, 1)):
            x = UpConv(self.depth * mult, dtype=self.dtype, name=f"ConvTranspose_{i}")(x)
            x = nn.LayerNorm(dtype=self.dtype)(x)
            x = nn.silu(x)
        x = UpConv(3, use_bias=True, dtype=self.dtype, name="ConvTranspose_3")(x)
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
