"""A report of many runs against the published curves: per task, eval return vs frames (mean and a
95% bootstrap interval over the runs of one agent) beside DreamerV3, TD-MPC2 and DrQ-v2 at equal
frames (elvis_mjx/anchors); across tasks, the interquartile mean, the optimality gap and the
performance profile of each agent with stratified-bootstrap intervals (Agarwal et al., NeurIPS
2021, "Deep RL at the Edge of the Statistical Precipice", as the rliable package computes them).

    python -m elvis_mjx.report RUN_DIR... [--out DIR] [--reps 2000]

A run is a train.py folder (config.json, metrics.jsonl), or each seed of a multi-seed folder
(--seeds); its agent and task come from config.json, its frames are agent steps x the action repeat.

Runs of one agent whose settings differ are not one agent: they are grouped by the settings that
differ, and each group is labelled by them (`elvis (ac.entropy 0.0003)`). Settings that change only
how a run is run or measured (its seed, length, seeds in one program, ...:
elvis_mjx.config.NOT_THE_AGENT) and the task's own (the env section) do not split a group. A group's
return on a task is its runs' at the last eval frame all of them reached, set beside the published
curves at those frames (where its runs share no eval frame, each length is a row of its own).

Across tasks each run counts with that return, normalised by the most its episode can earn
(`episode_max`: for the DMC tasks and toy_reach the episode's control steps, 1,000 for DMC's 500
agent steps at action repeat 2, 100 for the tiny preset's 50; 100 for sand_spray); the report's
table says which. Writes DIR/report.md, DIR/curves.png and DIR/aggregates.png (DIR defaults to
report/).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys

import numpy as np

from elvis_mjx import anchors
from elvis_mjx.config import NOT_THE_AGENT, Config
from tasks import DMC_TASKS, TaskConfig, default_config

TAUS = np.linspace(0.0, 1.0, 21)  # performance-profile thresholds on the normalised score


@dataclasses.dataclass(frozen=True)
class Run:
    path: pathlib.Path
    agent: str
    task: str
    seed: int
    frames: np.ndarray  # int [n] environment frames at each eval
    returns: np.ndarray  # [n] mean eval return there
    max_return: float  # the most one episode can earn (episode_max): the normaliser across tasks
    max_note: str  # how, in words: "500 agent steps x action repeat 2"
    settings: tuple = ()  # (dotted path, value) of every setting of the agent it trains (not NOT_THE_AGENT's)
    label: str = ""  # the agent, and the settings that set its group apart (group_labels)


def episode_max(task: str, env: dict) -> tuple[float, str]:
    """(the most one episode of `task` can earn, how in words) for a run's `env` config section.

    The DMC tasks and toy_reach earn at most 1 per control step (dm_control's rewards lie in [0, 1];
    toy_reach's is 1 - distance / (2 sqrt 2)), summed over the action repeat: an episode earns at
    most its agent steps x the action repeat, 1000 for DMC's 500 agent steps at repeat 2. sand_spray's
    reward is 100 x the fall of the layer's mean deviation (1 on the bare panel, 0 when even) less
    the waste, so its episodes earn at most 100, whatever their length."""
    if task == "sand_spray":
        return 100.0, "100 x the fall of the mean deviation from 1"
    if task not in DMC_TASKS and task != "toy_reach":
        raise ValueError(f"no known maximum return for task {task!r}")
    repeat = int(env.get("action_repeat", 2))
    length = int(env.get("episode_length", 0))
    if not length:  # 0: the task's own (EnvConfig); DMC's is TaskConfig's (no MuJoCo loaded for it)
        length = (TaskConfig() if task in DMC_TASKS else default_config(task)).episode_length
    return float(length * repeat), f"{length} agent steps x action repeat {repeat}, at most 1 per control step"


def load(path: pathlib.Path) -> list[Run]:
    """The runs of a train.py run folder: one, or one per seed of a multi-seed run (--seeds N, whose
    metrics rows hold each seed's value under row["seeds"]), or of a sweep's every point (--sweep:
    its LOGDIR/SETTING=VALUE/ folders); ValueError naming what is missing."""
    path = pathlib.Path(path)
    if not (path / "config.json").exists():
        raise ValueError(f"{path} is not a run folder (no config.json)")
    text = (path / "config.json").read_text()
    cfg = json.loads(text)
    if cfg.get("sweep"):
        from elvis_mjx.io.outputs import Points

        return [
            run
            for folder in Points.of(Config.from_json(text).replace(logdir=str(path))).folders
            for run in load(folder)
        ]
    try:
        flat = Config.from_json(text).flat()
    except (ValueError, TypeError) as err:
        raise ValueError(f"{path / 'config.json'} is unreadable: {err}") from err
    # The env section is the task's (what the run changes of it), not the agent's.
    own = lambda k: k not in NOT_THE_AGENT | {"agent", "task"} and not k.startswith("env.")  # noqa: E731
    settings = tuple(sorted((k, v) for k, v in flat.items() if own(k)))
    rows = []
    if (path / "metrics.jsonl").exists():
        rows = [json.loads(line) for line in (path / "metrics.jsonl").read_text().splitlines() if line.strip()]
    evals = sorted((r["step"], r) for r in rows if "eval/return_mean" in r)
    repeat = cfg.get("env", {}).get("action_repeat", 2)
    try:
        top, note = episode_max(cfg["task"], cfg.get("env", {}))
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from err
    frames = np.array([s * repeat for s, _ in evals], dtype=np.int64)
    seed, seeds = cfg.get("seed", 0), cfg.get("seeds", 1)
    if seeds == 1:
        returns = [np.array([r["eval/return_mean"] for _, r in evals], dtype=np.float64)]
    else:
        per_seed = np.array([r["seeds"]["eval/return_mean"] for _, r in evals], dtype=np.float64).reshape(-1, seeds)
        returns = list(per_seed.T)  # a seed's non-finite eval (null) reads as NaN
    return [
        Run(path, cfg["agent"], cfg["task"], seed + i, frames, ret, top, note, settings, cfg["agent"])
        for i, ret in enumerate(returns)
    ]


def group_labels(runs: list[Run]) -> list[Run]:
    """The runs, each labelled by its agent and the settings in which its agent's runs differ
    ("elvis (ac.entropy 0.0003, wm.deter 2048)"), or by its agent alone where they all agree."""
    out = []
    for run in runs:
        mine = [r for r in runs if r.agent == run.agent]
        differ = sorted({k for r in mine for k, v in set(r.settings) ^ set(run.settings)})
        own = dict(run.settings)
        shown = ", ".join(f"{k} {own.get(k, '–')}" for k in differ)
        out.append(dataclasses.replace(run, label=f"{run.agent} ({shown})" if shown else run.agent))
    return out


def at_shared_frames(runs: list[Run]) -> list[tuple[int, list[Run], np.ndarray]]:
    """[(frames, runs, their returns there)]: the last eval frame every run reached, or, where they
    share none, a row per run length (its runs' last eval frame). Returns are never averaged across
    frames."""
    shared = set.intersection(*(set(r.frames.tolist()) for r in runs))
    if shared:
        f = max(shared)
        return [(f, runs, np.array([r.returns[list(r.frames).index(f)] for r in runs]))]
    rows = []
    for f in sorted({int(r.frames[-1]) for r in runs}):
        mine = [r for r in runs if r.frames[-1] == f]
        rows.append((f, mine, np.array([r.returns[-1] for r in mine])))
    return rows


# ---------------------------------------------------------------- the aggregate statistics


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean of all scores [runs, tasks]: the mean of the middle 50% (rliable's
    `aggregate_iqm`: scipy.stats.trim_mean(.., 0.25) over the flattened scores)."""
    x = np.sort(np.asarray(scores, np.float64).ravel())
    n = len(x)
    lo = int(np.floor(0.25 * n))  # trim_mean cuts int(0.25 n) from each end
    return float(x[lo : n - lo].mean())


def optimality_gap(scores: np.ndarray, gamma: float = 1.0) -> float:
    """Mean shortfall below gamma: mean(max(gamma - score, 0))."""
    return float(np.mean(np.maximum(gamma - np.asarray(scores, np.float64), 0.0)))


def profile(scores: np.ndarray, taus: np.ndarray = TAUS) -> np.ndarray:
    """Performance profile [len(taus)]: the fraction of run-task scores above each tau."""
    x = np.asarray(scores, np.float64).ravel()
    return np.array([np.mean(x > t) for t in taus])


def stratified_bootstrap(scores: np.ndarray, stat, reps: int = 2000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(point estimate, 95% percentile interval [2, ...]) of stat(scores [runs, tasks]), resampling
    the runs with replacement within each task (rliable's StratifiedBootstrap)."""
    scores = np.asarray(scores, np.float64)
    rng = np.random.default_rng(seed)
    runs, tasks = scores.shape
    point = np.asarray(stat(scores))
    draws = []
    for _ in range(reps):
        idx = rng.integers(0, runs, (runs, tasks))
        draws.append(np.asarray(stat(np.take_along_axis(scores, idx, 0))))
    return point, np.percentile(np.stack(draws), [2.5, 97.5], axis=0)


def mean_interval(values: np.ndarray, reps: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """(mean, lo, hi): the mean of `values` [runs] and its 95% bootstrap interval."""
    point, ci = stratified_bootstrap(np.asarray(values, np.float64)[:, None], np.mean, reps, seed)
    return float(point), float(ci[0]), float(ci[1])


# ---------------------------------------------------------------- the report


def score_matrix(runs: list[Run], tasks: list[str]) -> np.ndarray:
    """[runs per task, tasks] scores of one group: each run's return at the group's last shared eval
    frame on that task (at_shared_frames; its longest row where they share none) over its episode's
    maximum (Run.max_return); tasks with fewer runs are filled by resampling their own runs
    (deterministically, cycling), as the matrix must be full."""
    cols = []
    for t in tasks:
        _, mine, returns = at_shared_frames([r for r in runs if r.task == t and len(r.returns)])[-1]
        cols.append(returns / np.array([r.max_return for r in mine]))
    n = max(len(c) for c in cols)
    return np.array([[c[i % len(c)] for i in range(n)] for c in cols]).T


def report(runs: list[Run], out: pathlib.Path, reps: int = 2000) -> str:
    out.mkdir(parents=True, exist_ok=True)
    runs = group_labels([r for r in runs if len(r.returns)])
    if not runs:
        raise ValueError("no run has an evaluation yet")
    agents = sorted({r.label for r in runs})
    tasks = sorted({r.task for r in runs})
    lines = ["## Per task: last eval return (mean over runs, 95% bootstrap interval)", ""]
    lines += [
        "| task | agent | runs | frames | return | episode max | DreamerV3 | TD-MPC2 | DrQ-v2 |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for t in tasks:
        for a in agents:
            group = [r for r in runs if r.task == t and r.label == a]
            for frames, mine, returns in at_shared_frames(group) if group else []:
                m, lo, hi = mean_interval(returns, reps)
                pub = [anchors.at(name, t, frames) for name in anchors.NAMES]
                cells = ["–" if np.isnan(v) else f"{v:.1f}" for v in pub]
                tops = " / ".join(f"{v:,.0f}" for v in sorted({r.max_return for r in mine}))
                lines.append(
                    f"| {t} | {a} | {len(mine)} | {frames:,} | {m:.1f} [{lo:.1f}, {hi:.1f}] | {tops} | "
                    + " | ".join(cells)
                    + " |"
                )
    lines += [
        "",
        "## Across tasks (normalised by the episode's maximum return, stratified bootstrap over runs, 95% intervals)",
    ]
    notes = "; ".join(
        f"{t} {v:,.0f} ({how})" for t, v, how in sorted({(r.task, r.max_return, r.max_note) for r in runs})
    )
    lines += ["", f"Each run's last eval return over the most its episode can earn (episode max): {notes}.", ""]
    lines += ["| agent | runs x tasks | IQM | optimality gap |", "|---|---|---|---|"]
    profiles = {}
    for a in agents:
        mine = [r for r in runs if r.label == a]
        its = sorted({r.task for r in mine})
        s = score_matrix(mine, its)
        q, q_ci = stratified_bootstrap(s, iqm, reps)
        g, g_ci = stratified_bootstrap(s, optimality_gap, reps)
        profiles[a] = stratified_bootstrap(s, profile, reps)
        interval = lambda v, ci: f"{v:.3f} [{ci[0]:.3f}, {ci[1]:.3f}]"  # noqa: E731
        lines.append(f"| {a} | {s.shape[0]} x {s.shape[1]} | {interval(q, q_ci)} | {interval(g, g_ci)} |")
    lines += ["", "Returns here are evaluation episodes' (no exploration noise); the published DreamerV3 curve is of"]
    lines += ["its training episodes, TD-MPC2's and DrQ-v2's of evaluation episodes."]
    lines += ["", "Published curves: " + "; ".join(f"{anchors.LABELS[n]}: {anchors.source(n)}" for n in anchors.NAMES)]
    text = "\n".join(lines) + "\n"
    (out / "report.md").write_text(text)
    _figures(runs, tasks, agents, profiles, out, reps)
    return text


def _figures(runs, tasks, agents, profiles, out: pathlib.Path, reps: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(tasks), figsize=(4.5 * len(tasks), 3.4), squeeze=False)
    for ax, t in zip(axes[0], tasks, strict=True):
        reach = max(r.frames[-1] for r in runs if r.task == t)
        for a in agents:
            mine = [r for r in runs if r.task == t and r.label == a]
            if not mine:
                continue
            grid = sorted(set.intersection(*(set(r.frames.tolist()) for r in mine)))
            if not grid:
                continue
            vals = np.array([[r.returns[list(r.frames).index(f)] for f in grid] for r in mine])
            stats = [mean_interval(vals[:, i], reps) for i in range(len(grid))]
            label = f"{a} ({len(mine)} run{'s' * (len(mine) != 1)})"
            (line,) = ax.plot(grid, [s[0] for s in stats], marker="o", ms=3, label=label)
            ax.fill_between(grid, [s[1] for s in stats], [s[2] for s in stats], alpha=0.2, color=line.get_color())
        for name in anchors.NAMES:
            c = anchors.curve(name, t)
            if c is not None:
                keep = c.frames <= max(1.5 * reach, 100_000)
                ax.plot(c.frames[keep], c.mean[keep], ls="--", lw=1, label=anchors.LABELS[name])
        ax.set_title(t)
        ax.set_xlabel("environment frames")
        ax.set_ylabel("eval return")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(4.5, 3.4))
    for a, (point, ci) in profiles.items():
        (line,) = ax.plot(TAUS, point, label=a)
        ax.fill_between(TAUS, ci[0], ci[1], alpha=0.2, color=line.get_color())
    ax.set_xlabel("normalised score τ")
    ax.set_ylabel("fraction of runs with score > τ")
    ax.set_title("performance profile")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "aggregates.png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m elvis_mjx.report", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("runs", nargs="+", type=pathlib.Path, help="train.py run folders")
    p.add_argument(
        "--out", type=pathlib.Path, default=pathlib.Path("report"), help="where report.md and the figures go"
    )
    p.add_argument("--reps", type=int, default=2000, help="bootstrap resamples")
    a = p.parse_args(argv)
    try:
        runs = [run for d in a.runs for run in load(d)]
        text = report(runs, a.out, a.reps)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(text, end="")
    print(f"figures: {a.out / 'curves.png'}, {a.out / 'aggregates.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
