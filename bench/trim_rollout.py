"""A rollout file cut to its first N steps (every per-step array), small enough to bring back from a
lent machine (16 MiB a file): the default preset's imagined frames make a whole episode ~50 MiB.

    python bench/trim_rollout.py RUN_DIR/rollouts/eval_STEP.npz OUT_DIR [--steps 120]
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("path", type=pathlib.Path)
    p.add_argument("out_dir", type=pathlib.Path)
    p.add_argument("--steps", type=int, default=120)
    args = p.parse_args()
    with np.load(args.path) as f:
        data = {k: f[k] for k in f.files}
    t = data["obs"].shape[0]
    cut = {k: v[: args.steps] if v.ndim and v.shape[0] == t else v for k, v in data.items()}
    out = args.out_dir / args.path.name
    np.savez_compressed(out, **cut)
    print(f"{out}: {min(t, args.steps)} of {t} steps, {out.stat().st_size / 2**20:.1f} MiB")


if __name__ == "__main__":
    main()
