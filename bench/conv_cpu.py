"""Would matmul-form convolutions speed the CPU update? The world model's 4 x 4 stride-2 convolutions
(encoder) and transposed convolutions (decoder), timed on this machine as XLA lowers them
(`lax.conv_general_dilated` / `lax.conv_transpose`, what flax's `nn.Conv` / `nn.ConvTranspose` call)
against the same maps written as patches and one matmul.

    python bench/conv_cpu.py                           # the learning test's sizes: 256 frames of 32 x 32, depth 8
    python bench/conv_cpu.py --frames 64 --size 64 --depth 16
    python bench/conv_cpu.py --in-scan                 # one kernel gradient: a call, in a lax.scan, unrolled

Both forms are checked against each other first (to 1e-4); each time is the best of 5 calls. "fwd"
is the map alone, "fwd+bwd" the map and its vector-Jacobian product for the input and the kernel, as
an update needs them. The matmul forms: the convolution gathers its 16 taps as strided slices and
multiplies once; the transposed one is that convolution's linear transpose (flax's ConvTranspose,
`transpose_kernel=False`, equals the transpose of a stride-2 convolution with the kernel flipped and
its in/out axes swapped).
"""

from __future__ import annotations

import argparse
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax import lax  # noqa: E402

from bench.common import timed  # noqa: E402

DIMS = ("NHWC", "HWIO", "NHWC")


def conv_lax(x, k):
    return lax.conv_general_dilated(x, k, (2, 2), "SAME", dimension_numbers=DIMS)


def conv_transpose_lax(x, k):
    return lax.conv_transpose(x, k, (2, 2), "SAME", dimension_numbers=DIMS)


def conv_matmul(x, k):
    """[N, H, W, C] -> [N, H/2, W/2, F]: 'SAME' pads one pixel each side for a 4-tap stride-2 window."""
    n, h, w, c = x.shape
    oh, ow = h // 2, w // 2
    xp = jnp.pad(x, ((0, 0), (1, 1), (1, 1), (0, 0)))
    taps = [xp[:, i : i + 2 * oh : 2, j : j + 2 * ow : 2, :] for i in range(4) for j in range(4)]
    cols = jnp.concatenate(taps, -1).reshape(n * oh * ow, 16 * c)  # (tap row, tap col, channel): HWIO order
    return (cols @ k.reshape(16 * c, -1)).reshape(n, oh, ow, -1)


def conv_transpose_matmul(x, k):
    """[N, H, W, C] -> [N, 2H, 2W, F], flax's ConvTranspose((4, 4), strides 2, 'SAME') with kernel k [4, 4, C, F]."""
    n, h, w, _ = x.shape
    flipped = k[::-1, ::-1].swapaxes(2, 3)
    out = jax.ShapeDtypeStruct((n, 2 * h, 2 * w, k.shape[-1]), x.dtype)
    return jax.linear_transpose(lambda y: conv_matmul(y, flipped), out)(x)[0]


def ms(f, *args, repeats: int = 5) -> float:
    """The best of `repeats` calls of jitted `f`, after compiling, in milliseconds."""
    return 1000 * timed(jax.jit(f), *args, repeats=repeats)[1]


def fwd_bwd(fn):
    def both(x, k, g):
        y, vjp = jax.vjp(fn, x, k)
        return y, vjp(g)

    return both


def in_scan(frames: int, size: int, depth: int, trips: int = 10) -> None:
    """The kernel gradient of the second encoder convolution, per trip: jitted alone, as the body of a
    `lax.scan` of `trips` (as bench/model.py and `--train.update-placement scan` run updates), and that
    scan unrolled. On XLA:CPU the rolled loop is the slow one (jax-ml/jax#12868)."""
    x = jax.random.normal(jax.random.PRNGKey(0), (frames, size // 2, size // 2, depth))
    k = 0.1 * jax.random.normal(jax.random.PRNGKey(1), (4, 4, depth, 2 * depth))
    grad_k = jax.grad(lambda k: jnp.sum(jnp.sin(conv_lax(x, k))))

    def steps(unroll: int):
        return lambda k: lax.scan(lambda c, _: (c - 1e-3 * grad_k(c), None), k, None, length=trips, unroll=unroll)[0]

    print(f"kernel gradient, {frames} x {size // 2} x {size // 2} x {depth} -> {2 * depth} channels, ms per trip:")
    print(f"  jitted alone {ms(grad_k, k):.1f}; in a scan {ms(steps(1), k, repeats=1) / trips:.1f}; ", end="")
    print(f"the scan unrolled {ms(steps(trips), k, repeats=1) / trips:.1f}")


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=256, help="images per call (batch x sequence)")
    p.add_argument("--size", type=int, default=32, help="image side")
    p.add_argument("--depth", type=int, default=8, help="the first layer's channels (wm.depth)")
    p.add_argument("--in-scan", action="store_true", help="time one kernel gradient in and out of a lax.scan")
    a = p.parse_args()
    if a.in_scan:
        return in_scan(a.frames, a.size, a.depth)
    chans = [3, a.depth, 2 * a.depth, 4 * a.depth, 8 * a.depth]
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    print(f"{a.frames} frames of {a.size} x {a.size}, depth {a.depth}, on {jax.devices()[0].platform}; ms per call")
    print("| layer | map | lax fwd | lax fwd+bwd | matmul fwd | matmul fwd+bwd |\n|---|---|---:|---:|---:|---:|")
    totals = np.zeros(4)
    h = a.size
    for c, f in zip(chans[:-1], chans[1:], strict=True):
        x = jax.random.normal(keys[0], (a.frames, h, h, c))
        k = 0.1 * jax.random.normal(keys[1], (4, 4, c, f))
        xt = jax.random.normal(keys[2], (a.frames, h // 2, h // 2, f))
        kt = 0.1 * jax.random.normal(keys[3], (4, 4, f, c))
        np.testing.assert_allclose(conv_matmul(x, k), conv_lax(x, k), rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(conv_transpose_matmul(xt, kt), conv_transpose_lax(xt, kt), rtol=1e-4, atol=1e-4)
        for layer, shape, ref, mine, args in (
            ("conv", f"{h}->{h // 2}, {c}->{f}", conv_lax, conv_matmul, (x, k)),
            ("transposed", f"{h // 2}->{h}, {f}->{c}", conv_transpose_lax, conv_transpose_matmul, (xt, kt)),
        ):
            g = jnp.cos(ref(*args))
            row = [ms(ref, *args), ms(fwd_bwd(ref), *args, g), ms(mine, *args), ms(fwd_bwd(mine), *args, g)]
            totals += row
            print(f"| {layer} | {shape} | " + " | ".join(f"{v:.1f}" for v in row) + " |")
        h //= 2
    print("| all 8 | | " + " | ".join(f"{v:.1f}" for v in totals) + " |")


if __name__ == "__main__":
    main()
