"""World-model + actor-critic update throughput at a preset's network sizes.

    python bench/model.py                       # default sizes, batch 16 x 64, float32 and bfloat16
    python bench/model.py --preset tiny --dtypes float32

One "update" = world-model ELBO step + imagined actor-critic step (imagination from every posterior
state of the batch) + slow-critic EMA, exactly `Agent.update`. `--updates` of them run in one
jitted `lax.scan`; the table gives updates/s, replayed sequence steps/s (updates/s x B x T) and
the matmul FLOPs per update (bench/flops.py: loops counted as often as they run).
"""

from __future__ import annotations

import argparse
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from bench.common import print_table, save, timed  # noqa: E402
from bench.flops import matmul_flops  # noqa: E402
from elvis_mjx import replay_buffer  # noqa: E402
from elvis_mjx.agents.learner import configs, make_learner  # noqa: E402
from elvis_mjx.presets import make_config  # noqa: E402
from elvis_mjx.training.placement import seed_axis  # noqa: E402


def fake_batch(key, b, t, a, size: int = 64):
    k1, k2, k3 = jax.random.split(key, 3)
    return replay_buffer.Step(
        obs=jax.random.randint(k1, (b, t, size, size, 3), 0, 255).astype(jnp.uint8),
        action=jax.random.uniform(k2, (b, t, a), minval=-1, maxval=1),
        reward=jax.random.uniform(k3, (b, t)),
        cont=jnp.ones((b, t)),
        is_first=jnp.zeros((b, t), bool).at[:, 0].set(True),
    )


def update_scan(
    preset: str,
    dtype: str,
    b: int,
    t: int,
    updates: int,
    action_size: int = 6,
    unroll: int | None = None,
    seeds: int = 1,
    image_size: int = 64,
    conv: str = "auto",
):
    """(agent, state, batch, run): the preset's learner at batch b x t, its initial state (with a
    leading seed axis when seeds > 1), a fake batch, and run(state, batch, key) -> the state after
    `updates` updates in one `lax.scan` (not jitted; the batch is an argument, as replay's is in
    train.py, since XLA folds the patches of a batch closed over as a constant for minutes). With
    seeds > 1 the learners update at once, vmapped as train.py --seeds runs them, each on the same
    batch (which costs what its own would).
    Frames are image_size x image_size (the benchmarks' 64; the CPU tests' 32); `conv` is wm.conv
    (auto: as train.py --seeds runs it)."""
    changes = {"wm.dtype": dtype, "train.batch_size": b, "train.seq_len": t, "wm.unroll": unroll, "wm.conv": conv}
    cfg = make_config(preset, changes, seeds=seeds)
    wm, ac, _ = configs(cfg, action_size, 500, image_size)
    agent = make_learner(wm, ac)
    per_seed = seed_axis(seeds)
    init_keys = jax.random.split(jax.random.PRNGKey(0), seeds) if seeds > 1 else jax.random.PRNGKey(0)
    state = jax.jit(per_seed(agent.init))(init_keys)
    batch = fake_batch(jax.random.PRNGKey(1), b, t, action_size, image_size)
    update = per_seed(lambda s, data, k: agent.update(s, data, k)[0], in_axes=(0, None, 0))

    def run(state, data, key):
        def body(s, k):
            return update(s, data, jax.random.split(k, seeds) if seeds > 1 else k), None

        return jax.lax.scan(body, state, jax.random.split(key, updates))[0]

    return agent, state, batch, run


def measure(
    preset: str,
    dtype: str,
    b: int,
    t: int,
    updates: int,
    action_size: int = 6,
    unroll: int | None = None,
    seeds: int = 1,
    image_size: int = 64,
    conv: str = "auto",
):
    """One row of the table; updates/s are per seed."""
    agent, state, batch, scan = update_scan(preset, dtype, b, t, updates, action_size, unroll, seeds, image_size, conv)
    c, sec, _ = timed(jax.jit(lambda s, d, k: scan(s, d, k).updates), state, batch, jax.random.PRNGKey(2))
    one = jax.tree.map(lambda x: x[0], state) if seeds > 1 else state
    flops = matmul_flops(agent.update, one, batch, jax.random.PRNGKey(0)).flops
    n_params = sum(x.size for x in jax.tree.leaves(one.params))
    ups = updates / sec  # per seed
    return [
        preset,
        dtype,
        f"{b}x{t}",
        agent.nets.wm.cfg.unroll,
        seeds,
        agent.nets.wm.cfg.conv,
        n_params,
        ups,
        ups * b * t,
        flops / 1e9,
        seeds * ups * flops / 1e12,
        c,
    ]


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="default")
    p.add_argument("--dtypes", nargs="*", default=["float32", "bfloat16"])
    p.add_argument("--batch", nargs="*", default=["16x64"], help="BxT shapes")
    p.add_argument("--updates", type=int, default=20)
    p.add_argument(
        "--unroll", nargs="*", type=int, default=[None], help="scan unroll factors to compare (default: the preset's)"
    )
    p.add_argument("--seeds", nargs="*", type=int, default=[1], help="learners updated at once (vmapped)")
    p.add_argument("--image-size", type=int, default=64, help="frame side (the CPU tests train on 32)")
    p.add_argument("--conv", nargs="*", default=["auto"], help="wm.conv forms to compare (auto: by the seed count)")
    a = p.parse_args()
    rows = []
    for shape in a.batch:
        b, t = (int(v) for v in shape.split("x"))
        for dt in a.dtypes:
            for u in a.unroll:
                for n in a.seeds:
                    for form in a.conv:
                        rows.append(
                            measure(
                                a.preset, dt, b, t, a.updates, unroll=u, seeds=n, image_size=a.image_size, conv=form
                            )
                        )
                        print(rows[-1], flush=True)
    header = [
        "preset",
        "dtype",
        "batch",
        "unroll",
        "seeds",
        "conv",
        "params",
        "updates/s per seed",
        "seq steps/s",
        "GFLOP/update",
        "TFLOP/s (all seeds)",
        "compile s",
    ]
    text = print_table("World model + actor-critic updates", header, rows)
    save("model", text, rows, header)


if __name__ == "__main__":
    main()
