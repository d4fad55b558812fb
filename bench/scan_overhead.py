"""One agent update as a top-level jitted call vs the same update inside `lax.scan` (as the
training chunk runs it), on a fixed batch. On XLA:CPU the in-scan update is several times slower
(docs/RESULTS.md, issue 6), which bounds how many updates a CPU run makes per minute.

    python bench/scan_overhead.py [--preset tiny] [--repeats 10]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from bench.common import device_line  # noqa: E402
from elvis_mjx import replay as buffer  # noqa: E402
from elvis_mjx.agents.learner import configs, make_learner  # noqa: E402
from elvis_mjx.presets import make_config  # noqa: E402


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="tiny")
    p.add_argument("--repeats", type=int, default=10)
    a = p.parse_args()
    cfg = make_config(a.preset)
    b, t, n = cfg.train.batch_size, cfg.train.seq_len, a.repeats
    wm_cfg, ac_cfg, _ = configs(cfg, 1, 500)
    agent = make_learner(wm_cfg, ac_cfg)
    state = agent.init(jax.random.PRNGKey(0))
    batch = buffer.Step(
        obs=jnp.zeros((b, t, 64, 64, 3), jnp.uint8),
        action=jnp.zeros((b, t, 1)),
        reward=jnp.zeros((b, t)),
        cont=jnp.ones((b, t)),
        is_first=jnp.zeros((b, t), bool),
    )
    update = jax.jit(agent.update)

    @jax.jit
    def scanned(st, key):
        return jax.lax.scan(lambda s, k: (agent.update(s, batch, k)[0], None), st, jax.random.split(key, n))[0]

    jax.block_until_ready(update(state, batch, jax.random.PRNGKey(1)))
    t0 = time.perf_counter()
    s = state
    for i in range(n):
        s, _ = update(s, batch, jax.random.PRNGKey(i))
    jax.block_until_ready(s)
    top = (time.perf_counter() - t0) / n
    jax.block_until_ready(scanned(state, jax.random.PRNGKey(2)))
    t0 = time.perf_counter()
    jax.block_until_ready(scanned(state, jax.random.PRNGKey(3)))
    inside = (time.perf_counter() - t0) / n
    print(f"{device_line()}; preset {a.preset}, batch {b} x {t}")
    print(f"update as a top-level jit: {top * 1e3:.0f} ms; in lax.scan: {inside * 1e3:.0f} ms ({inside / top:.1f}x)")


if __name__ == "__main__":
    main()
