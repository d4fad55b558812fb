"""Tables and curve figures from a folder of train.py runs (e.g. bench/gpu_learn.sh's learn.tgz).

    python bench/learn_report.py RUNS_DIR --figure docs/gpu_curves.png \
        --group "tasks=elvis_cartpole_swingup,elvis_cheetah_run" --group "ablations=abl_h5,abl_m1" \
        --floor "tasks=131.8"

Prints one markdown row per run: agent, task, the flags that differ from the first run, agent
steps reached, wall-clock, replay ratio, and the eval return at each eval step. `--figure` draws
one panel per group (eval return vs agent steps, ± std over the eval episodes).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from elvis_mjx.outputs import read_metrics  # noqa: E402

SHOWN = ("task", "agent", "horizon", "modes", "samples", "planner", "lambda_mode", "frame_dropout")


def load(run: pathlib.Path) -> dict:
    cfg = json.loads((run / "config.json").read_text())
    rows = read_metrics(run / "metrics.jsonl") if (run / "metrics.jsonl").exists() else []
    evals = [r for r in rows if "eval/return_mean" in r]
    chunks = [r for r in rows if "perf/chunk_seconds" in r]
    return {
        "name": run.name,
        "cfg": cfg,
        "steps": max((r["step"] for r in rows), default=0),
        "train_seconds": sum(r["perf/chunk_seconds"] for r in chunks),
        "sps": chunks[-1]["perf/sps"] if chunks else float("nan"),
        "evals": evals,
    }


def _eval_cell(e: dict) -> str:
    surface = "".join(f", {k[7:]} {v:.2f}" for k, v in e.items() if k.startswith("eval/r_"))
    return f"{e['step']}: {e['eval/return_mean']:.1f} ± {e['eval/return_std']:.1f}{surface}"


def table(runs: list[dict]) -> str:
    head = "| run | agent | task | settings | agent steps | train s | replay ratio | eval return (step: mean ± std) |"
    lines = [head]
    lines.append("|---|---|---|---|---|---|---|---|")
    for r in runs:
        c = r["cfg"]  # config.json: the run's settings, one dict per section
        pl, t, env = c["planner"], c["train"], c["env"]
        settings = f"H{pl['horizon']} M{pl['modes']} K{pl['samples']} λ {c['ac']['lambda_mode']}"
        if c["agent"] == "tdmpc2":
            settings = f"{c['tdmpc2']['num_samples']} samples, H{c['tdmpc2']['horizon']}"
        elif not pl["enabled"]:
            settings = "actor acts"
        if env["frame_dropout"]:
            settings += f", frame dropout {env['frame_dropout']}"
        evals = "; ".join(_eval_cell(e) for e in r["evals"])
        ratio = t["updates_per_train"] * t["batch_size"] * t["seq_len"] / (t["train_every"] * c["num_envs"])
        lines.append(
            f"| {r['name']} | {c['agent']} | {c['task']} | {settings} | {r['steps']:,} | {r['train_seconds']:.0f} | "
            f"{ratio:.0f} | {evals or '–'} |"
        )
    return "\n".join(lines)


def figure(
    runs: dict[str, dict], groups: list[tuple[str, list[str]]], path: pathlib.Path, floors: dict[str, float]
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(groups), figsize=(5 * len(groups), 3.6), squeeze=False)
    for ax, (title, names) in zip(axes[0], groups, strict=True):
        for name in names:
            r = runs.get(name)
            if r is None or not r["evals"]:
                continue
            x = [e["step"] for e in r["evals"]]
            m = [e["eval/return_mean"] for e in r["evals"]]
            s = [e["eval/return_std"] for e in r["evals"]]
            (line,) = ax.plot(x, m, marker="o", ms=3, label=name)
            lo = [a - b for a, b in zip(m, s, strict=True)]
            hi = [a + b for a, b in zip(m, s, strict=True)]
            ax.fill_between(x, lo, hi, alpha=0.15, color=line.get_color())
        if title in floors:
            ax.axhline(floors[title], color="gray", ls="--", lw=1, label=f"random policy {floors[title]:.1f}")
        ax.set_title(title)
        ax.set_xlabel("agent steps")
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
    p.add_argument("--figure", type=pathlib.Path, default=None)
    p.add_argument("--group", action="append", default=[], help="TITLE=run1,run2,... (one figure panel)")
    p.add_argument("--floor", action="append", default=[], help="TITLE=RETURN: dashed random-policy line in a panel")
    a = p.parse_args()
    if not a.runs_dir.is_dir():
        sys.exit(f"error: {a.runs_dir} is not a folder")
    runs = {d.name: load(d) for d in sorted(a.runs_dir.iterdir()) if (d / "config.json").exists()}
    print(table(list(runs.values())))
    if a.figure:
        groups = []
        for g in a.group:
            title, _, names = g.partition("=")
            groups.append((title, names.split(",")))
        floors = {}
        for f in a.floor:
            title, _, value = f.partition("=")
            floors[title] = float(value)
        figure(runs, groups or [("all", list(runs))], a.figure, floors)
        print(f"figure: {a.figure}")


if __name__ == "__main__":
    main()
