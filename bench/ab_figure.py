"""Eval return and actor entropy vs agent steps for a set of runs side by side (a before/after).

    python bench/ab_figure.py RUNS_DIR OUT.png [--title TEXT] [--floor ENTROPY]

One line per run folder in RUNS_DIR (from bench/gpu_runs.sh's learn.tgz): left, the eval return
(± std over its episodes); right, `train/actor_entropy` per chunk, with the entropy of the actor's
smallest std as a dashed floor when given.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from elvis_mjx.outputs import read_metrics  # noqa: E402


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", type=pathlib.Path)
    p.add_argument("out", type=pathlib.Path)
    p.add_argument("--title", default="")
    p.add_argument("--floor", type=float, default=None, help="entropy floor to draw (e.g. -0.88 for 1-D actions)")
    a = p.parse_args()
    fig, (ax_r, ax_e) = plt.subplots(1, 2, figsize=(11, 4))
    for run in sorted(d for d in a.runs.iterdir() if (d / "metrics.jsonl").exists()):
        rows = read_metrics(run / "metrics.jsonl")
        ev = [r for r in rows if "eval/return_mean" in r]
        if ev:
            x = np.array([r["step"] for r in ev])
            m = np.array([r["eval/return_mean"] for r in ev])
            s = np.array([r["eval/return_std"] for r in ev])
            (line,) = ax_r.plot(x, m, marker="o", label=run.name)
            ax_r.fill_between(x, m - s, m + s, alpha=0.15, color=line.get_color())
        ent = [(r["step"], r["train/actor_entropy"]) for r in rows if r.get("train/actor_entropy")]
        if ent:
            ax_e.plot(*zip(*ent, strict=True), label=run.name)
    if a.floor is not None:
        ax_e.axhline(a.floor, ls="--", color="gray", lw=1, label="entropy floor (std = min_std)")
    ax_r.set(xlabel="agent steps", ylabel="eval return", title=a.title or "eval return")
    ax_e.set(xlabel="agent steps", ylabel="train/actor_entropy", title="actor entropy")
    for ax in (ax_r, ax_e):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=110)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
