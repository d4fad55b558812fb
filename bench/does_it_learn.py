"""Does it learn? One table and one figure from a folder of train.py runs, beside the published
curves at equal frames (elvis_mjx/anchors: DreamerV3, DrQ-v2, TD-MPC2).

    python bench/does_it_learn.py RUNS_DIR --out OUT_DIR

Per run: agent, task, agent steps and frames reached, its newest eval return (± std over the
eval episodes) beside the random policy's return and DreamerV3's published mean at the same frames,
and the newest training diagnostics (actor entropy and std, mean advantage, fraction of imagined
actions at the bound, updates skipped and which part went non-finite, agent steps/s). Writes
OUT_DIR/learn32.md (the table) and OUT_DIR/learn32.png (eval return vs frames, one panel per task,
the published curves dashed).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from elvis_mjx import anchors  # noqa: E402
from elvis_mjx.outputs import read_metrics  # noqa: E402

DIAG = (
    ("train/actor_entropy", "entropy"),
    ("train/actor_std", "std"),
    ("train/advantage_mean", "adv mean"),
    ("train/actor_at_bound", "at bound"),
    ("train/action_at_bound", "acted at bound"),
)


def load(run: pathlib.Path) -> dict:
    cfg = json.loads((run / "config.json").read_text())
    rows = read_metrics(run / "metrics.jsonl") if (run / "metrics.jsonl").exists() else []
    chunks = [r for r in rows if "perf/sps" in r]
    trained = [r for r in chunks if r.get("train/update_phases", 0) > 0]
    return {
        "name": run.name,
        "cfg": cfg,
        "repeat": cfg["env"]["action_repeat"] or 2,
        "steps": max((r["step"] for r in rows), default=0),
        "evals": [r for r in rows if "eval/return_mean" in r],
        "last": trained[-1] if trained else (chunks[-1] if chunks else {}),
        "sps": chunks[-1]["perf/sps"] if chunks else float("nan"),
        "nonfinite": {p: sum(r.get(f"train/nonfinite_{p}", 0.0) for r in trained) for p in ("wm", "actor", "critic")},
    }


def table(runs: list[dict]) -> str:
    head = ["run", "agent", "task", "agent steps", "frames", "eval return", "random", "DreamerV3 at frames"]
    head += [label for _, label in DIAG] + ["skipped (wm/actor/critic)", "agent steps/s"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in runs:
        c, last = r["cfg"], r["last"]
        ev = r["evals"][-1] if r["evals"] else None
        frames = (ev["step"] if ev else r["steps"]) * r["repeat"]
        cells = [r["name"], c["agent"], c["task"], f"{r['steps']:,}", f"{frames:,}"]
        cells.append(f"{ev['eval/return_mean']:.1f} ± {ev['eval/return_std']:.1f}" if ev else "–")
        cells.append(f"{ev['eval/random_return']:.1f}" if ev and "eval/random_return" in ev else "–")
        cells.append(f"{anchors.at('dreamerv3_dmc_vision', c['task'], frames):.1f}")
        cells += [f"{last[k]:.3g}" if k in last else "–" for k, _ in DIAG]
        skipped = int(last.get("train/updates_skipped_total", 0))
        nf = r["nonfinite"]
        cells.append(f"{skipped} ({nf['wm']:.0f}/{nf['actor']:.0f}/{nf['critic']:.0f})")
        cells.append(f"{r['sps']:.1f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def figure(runs: list[dict], path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = sorted({r["cfg"]["task"] for r in runs})
    fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 3.6), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        reach = max([1] + [r["steps"] * r["repeat"] for r in runs if r["cfg"]["task"] == task])
        for r in runs:
            if r["cfg"]["task"] != task or not r["evals"]:
                continue
            x = [e["step"] * r["repeat"] for e in r["evals"]]
            m = [e["eval/return_mean"] for e in r["evals"]]
            s = [e["eval/return_std"] for e in r["evals"]]
            (line,) = ax.plot(x, m, marker="o", ms=3, label=f"{r['name']} ({r['cfg']['agent']})")
            lo, hi = [a - b for a, b in zip(m, s, strict=True)], [a + b for a, b in zip(m, s, strict=True)]
            ax.fill_between(x, lo, hi, alpha=0.15, color=line.get_color())
            rand = [e["eval/random_return"] for e in r["evals"] if "eval/random_return" in e]
            if rand:
                ax.axhline(rand[0], color="gray", ls=":", lw=1)
        for name in anchors.NAMES:
            cv = anchors.curve(name, task)
            if cv is not None:
                keep = cv.frames <= max(reach * 1.5, 100_000)
                ax.plot(cv.frames[keep], cv.mean[keep], ls="--", lw=1, label=f"{anchors.LABELS[name]} (published)")
        ax.set_title(f"{task} (dotted: random policy)")
        ax.set_xlabel("environment frames (agent steps x 2)")
        ax.set_ylabel("eval return")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs_dir", type=pathlib.Path)
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("bench/out"))
    a = p.parse_args()
    if not a.runs_dir.is_dir():
        sys.exit(f"error: {a.runs_dir} is not a folder")
    runs = [load(d) for d in sorted(a.runs_dir.iterdir()) if (d / "config.json").exists()]
    text = table(runs)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "learn32.md").write_text(text + "\n")
    if runs:
        figure(runs, a.out / "learn32.png")
    print(text)


if __name__ == "__main__":
    main()
