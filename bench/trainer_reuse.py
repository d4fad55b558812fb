"""What make_trainer's per-process sharing saves: train.py's main twice in one process on the TINY
config of tests/conftest.py (200 agent steps each, other logdirs), with the suite's XLA settings and
a fresh persistent compilation cache; prints each run's wall seconds and eval return.

    python bench/trainer_reuse.py
"""

from __future__ import annotations

import importlib
import os
import pathlib
import sys
import tempfile
import time

TMP = pathlib.Path(tempfile.mkdtemp(prefix="trainer_reuse_"))
os.environ["JAX_COMPILATION_CACHE_DIR"] = str(TMP / "xla_cache")  # read when jax is imported
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
TINY = importlib.import_module("tests.conftest").TINY  # sets the suite's XLA settings, then imports jax

import train  # noqa: E402
from elvis_mjx.outputs import read_metrics  # noqa: E402

for i in range(2):
    logdir = TMP / f"run{i}"
    t = time.perf_counter()
    assert train.main([*TINY, f"--logdir={logdir}", "--steps=200"]) == 0
    ret = [r["eval/return_mean"] for r in read_metrics(logdir / "metrics.jsonl") if "eval/return_mean" in r][-1]
    print(f"run {i + 1}: {time.perf_counter() - t:.1f} s, final eval return {ret:.3f}", flush=True)
