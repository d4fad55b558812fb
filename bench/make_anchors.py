"""Writes the published learning curves the project compares against (elvis_mjx/anchors/*.csv)
from the public score files, each file's header naming its repository, commit and source files.

    python bench/make_anchors.py DREAMERV3_REPO TDMPC2_REPO

DREAMERV3_REPO: a clone (or bare git dir) of danijar/dreamerv3, whose scores/dmc_vision-*.json.gz
hold per-seed curves of DreamerV3 and DrQ-v2 (x: environment frames); TDMPC2_REPO: of
nicklashansen/tdmpc2, whose results/tdmpc2-pixels/*.csv hold eval returns per seed (step: frames).
Each curve is binned on a grid of frames (DreamerV3, DrQ-v2: every 10k, each seed's returns
within +-5k averaged; TD-MPC2: its own points), then averaged over seeds.
"""

from __future__ import annotations

import argparse
import csv
import gzip
import io
import json
import pathlib
import subprocess

import numpy as np

OUT = pathlib.Path(__file__).resolve().parents[1] / "elvis_mjx" / "anchors"
GRID = np.arange(10_000, 1_000_001, 10_000)


def git_show(repo: str, path: str) -> bytes:
    return subprocess.run(["git", "-C", repo, "show", f"HEAD:{path}"], check=True, capture_output=True).stdout


def commit(repo: str) -> str:
    return subprocess.run(
        ["git", "-C", repo, "rev-parse", "HEAD"], check=True, capture_output=True, text=True
    ).stdout.strip()


def write(name: str, source: str, note: str, rows: list[tuple]) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    with open(OUT / f"{name}.csv", "w", newline="") as f:
        f.write(f"# source: {source}\n# {note}\n")
        w = csv.writer(f)
        w.writerow(["task", "frames", "return_mean", "return_std", "n_seeds"])
        for task, frames, mean, std, n in rows:
            w.writerow([task, int(frames), f"{mean:.1f}", f"{std:.1f}", n])
    print(f"wrote {OUT / name}.csv ({len(rows)} rows)")


def from_scores(repo: str, method: str) -> None:
    path = f"scores/dmc_vision-{method}.json.gz"
    runs = json.loads(gzip.decompress(git_show(repo, path)))
    by_task: dict[str, list] = {}
    for r in runs:
        by_task.setdefault(r["task"].removeprefix("dmc_"), []).append(
            (np.asarray(r["xs"], float), np.asarray(r["ys"], float))
        )
    rows = []
    for task in sorted(by_task):
        for f in GRID:
            vals = [
                ys[(xs >= f - 5_000) & (xs < f + 5_000)].mean()
                for xs, ys in by_task[task]
                if np.any((xs >= f - 5_000) & (xs < f + 5_000))
            ]
            if vals:
                rows.append((task, f, float(np.mean(vals)), float(np.std(vals)), len(vals)))
    note = (
        "frames: environment frames (agent steps x action repeat 2); each seed's returns within +-5k frames "
        "averaged, then mean and std over seeds"
    )
    write(f"{method}_dmc_vision", f"danijar/dreamerv3@{commit(repo)}:{path}", note, rows)


def from_tdmpc2(repo: str) -> None:
    folder = "results/tdmpc2-pixels"
    names = subprocess.run(
        ["git", "-C", repo, "ls-tree", "--name-only", f"HEAD:{folder}"], check=True, capture_output=True, text=True
    ).stdout.split()
    rows = []
    for name in sorted(names):
        data = list(csv.DictReader(io.StringIO(git_show(repo, f"{folder}/{name}").decode())))
        task = name.removesuffix(".csv").replace("-", "_")
        for step in sorted({int(float(d["step"])) for d in data}):
            vals = [float(d["reward"]) for d in data if int(float(d["step"])) == step]
            rows.append((task, step, float(np.mean(vals)), float(np.std(vals)), len(vals)))
    note = (
        "frames: its step column, environment frames (action repeat 2 multiplied in, nicklashansen/tdmpc2 "
        "issue 45); eval returns, mean and std over seeds"
    )
    write("tdmpc2_pixels", f"nicklashansen/tdmpc2@{commit(repo)}:{folder}/*.csv", note, rows)


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dreamerv3_repo")
    p.add_argument("tdmpc2_repo")
    a = p.parse_args()
    from_scores(a.dreamerv3_repo, "dreamerv3")
    from_scores(a.dreamerv3_repo, "drqv2")
    from_tdmpc2(a.tdmpc2_repo)
