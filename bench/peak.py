"""The card's dense matmul rate, measured: an N x N x N product in bfloat16 (f32 accumulation) and
float32, on random data, median of repeated timed runs. The ceiling for the share-of-peak figures.

    python bench/peak.py [--n 8192]
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from bench.common import print_table, save  # noqa: E402


def rate(n: int, dtype, repeats: int = 10) -> float:
    ka, kb = jax.random.split(jax.random.PRNGKey(0))
    a = jax.random.normal(ka, (n, n), jnp.float32).astype(dtype)
    b = jax.random.normal(kb, (n, n), jnp.float32).astype(dtype)
    f = jax.jit(lambda a, b: jnp.matmul(a, b, preferred_element_type=jnp.float32))
    jax.block_until_ready(f(a, b))
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(f(a, b))
        times.append(time.perf_counter() - t)
    return 2 * n**3 / statistics.median(times) / 1e12


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n", type=int, default=8192)
    a = p.parse_args()
    rows = [[dt, a.n, rate(a.n, getattr(jnp, dt))] for dt in ("bfloat16", "float32")]
    header = ["dtype", "n", "TFLOP/s (median)"]
    save("peak", print_table("Dense matmul rate", header, rows), rows, header)


if __name__ == "__main__":
    main()
