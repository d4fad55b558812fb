"""The decoder's forward + backward (gradients for its input and every parameter), as the update
needs it, in two forms of one function: flax's `nn.ConvTranspose` layers, and `UpConv` (one stride-1
3x3 convolution per layer and a depth-to-space; elvis_mjx/model/networks.py), which the decoder uses.

    python bench/decoder.py                                   # 1,024 frames of 64 x 64 (16 x 64), depth 16
    python bench/decoder.py --frames 4096 --dtypes float32 bfloat16
    python bench/decoder.py --frames 256 --size 16 --depth 8  # the learning test's sizes

Both forms are checked against each other first (gradients to 1e-4 of their norm); each time is the
best of 5 calls, in milliseconds.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from flax import linen as nn  # noqa: E402

from bench.common import print_table, save, timed  # noqa: E402
from elvis_mjx.model.networks import Decoder  # noqa: E402


class TransposedDecoder(Decoder):
    """The decoder with flax's transposed convolutions (the form `UpConv` replaced)."""

    @nn.compact
    def __call__(self, feat):
        base = self.image_size // 16
        x = nn.Dense(base * base * self.depth * 8, dtype=self.dtype)(feat.astype(self.dtype))
        x = x.reshape(-1, base, base, self.depth * 8)
        for mult in (4, 2, 1):
            x = nn.ConvTranspose(
                self.depth * mult, (4, 4), strides=(2, 2), padding="SAME", dtype=self.dtype, use_bias=False
            )(x)
            x = nn.silu(nn.LayerNorm(dtype=self.dtype)(x))
        return nn.ConvTranspose(3, (4, 4), strides=(2, 2), padding="SAME", dtype=self.dtype)(x).astype(jnp.float32)


def fwd_bwd(module):
    def both(params, feat, target):
        loss = lambda p, f: jnp.mean((module.apply(p, f) - target) ** 2)
        return jax.grad(loss, (0, 1))(params, feat)

    return jax.jit(both)


def measure(frames: int, size: int, depth: int, dtype: str, feat_size: int = 1280) -> list:
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    feat = jax.random.normal(keys[0], (frames, feat_size))
    target = jax.random.uniform(keys[1], (frames, size, size, 3), minval=-0.5, maxval=0.5)
    forms = {
        name: cls(depth, size, jnp.dtype(dtype))
        for name, cls in (("ConvTranspose", TransposedDecoder), ("UpConv", Decoder))
    }
    params = forms["UpConv"].init(keys[2], feat)
    row = [frames, f"{size}x{size}", depth, dtype]
    for module in forms.values():
        row.append(1000 * timed(fwd_bwd(module), params, feat, target, repeats=5)[1])
    # The check at highest precision: a GPU's default float32 matmuls and convolutions round to TF32.
    with jax.default_matmul_precision("highest"):
        grads = [fwd_bwd(module)(params, feat, target) for module in forms.values()]
    tol = 1e-4 if dtype == "float32" else 1e-1  # bfloat16 keeps ~3 digits; a wrong form is off by O(1)
    for a, b in zip(*map(jax.tree.leaves, grads), strict=True):
        err = float(jnp.linalg.norm(a - b) / jnp.linalg.norm(b))
        assert err < tol, f"the two forms' gradients differ by {err:.2e}"
    return [*row, row[-2] / row[-1]]


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, nargs="*", default=[1024], help="images per call (batch x sequence)")
    p.add_argument("--size", type=int, default=64, help="image side")
    p.add_argument("--depth", type=int, default=16, help="wm.depth (the default preset's 16)")
    p.add_argument("--dtypes", nargs="*", default=["float32"])
    a = p.parse_args()
    rows = [measure(n, a.size, a.depth, dt) for n in a.frames for dt in a.dtypes]
    header = ["frames", "image", "depth", "dtype", "ConvTranspose ms", "UpConv ms", "speed-up"]
    save("decoder", print_table("Decoder forward + backward", header, rows), rows, header)


if __name__ == "__main__":
    main()
