"""What one TINY training run costs at the suite's XLA settings, by frame size: cold and warm cache.

    python bench/tiny_run_time.py                 # 32x32 and 16x16
    python bench/tiny_run_time.py --sizes 16      # one size

Runs `train.py` with tests/conftest.py's TINY flags and `--steps 1000` (the old soak's run) in a
process of its own, twice per size: first with an empty persistent compilation cache, then with the
cache the first run filled. XLA's settings are the suite's (most optimisations off, the classic
fusion codegen). Prints each run's wall time and its chunks' `perf/chunk_seconds` (the first chunk
compiles the chunk program).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.conftest import SUITE_XLA_FLAGS, TINY  # noqa: E402


def run(size: int, cache: pathlib.Path, logdir: pathlib.Path) -> tuple[float, list[float]]:
    """(wall seconds, chunk seconds) of one TINY run at `size` x `size` frames."""
    flags = [f for f in TINY if not f.startswith("--env.image-size")]
    env = dict(
        os.environ,
        JAX_PLATFORMS="cpu",
        XLA_FLAGS=SUITE_XLA_FLAGS,
        JAX_DISABLE_MOST_OPTIMIZATIONS="1",
        JAX_COMPILATION_CACHE_DIR=str(cache),
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
        JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0",
    )
    args = [*flags, f"--env.image-size={size}", "--steps=1000", f"--logdir={logdir}"]
    t = time.time()
    r = subprocess.run([sys.executable, str(ROOT / "train.py"), *args], env=env, capture_output=True, text=True)
    wall = time.time() - t
    if r.returncode != 0:
        raise SystemExit(r.stderr[-2000:])
    rows = [json.loads(line) for line in (logdir / "metrics.jsonl").read_text().splitlines()]
    return wall, [row["perf/chunk_seconds"] for row in rows if "perf/chunk_seconds" in row]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[32, 16], help="frame sizes (multiples of 16)")
    args = p.parse_args()
    for size in args.sizes:
        with tempfile.TemporaryDirectory() as tmp:
            cache = pathlib.Path(tmp) / "cache"
            for label in ("cold", "warm"):
                logdir = pathlib.Path(tmp) / label
                wall, chunks = run(size, cache, logdir)
                shutil.rmtree(logdir)
                steady = sorted(chunks[1:])[len(chunks[1:]) // 2]
                first = f"first chunk {chunks[0]:.1f} s"
                print(f"{size}x{size} {label}: {wall:.1f} s; {first}, median of the rest {steady:.2f} s")


if __name__ == "__main__":
    main()
