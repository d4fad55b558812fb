"""How long a train.py run takes to its first chunk, with XLA's persistent compilation cache cold
and then warm (issue 44's "compile once per machine"): the same command twice, each in a fresh
process, the first with an empty cache folder, the second with the folder the first filled.

    python bench/first_line.py                                   # the tiny preset (cartpole_balance)
    python bench/first_line.py -- --preset toy                   # any train.py flags after --

Prints, per run, the seconds from the process's start to its first metrics row (the first chunk's
end: what the progress bar's first update waits for) and to its exit. The run is --steps of one
chunk, --eval-every 0 (one evaluation at the end), no video, rollouts or TensorBoard.
"""

from __future__ import annotations

import argparse
import pathlib
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]


def timed_run(args: list[str], cache: pathlib.Path, logdir: pathlib.Path) -> tuple[float, float]:
    """(seconds to the first metrics row, seconds to the exit) of one train.py process."""
    cmd = [sys.executable, str(ROOT / "train.py"), *args, f"--compile-cache={cache}", f"--logdir={logdir}"]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    metrics, first = logdir / "metrics.jsonl", None
    while proc.poll() is None:
        if first is None and metrics.exists() and metrics.read_text().strip():
            first = time.perf_counter() - t0
        time.sleep(0.2)
    if proc.returncode:
        raise SystemExit(f"train.py failed ({proc.returncode}): {proc.stderr.read()[-1000:]}")
    end = time.perf_counter() - t0
    return (first if first is not None else end), end


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("flags", nargs="*", help="train.py flags (after --); default: --preset tiny")
    a = p.parse_args()
    flags = a.flags or ["--preset=tiny"]
    one_chunk = ["--steps=1", "--eval-every=0", "--video=false", "--rollouts=false", "--tensorboard=false"]
    with tempfile.TemporaryDirectory() as tmp:
        cache = pathlib.Path(tmp) / "cache"
        print(f"train.py {' '.join(flags)} {' '.join(one_chunk)}")
        print("| cache | to the first chunk's row, s | to the exit, s |\n|---|---:|---:|")
        for name in ("cold", "warm"):
            first, end = timed_run([*flags, *one_chunk], cache, pathlib.Path(tmp) / name)
            print(f"| {name} | {first:.1f} | {end:.1f} |", flush=True)


if __name__ == "__main__":
    main()
