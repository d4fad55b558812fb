"""Building blocks (flax.linen): MLPs, the pixel encoder/decoder, a LayerNorm GRU, and the
symlog two-hot distribution used for rewards and values (DreamerV3).

Every module takes `dtype` (compute) and keeps float32 parameters, so bfloat16 compute is a switch.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import linen as nn

from elvis_mjx.config.sections import TWO_HOT_SPACES


def symlog(x):
    return jnp.sign(x) * jnp.log1p(jnp.abs(x))


def symexp(x):
    return jnp.sign(x) * jnp.expm1(jnp.abs(x))


class TwoHot:
    """Categorical over fixed bins, equally spaced over [-limit, limit] in symlog space; `mean`
    decodes, `loss` is two-hot cross-entropy. `space` is where a value sits between its two bins
    and where the mean is taken: "symlog" (the reference's and TD-MPC2's: symexp of the mean
    symlog bin) or "raw" (DreamerV3's symexp_twohot: the bins symexp'd, a value linear between
    them, the mean of the raw bins, which a spread prediction does not bias low)."""

    def __init__(self, num_bins: int = 255, limit: float = 20.0, space: str = "symlog"):
        if space not in TWO_HOT_SPACES:
            raise ValueError(f"two-hot space must be one of {', '.join(TWO_HOT_SPACES)}, got {space!r}")
        self.space = space
        bins = np.linspace(-limit, limit, num_bins)
        self.bins = jnp.asarray(bins if space == "symlog" else np.sign(bins) * np.expm1(np.abs(bins)), jnp.float32)

    def _encode(self, x):
        x = x.astype(jnp.float32)
        return symlog(x) if self.space == "symlog" else x

    def mean(self, logits):
        probs = jax.nn.softmax(logits.astype(jnp.float32), -1)
        if self.space == "symlog":
            return symexp(jnp.sum(probs * self.bins, -1))
        # Bins paired from the middle out: raw bins reach ±5e8, and a left-to-right float32 sum of
        # uniform probabilities over them is far from 0 (DreamerV3 sums them so too).
        pb, n = probs * self.bins, len(self.bins)
        low, mid, high = pb[..., : n // 2], pb[..., n // 2 : n - n // 2], pb[..., n - n // 2 :]
        return mid.sum(-1) + (low[..., ::-1] + high).sum(-1)

    def target(self, x):
        """Two-hot encoding [..., num_bins] of x between its two neighbouring bins (in `space`)."""
        y = jnp.clip(self._encode(x), self.bins[0], self.bins[-1])
        idx = jnp.clip(jnp.searchsorted(self.bins, y, side="right") - 1, 0, len(self.bins) - 2)
        lo, hi = self.bins[idx], self.bins[idx + 1]
        w_hi = jnp.clip((y - lo) / (hi - lo), 0.0, 1.0)
        n = len(self.bins)
        return jax.nn.one_hot(idx, n) * (1 - w_hi)[..., None] + jax.nn.one_hot(idx + 1, n) * w_hi[..., None]

    def loss(self, logits, x):
        """Cross-entropy of logits [..., bins] against two-hot(x) [...]."""
        logp = jax.nn.log_softmax(logits.astype(jnp.float32), -1)
        return -jnp.sum(jax.lax.stop_gradient(self.target(x)) * logp, -1)


def make_norm(kind: str, dtype, name: str | None = None) -> nn.Module:
    """The normalisation of a layer: "layer" (flax's LayerNorm, eps 1e-6) or "rms" (DreamerV3's
    RMSNorm: x / sqrt(mean(x²) + 1e-4) times a scale, no offset)."""
    if kind == "rms":
        return nn.RMSNorm(epsilon=1e-4, dtype=dtype, name=name)
    return nn.LayerNorm(dtype=dtype, name=name)


class MLP(nn.Module):
    """`layers` x (Dense -> norm -> SiLU), then an optional output Dense."""

    hidden: int
    layers: int
    out: int | None = None
    dtype: jnp.dtype = jnp.float32
    out_scale: float = 1.0  # 0.0 initialises the output layer at zero (DreamerV3 heads)
    norm: str = "layer"  # make_norm's kind

    @nn.compact
    def __call__(self, x):
        x = x.astype(self.dtype)
        for _ in range(self.layers):
            x = nn.Dense(self.hidden, dtype=self.dtype, use_bias=False)(x)
            x = make_norm(self.norm, self.dtype)(x)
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


def conv2d(x, kernel, stride: int, padding: str, form: str):
    """NHWC x [N, H, W, C] with an HWIO kernel [k, k, C, F]: the same function as one matrix product
    over the input's k x k patches, gathered by strided slices (form "matmul"), or XLA's convolution
    (any other form: "xla", and "auto" outside a run, i.e. a lone model). Why the first: under vmap
    with per-seed kernels (a multi-seed run) XLA's convolution becomes a grouped one
    (feature_group_count = seeds), which GPUs run slowly, where the matrix product becomes a batched
    one (docs/BENCHMARKS.md, "Seeds in one program")."""
    if form != "matmul":
        dims = ("NHWC", "HWIO", "NHWC")
        return jax.lax.conv_general_dilated(x, kernel, (stride, stride), padding, dimension_numbers=dims)
    k, _, c, f = kernel.shape
    (lo_h, hi_h), (lo_w, hi_w) = jax.lax.padtype_to_pads(x.shape[1:3], (k, k), (stride, stride), padding)
    x = jnp.pad(x, ((0, 0), (lo_h, hi_h), (lo_w, hi_w), (0, 0)))
    out_h, out_w = (x.shape[1] - k) // stride + 1, (x.shape[2] - k) // stride + 1
    taps = [
        x[:, dy : dy + (out_h - 1) * stride + 1 : stride, dx : dx + (out_w - 1) * stride + 1 : stride]
        for dy in range(k)
        for dx in range(k)
    ]
    patches = jnp.stack(taps, -2).reshape(x.shape[0], out_h, out_w, k * k * c)  # (dy, dx, c) as HWIO
    return jnp.einsum("nhwk,kf->nhwf", patches, kernel.reshape(k * k * c, f))


class Conv(nn.Module):
    """flax's `nn.Conv(features, (k, k), strides, padding)` with square kernels: the same parameters
    and initial values, computed by `conv2d` in the given form."""

    features: int
    kernel_size: int
    strides: int = 1
    padding: str = "SAME"
    use_bias: bool = True
    form: str = "xla"
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x):
        k, c = self.kernel_size, x.shape[-1]
        kernel = self.param("kernel", nn.initializers.lecun_normal(), (k, k, c, self.features))
        y = conv2d(x.astype(self.dtype), kernel.astype(self.dtype), self.strides, self.padding, self.form)
        if self.use_bias:
            y = y + self.param("bias", nn.initializers.zeros, (self.features,)).astype(self.dtype)
        return y


DREAMERV3_MULTS = (1, 2, 3, 4, 4)  # DreamerV3's channel multipliers of the CNN depth, one a layer
# Each encoder's layers as (channels / depth, kernel, stride), each through LayerNorm and SiLU.
ENCODER_LAYERS = {
    "strided": ((1, 4, 2), (2, 4, 2), (4, 4, 2), (8, 4, 2)),
    # DreamerV3's `simple` CNN at danijar/dreamerv3 2411f7d (debug_outer: its first layer at stride 1)
    "dreamerv3": tuple((m, 5, 1 if i == 0 else 2) for i, m in enumerate(DREAMERV3_MULTS)),
}


class Encoder(nn.Module):
    """uint8 [..., S, S, 3] -> float [..., (S/16)^2 x the last layer's channels]: the convolutions of
    ENCODER_LAYERS[cnn], each through a norm and SiLU (strided: 8 x depth channels; dreamerv3: 4 x)."""

    depth: int = 32
    dtype: jnp.dtype = jnp.float32
    conv: str = "xla"  # conv2d's form
    cnn: str = "strided"
    norm: str = "layer"  # make_norm's kind

    @nn.compact
    def __call__(self, obs):
        lead = obs.shape[:-3]
        x = obs.reshape((-1,) + obs.shape[-3:]).astype(self.dtype) / 255.0 - 0.5
        for i, (mult, k, stride) in enumerate(ENCODER_LAYERS[self.cnn]):
            # Named as flax names nn.Conv layers: the parameters of the nn.Conv encoder.
            conv = Conv(
                self.depth * mult, k, stride, use_bias=False, form=self.conv, dtype=self.dtype, name=f"Conv_{i}"
            )
            x = make_norm(self.norm, self.dtype)(conv(x))
            x = nn.silu(x)
        return x.reshape(lead + (-1,)).astype(jnp.float32)


# The output phase a in {0, 1} of a k-tap stride-2 transposed convolution (lax.conv_transpose,
# SAME) reads input offset d - 1 (d in {0, 1, 2}) through this tap of its kernel; tap k is a zero.
_PHASE_TAPS = {4: np.array([[0, 4], [2, 1], [4, 3]]), 5: np.array([[1, 0], [3, 2], [5, 4]])}


class UpConv(nn.Module):
    """flax's `nn.ConvTranspose(features, (k, k), strides=2, padding="SAME")` for k = 4 or 5, the same
    parameters and function, computed as one stride-1 3x3 convolution to 4 x features channels (each
    output phase's taps of the kernel, zeros elsewhere) followed by depth-to-space.

    Why: the transposed form's kernel gradient is a convolution over a 2x-dilated input, which XLA
    runs on GPUs as a forward convolution with an image-sized window; here every gradient is a
    stride-1 convolution's (docs/BENCHMARKS.md, "The decoder")."""

    features: int
    use_bias: bool = False
    dtype: jnp.dtype = jnp.float32
    conv: str = "xla"  # conv2d's form
    kernel: int = 4

    @nn.compact
    def __call__(self, x):
        c, f, phases = x.shape[-1], self.features, _PHASE_TAPS[self.kernel]
        kernel = self.param("kernel", nn.initializers.lecun_normal(), (self.kernel, self.kernel, c, f))
        taps = jnp.pad(kernel, ((0, 1), (0, 1), (0, 0), (0, 0)))
        k = taps[phases[:, :, None, None], phases[None, None]]  # [dy, ay, dx, ax, c, f]
        k = k.transpose(0, 2, 4, 1, 3, 5).reshape(3, 3, c, 4 * f).astype(self.dtype)
        z = conv2d(x.astype(self.dtype), k, 1, "SAME", self.conv)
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
    conv: str = "xla"  # conv2d's form
    norm: str = "layer"  # make_norm's kind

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
            x = UpConv(self.depth * mult, dtype=self.dtype, conv=self.conv, name=f"ConvTranspose_{i}")(x)
            x = make_norm(self.norm, self.dtype)(x)
            x = nn.silu(x)
        x = UpConv(3, use_bias=True, dtype=self.dtype, conv=self.conv, name="ConvTranspose_3")(x)
        return x.reshape(lead + x.shape[1:]).astype(jnp.float32)


class DreamerV3Decoder(nn.Module):
    """DreamerV3's image decoder (its `simple` CNN at 2411f7d: block_space = blocks, hidden_stoch,
    debug_outer): the first (S/16) x (S/16) x 4 depth image from the memory through a block layer
    (block g's outputs are its own channels, einops '(g h w c) -> h w (g c)') plus the latent through
    Dense(2 x hidden) -> LayerNorm -> SiLU -> Dense, then LayerNorm and SiLU; 4 transposed 5 x 5
    convolutions at stride 2 to depth x 4, 3, 2, 1 channels, each through LayerNorm and SiLU; a 5 x 5
    stride-1 convolution to 3 channels through a sigmoid. features [..., deter + latents] -> image
    mean [..., S, S, 3] in [-0.5, 0.5] units."""

    depth: int = 16
    image_size: int = 64
    deter: int = 512
    hidden: int = 256
    blocks: int = 8
    dtype: jnp.dtype = jnp.float32
    conv: str = "xla"  # conv2d's form
    norm: str = "layer"  # make_norm's kind

    @nn.compact
    def __call__(self, feat):
        lead, dt, norm = feat.shape[:-1], self.dtype, self.norm
        f = feat.reshape(-1, feat.shape[-1]).astype(dt)
        base, top, g = self.image_size // 16, self.depth * DREAMERV3_MULTS[-1], self.blocks
        units = base * base * top
        x0 = BlockLinear(units, g, dt)(f[:, : self.deter])
        x0 = x0.reshape(-1, g, base, base, top // g).transpose(0, 2, 3, 1, 4).reshape(-1, base, base, top)
        x1 = nn.silu(make_norm(norm, dt)(nn.Dense(2 * self.hidden, dtype=dt)(f[:, self.deter :])))
        x1 = nn.Dense(units, dtype=dt)(x1).reshape(-1, base, base, top)
        x = nn.silu(make_norm(norm, dt)(x0 + x1))
        for mult in reversed(DREAMERV3_MULTS[:-1]):
            x = UpConv(self.depth * mult, kernel=5, dtype=dt, conv=self.conv)(x)
            x = nn.silu(make_norm(norm, dt)(x))
        x = Conv(3, 5, 1, use_bias=True, form=self.conv, dtype=dt)(x)
        return (jax.nn.sigmoid(x.astype(jnp.float32)) - 0.5).reshape(lead + x.shape[1:])


class LayerNormGRU(nn.Module):
    """The reference's GRU: one Dense over [input, h] -> LayerNorm -> reset/candidate/update gates,
    with the update gate biased towards keeping memory (-1)."""

    size: int
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x, h):
        parts = nn.Dense(3 * self.size, dtype=self.dtype, use_bias=False)(
            jnp.concatenate([x, h], -1).astype(self.dtype)
        )
        parts = nn.LayerNorm(dtype=self.dtype)(parts).astype(jnp.float32)
        return _gru_gates(*_gates_by_block(parts, 1, self.size), h)


def _gates_by_block(parts, blocks: int, size: int):
    """(reset, candidate, update) [..., size] from parts [..., 3 size] laid out block by block, each
    block's three gates of its own size / blocks units."""
    gates = parts.reshape(parts.shape[:-1] + (blocks, 3, size // blocks))
    return tuple(gates[..., i, :].reshape(parts.shape[:-1] + (size,)) for i in range(3))


def _gru_gates(reset, cand, update, h):
    reset = jax.nn.sigmoid(reset)
    cand = jnp.tanh(reset * cand)
    update = jax.nn.sigmoid(update - 1.0)
    return update * cand + (1 - update) * h


class BlockLinear(nn.Module):
    """`groups` independent Dense layers, the g-th from the g-th equal part of the input's last axis
    to the g-th part of the output's (block-diagonal weights), with a bias. Initialised with the
    whole input's fan-in, as DreamerV3's BlockLinear (block_fans false)."""

    features: int
    groups: int
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x):
        g, lead = self.groups, x.shape[:-1]
        shape = (g, x.shape[-1] // g, self.features // g)
        init = nn.initializers.variance_scaling(1.0 / g, "fan_in", "truncated_normal", -2, -1, (0,))
        kernel = self.param("kernel", init, shape)
        bias = self.param("bias", nn.initializers.zeros, (self.features,))
        y = jnp.einsum("...gi,gio->...go", x.reshape(lead + shape[:2]).astype(self.dtype), kernel.astype(self.dtype))
        return y.reshape(lead + (self.features,)) + bias.astype(self.dtype)


class BlockGRU(nn.Module):
    """DreamerV3's blockgru: the memory h [D] in `blocks` equal parts. The previous memory, the
    latent sample and the action each pass a Dense -> LayerNorm -> SiLU of `hidden` units; each
    block reads [its own part of h, those 3 x hidden shared features] through a hidden block layer
    (D / blocks units a block, LayerNorm over all D, SiLU) and a gate layer (3 D / blocks a block),
    whose reset, candidate and update gates update its own part."""

    size: int
    hidden: int
    blocks: int
    dtype: jnp.dtype = jnp.float32
    norm: str = "layer"  # make_norm's kind

    @nn.compact
    def __call__(self, h, stoch, action):
        g, lead, dt = self.blocks, h.shape[:-1], self.dtype

        def dense(x, name):
            x = nn.Dense(self.hidden, dtype=dt, use_bias=False, name=name)(x.astype(dt))
            return nn.silu(make_norm(self.norm, dt, name + "_norm")(x))

        shared = jnp.concatenate([dense(h, "in_deter"), dense(stoch, "in_stoch"), dense(action, "in_action")], -1)
        x = jnp.concatenate(
            [
                h.reshape(lead + (g, -1)).astype(dt),
                jnp.broadcast_to(shared[..., None, :], lead + (g, shared.shape[-1])),
            ],
            -1,
        )
        x = BlockLinear(self.size, g, dt, name="hidden")(x.reshape(lead + (-1,)))
        x = nn.silu(make_norm(self.norm, dt, "hidden_norm")(x))
        parts = BlockLinear(3 * self.size, g, dt, name="gates")(x).astype(jnp.float32)
        return _gru_gates(*_gates_by_block(parts, g, self.size), h)
