"""What XLA:CPU's settings cost and buy on the test suite's programs: compile seconds of `init` and of
one update, and ms per update, for each setting, each in a process of its own (XLA reads its flags
once per process).

    python bench/xla_cpu_levels.py                 # the TINY config of tests/conftest.py
    python bench/xla_cpu_levels.py --config learn  # tests/test_learning.py's LEARN settings

Settings (the rows): XLA's defaults; `--xla_cpu_use_fusion_emitters=false` (the suite's); with most
optimisations off (`JAX_DISABLE_MOST_OPTIMIZATIONS=1`: LLVM at -O0, the suite's default); and with
LLVM at -O1 without its expensive passes (what the suite's `optimized` tests get). No persistent
compilation cache: every number is a fresh compile.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
BASE = "--xla_cpu_multi_thread_eigen=true"
NO_EMITTERS = " --xla_cpu_use_fusion_emitters=false"
O1 = " --xla_backend_optimization_level=1 --xla_llvm_disable_expensive_passes=true"
SETTINGS = {  # name: (XLA_FLAGS, JAX_DISABLE_MOST_OPTIMIZATIONS)
    "defaults (-O2)": (BASE, "0"),
    "-O2, no fusion emitters": (BASE + NO_EMITTERS, "0"),
    "-O0 (most optimisations off)": (BASE, "1"),
    "-O0, no fusion emitters (suite)": (BASE + NO_EMITTERS, "1"),
    "-O1 cheap, no fusion emitters (suite's optimized)": (BASE + NO_EMITTERS + O1, "0"),
}


def measure(config: str, updates: int) -> dict:
    """In this process: compile init and one update of the config, then time `updates` updates."""
    sys.path.insert(0, str(ROOT))
    import jax

    import train
    from elvis_mjx.training.loop import make_trainer
    from tests.conftest import TINY
    from tests.test_learning import LEARN

    flags = (TINY if config == "tiny" else LEARN) + ["--logdir=/tmp/xla_cpu_levels"]
    trainer = make_trainer(train.resolve_config(train.build_parser().parse_args(flags)))
    t0 = time.perf_counter()
    carry = jax.jit(trainer.init).lower(jax.random.PRNGKey(0)).compile()(jax.random.PRNGKey(0))
    t1 = time.perf_counter()
    update = jax.jit(trainer.update).lower(carry.agent, carry.replay, jax.random.PRNGKey(1)).compile()
    t2 = time.perf_counter()
    state, replay, m = update(carry.agent, carry.replay, jax.random.PRNGKey(1))
    jax.block_until_ready(m)
    t3 = time.perf_counter()
    for i in range(updates):
        state, replay, m = update(state, replay, jax.random.PRNGKey(i))
    jax.block_until_ready(m)
    run_ms = 1000 * (time.perf_counter() - t3) / updates
    return {"init_compile_s": t1 - t0, "update_compile_s": t2 - t1, "update_ms": run_ms}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", choices=["tiny", "learn"], default="tiny")
    p.add_argument("--updates", type=int, default=5, help="timed updates per setting")
    p.add_argument("--only", default="", help="only the settings whose name contains this")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        print(json.dumps(measure(args.config, args.updates)))
        return 0
    print(f"{args.config} config, {args.updates} timed updates, each setting in a fresh process\n")
    print("| setting | init compile s | update compile s | update ms |\n|---|---:|---:|---:|")
    for name, (flags, off) in SETTINGS.items():
        if args.only not in name:
            continue
        env = dict(os.environ, XLA_FLAGS=flags, JAX_DISABLE_MOST_OPTIMIZATIONS=off, JAX_PLATFORMS="cpu")
        env.pop("JAX_COMPILATION_CACHE_DIR", None)
        cmd = [sys.executable, __file__, "--child", f"--config={args.config}", f"--updates={args.updates}"]
        out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
        r = json.loads(out.strip().splitlines()[-1])
        print(
            f"| {name} | {r['init_compile_s']:.1f} | {r['update_compile_s']:.1f} | {r['update_ms']:.0f} |", flush=True
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
