"""brax's PPO on a task through tasks.brax_env, from the state vector and from pixels: eval return
vs env steps and training env steps/s, written as JSON and a figure.

    python bench/brax_ppo.py                                   # GPU: state then pixels, cartpole_balance
    python bench/brax_ppo.py --obs state --task cartpole_swingup --timesteps 20000000
    python bench/brax_ppo.py --smoke                           # CPU: a few iterations of each

Pixels use brax's vision PPO networks (a CNN per view) and env-side action repeat (brax renders
once per agent step only that way); the state runs repeat in brax's wrapper. Both count env steps
in agent steps x action repeat, as brax does. Settings follow MuJoCo Playground's DM Control Suite
PPO defaults, scaled to one GPU stretch; --smoke shrinks everything for a CPU check.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from bench.common import device_line, save  # noqa: E402
from tasks.brax_env import BraxEnv  # noqa: E402  (before brax's trainers: supplies a removed JAX API)

SETTINGS = {
    "state": dict(
        num_timesteps=20_000_000,
        num_envs=2048,
        batch_size=1024,
        unroll_length=30,
        num_minibatches=32,
        num_updates_per_batch=16,
        learning_rate=1e-3,
        entropy_cost=1e-2,
        discounting=0.995,
        reward_scaling=10.0,
        normalize_observations=True,
        num_evals=10,
    ),
    "pixels": dict(
        num_timesteps=5_000_000,
        num_envs=1024,
        batch_size=256,
        unroll_length=10,
        num_minibatches=8,
        num_updates_per_batch=8,
        learning_rate=3e-4,
        entropy_cost=1e-2,
        discounting=0.97,
        reward_scaling=1.0,
        normalize_observations=False,
        num_evals=10,
    ),
}
SMOKE = dict(
    num_timesteps=800,
    num_envs=8,
    batch_size=8,
    unroll_length=5,
    num_minibatches=2,
    num_updates_per_batch=1,
    num_evals=2,
)


def train_one(task: str, obs: str, settings: dict, action_repeat: int, episode_length: int, seed: int) -> dict:
    from brax.training.agents.ppo import networks_vision
    from brax.training.agents.ppo import train as ppo

    pixels = obs == "pixels"
    env = BraxEnv(task, obs_type=obs, action_repeat=action_repeat if pixels else 1)
    extra = {}
    if pixels:
        extra = dict(vision=True, network_factory=networks_vision.make_ppo_networks_vision)
    rows, t0 = [], time.time()

    def progress(step, metrics):
        rows.append({"env_steps": int(step), "seconds": time.time() - t0, **{k: float(v) for k, v in metrics.items()}})
        print(
            f"{obs} {step:>10d} eval return {float(metrics.get('eval/episode_reward', float('nan'))):8.1f}", flush=True
        )

    ppo.train(
        environment=env,
        episode_length=episode_length // (action_repeat if pixels else 1),
        action_repeat=1 if pixels else action_repeat,
        num_eval_envs=min(128, settings["num_envs"]),
        seed=seed,
        progress_fn=progress,
        **extra,
        **settings,
    )
    # Training throughput: env steps between the first and last eval over the wall time between them
    # (the first interval includes compilation, so it is left out where there are more).
    a, b = (rows[1], rows[-1]) if len(rows) > 2 else (rows[0], rows[-1])
    sps = (b["env_steps"] - a["env_steps"]) / max(b["seconds"] - a["seconds"], 1e-9)
    return {"task": task, "obs": obs, "settings": settings, "rows": rows, "env_steps_per_s": sps}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="cartpole_balance")
    p.add_argument("--obs", nargs="*", default=["state", "pixels"], choices=["state", "pixels"])
    p.add_argument("--timesteps", type=int, default=None, help="env steps per run (default: per obs type)")
    p.add_argument("--action-repeat", type=int, default=2, help="DMC benchmark's 2")
    p.add_argument("--episode-length", type=int, default=1000, help="control steps per episode (DMC's 1000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--smoke", action="store_true", help="tiny settings: a CPU check that both paths run")
    a = p.parse_args()
    out = []
    for obs in a.obs:
        settings = {**SETTINGS[obs], **(SMOKE if a.smoke else {})}
        if a.timesteps:
            settings["num_timesteps"] = a.timesteps
        episode_length = 50 if a.smoke else a.episode_length
        out.append(train_one(a.task, obs, settings, a.action_repeat, episode_length, a.seed))
        print(f"{obs}: {out[-1]['env_steps_per_s']:.0f} env steps/s")
    header = ["task", "obs", "env steps", "final eval return", "env steps/s (training)"]
    rows = [
        [
            r["task"],
            r["obs"],
            r["rows"][-1]["env_steps"],
            r["rows"][-1].get("eval/episode_reward"),
            r["env_steps_per_s"],
        ]
        for r in out
    ]
    text = f"## brax PPO through tasks.brax_env\n\n{device_line()}\n\n| " + " | ".join(header) + " |\n"
    text += (
        "|"
        + "---|" * len(header)
        + "\n"
        + "".join(
            "| " + " | ".join(f"{c:.1f}" if isinstance(c, float) else str(c) for c in row) + " |\n" for row in rows
        )
    )
    print(text)
    save(
        "brax_ppo",
        text,
        [{**dict(zip(header, row, strict=True)), "curve": r["rows"]} for row, r in zip(rows, out, strict=True)],
        header,
    )
    figure(out, pathlib.Path(os.environ.get("OUT") or pathlib.Path(__file__).parent / "out") / f"brax_ppo_{a.task}.png")


def figure(runs: list[dict], path: pathlib.Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for r in runs:
        pts = [(row["env_steps"], row["eval/episode_reward"]) for row in r["rows"] if "eval/episode_reward" in row]
        ax.plot(*zip(*pts, strict=True), marker="o", label=f"{r['obs']} ({r['env_steps_per_s']:.0f} env steps/s)")
    ax.set_xlabel("env steps (control steps)")
    ax.set_ylabel("eval episode return")
    ax.set_title(f"brax PPO on {runs[0]['task']} (tasks.brax_env)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
