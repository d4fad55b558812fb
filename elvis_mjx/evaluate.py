"""Evaluate a trained run's checkpoint: N episodes in parallel, their return as mean ± std.

    python -m elvis_mjx.evaluate RUN_DIR                       # newest verified checkpoint, the run's episodes
    python -m elvis_mjx.evaluate RUN_DIR --episodes 20 --checkpoint 50000 --video

Works for every agent (the run's config.json says which). The run's own files are not touched:
the results go to RUN_DIR/evaluate-STEP/ (or --out): result.json, config.json, rollouts/ (env 0's
episode, for `python -m viewer RUN_DIR/evaluate-STEP`) and, with --video, videos/. The episodes run
as the run's own evaluations do: the planner (or actor) in eval mode, no exploration noise. At the
run's own episode count (the default) the evaluation is the program train.py compiled, read from the
compile cache (only the small programs that set up its carry compile); another --episodes compiles
its own. A missing run, an unknown step or a checkpoint that fails verification prints one line and
exits 2.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

from elvis_mjx.io import xla_cache

EXIT_BAD_INPUT = 2


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m elvis_mjx.evaluate", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("run_dir", type=pathlib.Path, help="a train.py run folder (config.json, checkpoints/)")
    p.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="episodes, run in parallel (default: the run's --eval-episodes, whose evaluation program "
        "train.py compiled and cached; another count compiles its own)",
    )
    p.add_argument("--checkpoint", type=int, default=None, help="agent step of the checkpoint (default: newest)")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed of the episodes (default 0)")
    p.add_argument(
        "--seed-index",
        type=int,
        default=0,
        help="which run of a multi-seed run (--seeds N): 0 to N-1; of a sweep (--sweep), runs are point-major: "
        "run r is point r // N, seed r %% N (default 0)",
    )
    p.add_argument("--video", action="store_true", help="also write env 0's episode as an mp4")
    p.add_argument("--out", type=pathlib.Path, default=None, help="output folder (default RUN_DIR/evaluate-STEP)")
    xla_cache.add_flags(p)
    return p


class BadInput(Exception):
    pass


def load_run(run_dir: pathlib.Path, episodes: int | None, step: int | None = None, seed_index: int = 0):
    """(config, trainer, checkpoint step, carry) of a run, set up to evaluate `episodes` at once
    (None: the run's own eval_episodes);
    the replay is neither allocated at its size nor read. Of a multi-seed run, the seed at
    `seed_index`, as a lone run (the config's seed is then that seed's, its seeds 1; of a sweep, the
    run's point's settings)."""
    import jax

    from elvis_mjx.config import Config
    from elvis_mjx.io.checkpoint import Checkpointer, CheckpointError
    from elvis_mjx.training.loop import make_trainer, select_seed

    try:
        cfg = Config.of_run(run_dir)
    except ValueError as err:
        raise BadInput(str(err)) from err
    episodes = cfg.eval_episodes if episodes is None else episodes
    if episodes < 1:
        raise BadInput("--episodes must be >= 1")
    small = cfg.num_envs * (cfg.train.seq_len + 1)  # the restored replay is not needed: the least that fits
    cfg = cfg.replace(eval_episodes=episodes, resume=False).set({"train.replay_capacity": small})
    ckpt = Checkpointer(run_dir / "checkpoints", include_replay=False)
    try:
        if step is not None and step not in ckpt.manager.all_steps():
            have = ", ".join(map(str, sorted(ckpt.manager.all_steps()))) or "none"
            raise BadInput(f"no checkpoint at step {step} in {run_dir}/checkpoints (have: {have})")
        try:
            trainer = make_trainer(cfg)
        except (ValueError, MemoryError) as err:
            raise BadInput(str(err)) from err
        carry = trainer.shard(jax.jit(trainer.init)(trainer.seed_keys(cfg.seed)))
        try:
            got, carry = ckpt.restore(carry, step=step)
        except CheckpointError as err:
            raise BadInput(str(err)) from err
    finally:
        ckpt.close()
    try:
        carry = select_seed(carry, seed_index, cfg.runs)
    except ValueError as err:
        raise BadInput(str(err)) from err
    if cfg.runs > 1:  # the chosen run alone, as the lone run it stands for (its settings in its config)
        cfg = cfg.lone(seed_index)
        trainer = make_trainer(cfg)
        carry = trainer.shard(carry.replace(agent=carry.agent.replace(settings={})))
    return cfg, trainer, got, carry


def evaluate_run(
    run_dir: pathlib.Path, episodes: int | None, step: int | None = None, key=None, log=print, seed_index: int = 0
):
    """(config, checkpoint step, returns [episodes], env 0's records, extra metrics) of one run;
    `key` (default PRNGKey(0)) draws the episodes' starts and the agent's sampling."""
    import jax
    import numpy as np

    cfg, trainer, got, carry = load_run(run_dir, episodes, step, seed_index)
    log(f"{run_dir}: {cfg.task} ({cfg.agent}), checkpoint at {got} agent steps, {cfg.eval_episodes} episodes")
    key = jax.random.PRNGKey(0) if key is None else key
    returns, recs, extra = trainer.evaluate(carry.agent, key)
    recs = jax.tree.map(np.asarray, recs)
    extra = {k: float(np.mean(v)) for k, v in extra.items()}
    return cfg, got, np.asarray(returns), recs, extra


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    xla_cache.setup(args)  # the programs train.py compiled, from its cache
    import jax
    import numpy as np

    from elvis_mjx.io import outputs, rollout

    try:
        key = jax.random.PRNGKey(args.seed)
        cfg, step, returns, recs, extra = evaluate_run(
            args.run_dir, args.episodes, args.checkpoint, key, seed_index=args.seed_index
        )
    except BadInput as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    out = args.out or args.run_dir / f"evaluate-{step}"
    (out / "rollouts").mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(cfg.to_json())
    rollout.write(out / "rollouts" / f"eval_{step:09d}.npz", cfg.task, step, recs, returns)
    if args.video:
        (out / "videos").mkdir(exist_ok=True)
        outputs.write_video(out / "videos" / f"eval_{step:09d}.mp4", recs.obs, recs.recon)  # recon None: obs alone
    result = {
        "run": str(args.run_dir),
        "task": cfg.task,
        "agent": cfg.agent,
        "checkpoint_step": step,
        "seed": cfg.seed,
        "episodes": int(returns.size),
        "return_mean": float(returns.mean()),
        "return_std": float(returns.std()),
        "returns": [float(r) for r in returns],
        **{f"eval/{k}": v for k, v in extra.items()},
    }
    (out / "result.json").write_text(json.dumps(result, indent=2))
    print(f"return {returns.mean():.1f} ± {returns.std():.1f} over {returns.size} episodes (min {np.min(returns):.1f})")
    print(f"outputs in {out}; view them: python -m viewer {out}")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    import os

    os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
    sys.exit(main())
