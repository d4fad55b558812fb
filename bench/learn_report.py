"""Does it learn? A table and a figure from a folder of train.py runs (e.g. bench/gpu.sh's runs.tgz,
unpacked), each run beside the random policy and the published curves at equal frames.

    python bench/learn_report.py RUNS_DIR [--figure OUT.png] [--group TITLE=run1,run2 ...] [--floor TITLE=RETURN ...]

The first table has a row a run: agent, task, the settings that tell runs apart, replay ratio, agent
steps and frames reached, its newest eval return (± std over the eval episodes) beside the random
policy's (eval/random_return) and DreamerV3's published mean at the same frames (elvis_mjx/anchors),
the newest training diagnostics (actor entropy and std, mean advantage, imagined and executed actions
at the bound, updates skipped and which part went non-finite) and agent steps/s. The second lists
each run's evals (agent step: mean ± std). `--figure` draws one column per task, or per `--group`:
eval return vs frames (published curves dashed, the random policy dotted, or `--floor`'s return)
above the actor's entropy per chunk. For many runs and seeds with bootstrap intervals across tasks,
see `python -m elvis_mjx.report`.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from elvis_mjx import anchors  # noqa: E402
from elvis_mjx.io.outputs import read_metrics  # noqa: E402

DIAG = (
    ("train/actor_entropy", "entropy"),
    ("train/actor_std", "std"),
    ("train/advantage_mean", "adv mean"),
    ("train/actor_at_bound", "at bound"),
    ("train/action_at_bound", "acted at bound"),
)


def load(run: pathlib.Path) -> dict:
    cfg = json.loads((run / "config.json").read_text())
    rows = read_metrics(run / "metrics.jsonl")
    chunks = [r for r in rows if "perf/sps" in r]
    trained = [r for r in chunks if r.get("train/update_phases", 0) > 0]
    return {
        "name": run.name,
        "cfg": cfg,
        "repeat": cfg["env"]["action_repeat"] or 2,
        "steps": max((r["step"] for r in rows), default=0),
        "evals": [r for r in rows if "eval/return_mean" in r],
        "chunks": chunks,
        "last": trained[-1] if trained else (chunks[-1] if chunks else {}),
        "sps": chunks[-1]["perf/sps"] if chunks else float("nan"),
        "nonfinite": {p: sum(r.get(f"train/nonfinite_{p}", 0.0) for r in trained) for p in ("wm", "actor", "critic")},
    }


def settings(c: dict) -> str:
    """What tells a run apart: the planner's size and λ mode, the actor acting alone, TD-MPC2's
    samples, frame dropout."""
    pl = c["planner"]
    text = f"H{pl['horizon']} M{pl['modes']} K{pl['samples']} λ {c['ac']['lambda_mode']}"
    if c["agent"] == "tdmpc2":
        text = f"{c['tdmpc2']['num_samples']} samples, H{c['tdmpc2']['horizon']}"
    elif not pl["enabled"]:
        text = "actor acts"
    if c["env"]["frame_dropout"]:
        text += f", frame dropout {c['env']['frame_dropout']}"
    return text


def row(r: dict) -> list[str]:
    c, t, last = r["cfg"], r["cfg"]["train"], r["last"]
    ev = r["evals"][-1] if r["evals"] else None
    frames = (ev["step"] if ev else r["steps"]) * r["repeat"]
    ratio = t["updates_per_train"] * t["batch_size"] * t["seq_len"] / (t["train_every"] * c["num_envs"])
    cells = [r["name"], c["agent"], c["task"], settings(c), f"{ratio:.0f}", f"{r['steps']:,}", f"{frames:,}"]
    cells.append(f"{ev['eval/return_mean']:.1f} ± {ev['eval/return_std']:.1f}" if ev else "–")
    cells.append(f"{ev['eval/random_return']:.1f}" if ev and "eval/random_return" in ev else "–")
    published = anchors.at("dreamerv3_dmc_vision", c["task"], frames)  # NaN before its first point
    cells.append("–" if published != published else f"{published:.1f}")
    cells += [f"{last[k]:.3g}" if k in last else "–" for k, _ in DIAG]
    nf = r["nonfinite"]
    skipped = int(last.get("train/updates_skipped_total", 0))
    cells.append(f"{skipped} ({nf['wm']:.0f}/{nf['actor']:.0f}/{nf['critic']:.0f})")
    cells.append(f"{r['sps']:.1f}")
    return cells


def _eval_cell(e: dict) -> str:
    surface = "".join(f", {k[7:]} {v:.2f}" for k, v in e.items() if k.startswith("eval/r_"))  # sand_spray
    return f"{e['step']}: {e['eval/return_mean']:.1f} ± {e['eval/return_std']:.1f}{surface}"


def table(runs: list[dict]) -> str:
    head = ["run", "agent", "task", "settings", "replay ratio", "agent steps", "frames", "eval return"]
    head += ["random", "DreamerV3 at frames", *(label for _, label in DIAG)]
    head += ["skipped (wm/actor/critic)", "agent steps/s"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(row(r)) + " |" for r in runs]
    lines += ["", "| run | evals (agent step: mean ± std) |", "|---|---|"]
    lines += [f"| {r['name']} | {'; '.join(_eval_cell(e) for e in r['evals']) or '–'} |" for r in runs]
    return "\n".join(lines)


def _panel(ax_r, ax_e, runs: list[dict], title: str, floor: float | None) -> None:
    for r in runs:
        if r["evals"]:
            x = [e["step"] * r["repeat"] for e in r["evals"]]
            m = [e["eval/return_mean"] for e in r["evals"]]
            s = [e["eval/return_std"] for e in r["evals"]]
            (line,) = ax_r.plot(x, m, marker="o", ms=3, label=f"{r['name']} ({r['cfg']['agent']})")
            lo, hi = [a - b for a, b in zip(m, s, strict=True)], [a + b for a, b in zip(m, s, strict=True)]
            ax_r.fill_between(x, lo, hi, alpha=0.15, color=line.get_color())
        ent = [(e["step"] * r["repeat"], e["train/actor_entropy"]) for e in r["chunks"] if e.get("train/actor_entropy")]
        if ent:
            ax_e.plot(*zip(*ent, strict=True), label=r["name"])
    rand = [e["eval/random_return"] for r in runs for e in r["evals"] if "eval/random_return" in e]
    if floor is not None or rand:
        ax_r.axhline(rand[0] if floor is None else floor, color="gray", ls=":", lw=1, label="random policy")
    tasks = {r["cfg"]["task"] for r in runs}
    if len(tasks) == 1:  # the published curves, up to a little past the runs' frames
        reach = max([1] + [r["steps"] * r["repeat"] for r in runs])
        for name in anchors.NAMES:
            cv = anchors.curve(name, next(iter(tasks)))
            if cv is not None:
                keep = cv.frames <= max(reach * 1.5, 100_000)
                ax_r.plot(cv.frames[keep], cv.mean[keep], ls="--", lw=1, label=f"{anchors.LABELS[name]} (published)")
    ax_r.set(title=title, ylabel="eval return")
    ax_e.set(xlabel="environment frames (agent steps x action repeat)", ylabel="actor entropy")
    for ax in (ax_r, ax_e):
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)


def figure(runs: dict[str, dict], groups: list[tuple[str, list[str]]], path, floors: dict[str, float]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(groups), figsize=(5 * len(groups), 6.4), squeeze=False, sharex="col")
    for i, (title, names) in enumerate(groups):
        _panel(axes[0, i], axes[1, i], [runs[n] for n in names if n in runs], title, floors.get(title))
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs_dir", type=pathlib.Path)
    p.add_argument("--figure", type=pathlib.Path, default=None)
    p.add_argument("--group", action="append", default=[], help="TITLE=run1,run2,... (a column of the figure)")
    p.add_argument("--floor", action="append", default=[], help="TITLE=RETURN: the random policy's line there")
    a = p.parse_args()
    if not a.runs_dir.is_dir():
        sys.exit(f"error: {a.runs_dir} is not a folder")
    runs = {d.name: load(d) for d in sorted(a.runs_dir.iterdir()) if (d / "config.json").exists()}
    print(table(list(runs.values())))
    if a.figure and runs:
        groups = [(t, names.split(",")) for t, _, names in (g.partition("=") for g in a.group)]
        if not groups:  # a column per task
            tasks = sorted({r["cfg"]["task"] for r in runs.values()})
            groups = [(t, [n for n, r in runs.items() if r["cfg"]["task"] == t]) for t in tasks]
        floors = {t: float(v) for t, _, v in (f.partition("=") for f in a.floor)}
        figure(runs, groups, a.figure, floors)
        print(f"figure: {a.figure}")


if __name__ == "__main__":
    main()
