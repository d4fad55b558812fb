"""The DMC-100k campaign (issue 42): six tasks from 64 x 64 pixels at the default preset, ELVIS first,
then DreamerV3- and TD-MPC2-mode in the same pipeline, each cell two seeds, one program a seed (on
a GPU `--seeds` makes fewer agent steps/s in all than a lone run: docs/BENCHMARKS.md), run lease by
lease and kept as text under results/dmc100k/AGENT/TASK/seedS/ (config.json + metrics.jsonl).

    python bench/campaign.py table                          # the cells: done, short, missing; published means
    python bench/campaign.py next --lease 1500 --sps 87     # a bench/gpu.sh runs file of the cells that fit
    python bench/campaign.py collect RUNS_DIR               # a lease's runs (gpu.sh's runs.tgz, unpacked) into results/

A seed is done when its run reached 100k frames (50k agent steps at action repeat 2) with an
evaluation there, a cell when both seeds are. `next` starts only runs that can get there in the
lease: with --sps agent steps/s of one program alone on the card and k programs sharing it at
--sps / k each, it takes the largest k whose runs end inside the lease (less --compile seconds),
the missing seeds of the cells in the table's order.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import shutil
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from elvis_mjx import anchors  # noqa: E402

RESULTS = ROOT / "results" / "dmc100k"
TASKS = ("cartpole_swingup", "walker_stand", "cheetah_run", "finger_spin", "reacher_easy", "ball_in_cup_catch")
AGENTS = ("elvis", "dreamerv3", "tdmpc2")  # ELVIS's row first: the baselines' cells come after it
STEPS, FRAMES, SEEDS = 50_000, 100_000, (0, 1)
COMMON = (
    f"--preset default --num-envs 16 --steps {STEPS} --eval-every 10000 --eval-episodes 10 "
    "--chunk-steps 50 --checkpoint-every 100000 --keep-checkpoints 1 --checkpoint-replay false --video false "
    "--tensorboard false --progress false --rollouts false"
)


def rows(run: pathlib.Path) -> list[dict]:
    f = run / "metrics.jsonl"
    return [json.loads(x) for x in f.read_text().splitlines() if x.strip()] if f.exists() else []


def final_eval(run: pathlib.Path) -> float | None:
    """The run's eval return at 50k agent steps, or None while it is short of it."""
    for r in rows(run):
        if "eval/return_mean" in r and r["step"] >= STEPS:
            return float(r["eval/return_mean"])
    return None


def seed_dir(agent: str, task: str, seed: int) -> pathlib.Path:
    """results/dmc100k/AGENT/TASK/seedS/: where a seed's run is kept."""
    return RESULTS / agent / task / f"seed{seed}"


def run_name(agent: str, task: str, seed: int) -> str:
    """A seed's run folder on the card (AGENT__TASK__seedS), whose parts `collect` reads back."""
    return f"{agent}__{task}__seed{seed}"


def cells() -> list[tuple[str, str]]:
    return [(a, t) for a in AGENTS for t in TASKS]


def table() -> str:
    out = [
        "| agent | task | seeds | mean at 100k frames (per seed) | reached | DreamerV3 published | TD-MPC2 published |"
    ]
    out.append("|---|---|---:|---|---:|---:|---:|")
    for agent, task in cells():
        runs = [seed_dir(agent, task, s) for s in SEEDS]
        done = [x for x in map(final_eval, runs) if x is not None]
        reached = [max((r["step"] for r in rows(run)), default=0) for run in runs]
        pub = [anchors.at(n, task, FRAMES) for n in ("dreamerv3_dmc_vision", "tdmpc2_pixels")]
        mean = f"{sum(done) / len(done):.1f} ({', '.join(f'{x:.1f}' for x in done)})" if done else "–"
        frames = " / ".join(f"{2 * n:,}" for n in reached) + " frames" if any(reached) else "–"
        cell = [agent, task, len(done), mean, frames]
        out.append("| " + " | ".join(map(str, cell + [f"{p:.1f}" if p == p else "–" for p in pub])) + " |")
    return "\n".join(out)


def next_runs(lease: float, sps: float, compile_s: float) -> list[str]:
    """gpu.sh runs-file lines for the missing seeds that can reach 100k frames in the lease."""
    missing = [(a, t, s) for a, t in cells() for s in SEEDS if final_eval(seed_dir(a, t, s)) is None]
    k = max((k for k in range(1, len(missing) + 1) if STEPS / (sps / k) + compile_s <= lease), default=0)
    runs = [f"{run_name(a, t, s)} --agent {a} --task {t} --seed {s}" for a, t, s in missing[:k]]
    return [f"common: {COMMON}"] + runs if k else []


def collect(runs_dir: pathlib.Path) -> list[str]:
    """Copies each run's config.json + metrics.jsonl (NAME = AGENT__TASK__seedS) into
    results/dmc100k/AGENT/TASK/seedS/; a finished seed is not replaced by a run cut short."""
    kept = []
    for run in sorted(p for p in runs_dir.iterdir() if p.is_dir() and p.name.count("__") == 2):
        agent, task, seed = run.name.split("__")
        dest = seed_dir(agent, task, int(seed.removeprefix("seed")))
        if final_eval(dest) is not None and final_eval(run) is None:
            continue
        dest.mkdir(parents=True, exist_ok=True)
        for name in ("config.json", "metrics.jsonl"):
            shutil.copy(run / name, dest / name)
        kept.append(f"{dest.relative_to(RESULTS)}: {'done' if final_eval(dest) is not None else 'short'}")
    return kept


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    sub.add_parser("table", help="the campaign's cells")
    n = sub.add_parser("next", help="a bench/gpu.sh runs file of the next cells that fit a lease")
    n.add_argument("--lease", type=float, required=True, help="seconds the runs may take")
    n.add_argument("--sps", type=float, required=True, help="agent steps/s of one program alone on the card")
    n.add_argument("--compile", type=float, default=240, help="seconds of start-up and compiling per run")
    c = sub.add_parser("collect", help="a lease's runs into results/dmc100k/")
    c.add_argument("runs_dir", type=pathlib.Path)
    a = p.parse_args()
    if a.cmd == "table":
        print(table())
    elif a.cmd == "next":
        lines = next_runs(a.lease, a.sps, a.compile)
        if not lines:
            print(
                f"error: no missing seed reaches {FRAMES:,} frames in {a.lease:.0f} s at {a.sps} agent steps/s",
                file=sys.stderr,
            )
            return 1
        print("\n".join(lines))
    else:
        print("\n".join(collect(a.runs_dir)) or "nothing to collect")
    return 0


if __name__ == "__main__":
    sys.exit(main())
