"""Train ELVIS on a batched MJX task from pixels.

    python train.py --task cheetah_run --num-envs 16
    python train.py --preset tiny                      # minutes on a CPU
    python train.py --logdir runs/x --resume           # continue from the latest checkpoint
    python train.py --time-limit 540                   # checkpoint and stop after 9 minutes
    python train.py --task walker_walk --dry-run       # what it would do, checked; nothing written

SIGTERM or Ctrl-C also checkpoint and stop at the next chunk boundary (a second one stops at once).

Every flag is a setting of `elvis_mjx.config.Config` (see --help): the run's own (`--num-envs`)
or one of a section's (`--planner.modes`, `--train.batch-size`). Outputs in --logdir: config.json,
metrics.jsonl, tb/ (TensorBoard), curves.png, videos/, rollouts/ (for `python -m viewer`),
checkpoints/. Bad input prints one line and exits with code 2 without touching existing files.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import signal
import sys
import tempfile
import threading
import time

from elvis_mjx.io import runlock

EXIT_BAD_INPUT = 2


def _bool(text: str) -> bool:
    low = text.lower()
    if low in ("1", "true", "yes", "on"):
        return True
    if low in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected a boolean, got {text!r}")


class _Parser(argparse.ArgumentParser):
    """argparse with its errors in one line (no usage block), and a hint for a setting named
    without its section (`--modes` for `--planner.modes`)."""

    def error(self, message: str):
        from elvis_mjx.config import near

        hint = ""
        if message.startswith("unrecognized arguments:"):
            for arg in message.split(":", 1)[1].split():
                flag = arg.split("=")[0]
                found = near(flag.lstrip("-").replace("-", "_")) if flag.startswith("--") else []
                if found:
                    hint = f" ({flag} is {' or '.join('--' + p.replace('_', '-') for p in found)})"
                    break
        self.exit(2, f"error: {message}{hint}\n")


def build_parser() -> argparse.ArgumentParser:
    from elvis_mjx.config import SECTIONS, Config, settings
    from elvis_mjx.presets import PRESETS, make_config

    p = _Parser(
        description="Train ELVIS (GMM-MPPI + UCB-gated lambda returns on an RSSM) on MJX tasks from pixels.",
        epilog="Each flag shows the dataclass default (what --preset paper keeps) and, where they differ, "
        "the value of the tiny and default presets (elvis_mjx/presets.py; --agent dreamerv3 brings "
        "its own settings, elvis_mjx/agents/AGENT.py DEFAULTS). A flag given here wins over both.",
        usage="%(prog)s [--preset NAME[,NAME...]] [--task TASK] [--num-envs N] [--SETTING VALUE ...]",
        allow_abbrev=False,
    )
    p.add_argument(
        "--preset",
        default=None,
        help=f"base settings, comma-separated to stack ({', '.join(PRESETS)}): tiny (CPU/CI), default, "
        "paper (the reference's schedule, 2 updates of 16 x 64 per env step); "
        "without it: tiny when JAX sees no accelerator, else default",
    )
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="say what the run would do (preset, device, replay size, logdir, the checkpoint a resume "
        "would start from) after every check that needs no training, then exit without writing anything",
    )
    defaults = Config()
    presets = {name: make_config(name) for name in ("tiny", "default")}
    groups = {"": p.add_argument_group("run, evaluation and outputs")}
    for name in SECTIONS:
        cls = type(getattr(defaults, name))
        doc = " ".join((cls.__doc__ or cls.__name__).split())
        groups[name] = p.add_argument_group(
            f"--{name}.*: {doc.split(' (the `')[0].rstrip('.')}", f"{cls.__module__}.{cls.__name__}"
        )
    for s in settings():
        value = defaults.get(s.path)
        shown = f"default {value!r}" if value != "" else "default: none"
        differ = [f"--preset {n}: {c.get(s.path)!r}" for n, c in presets.items() if c.get(s.path) != value]
        help_text = f"{s.help} ({'; '.join([shown, *differ])})".replace("%", "%%")
        group = groups[s.path.split(".")[0] if "." in s.path else ""]
        meta = s.type.__name__.upper()
        if s.type is bool:
            group.add_argument(s.flag, type=_bool, nargs="?", const=True, dest=s.path, help=help_text, metavar=meta)
        else:
            group.add_argument(s.flag, type=s.type, dest=s.path, help=help_text, metavar=meta)
    return p


class BadInput(Exception):
    pass


def default_logdir(task: str, agent: str, preset: str) -> pathlib.Path:
    """runs/TASK-AGENT-PRESET-YYYYmmdd-HHMMSS, a new folder per run (-2, -3.. within one second)."""
    base = pathlib.Path("runs") / f"{task}-{agent}-{preset}-{time.strftime('%Y%m%d-%H%M%S')}"
    path, n = base, 2
    while path.exists():
        path, n = base.with_name(f"{base.name}-{n}"), n + 1
    return path


def earlier_outputs(logdir: pathlib.Path) -> list[str]:
    """The files of an earlier run in logdir (a fresh run must not mix its rows into them)."""
    names = [n for n in ("config.json", "metrics.jsonl") if (logdir / n).exists()]
    ckpts = logdir / "checkpoints"
    if ckpts.is_dir() and any(ckpts.iterdir()):
        names.append("checkpoints/")
    return names


def settings_given(args: argparse.Namespace) -> dict:
    """{dotted path: value} of the config settings given on the command line."""
    return {k: v for k, v in vars(args).items() if k not in ("preset", "dry_run") and v is not None}


def resolve_config(args: argparse.Namespace):
    import jax

    import tasks
    from elvis_mjx.config import RESUMABLE, Config
    from elvis_mjx.presets import make_config

    overrides = settings_given(args)
    preset = args.preset or ("default" if any(d.platform != "cpu" for d in jax.devices()) else "tiny")
    if overrides.get("resume"):
        if not overrides.get("logdir"):
            raise BadInput("--resume needs --logdir RUN_DIR (the run to continue)")
        logdir = pathlib.Path(overrides["logdir"])
        try:
            old = Config.of_run(logdir)
        except ValueError as err:
            raise BadInput(f"--resume: {err}") from err
        # The saved run defines the config; only resumable settings may be overridden.
        clash = {k: (old.get(k), v) for k, v in overrides.items() if k not in RESUMABLE and old.get(k) != v}
        if clash:
            detail = ", ".join(f"{k}: run has {a!r}, got {b!r}" for k, (a, b) in clash.items())
            raise BadInput(f"--resume: config does not match the run in {logdir} ({detail})")
        cfg = old.set({k: v for k, v in overrides.items() if k in RESUMABLE})
        if cfg.task not in tasks.names():
            raise BadInput(f"--resume: the run's task {cfg.task!r} is not one of: {', '.join(tasks.names())}")
        print(f"resuming the run in {logdir}")
    else:
        try:
            cfg = make_config(preset, overrides)
        except ValueError as err:
            raise BadInput(str(err)) from err
        if cfg.task not in tasks.names():
            raise BadInput(f"unknown task {cfg.task!r}; valid tasks: {', '.join(tasks.names())}")
        logdir = (
            pathlib.Path(cfg.logdir) if cfg.logdir else default_logdir(cfg.task, cfg.agent, preset.replace(",", "+"))
        )
        cfg = cfg.replace(logdir=str(logdir))
        why = "given" if args.preset else ("an accelerator is visible" if preset == "default" else "no accelerator")
        print(f"preset {preset} ({why}), agent {cfg.agent}, logdir {logdir}")
        found = earlier_outputs(logdir)
        if found:
            hint = (
                f"continue it with --resume --logdir {logdir}"
                if "checkpoints/" in found
                else "it has no checkpoint to resume; remove it"
            )
            raise BadInput(f"{logdir} holds an earlier run ({', '.join(found)}); {hint}, or choose another --logdir")
    return cfg


class StopRequest:
    """Set by SIGTERM/SIGINT: the loop checkpoints at the next chunk boundary and returns."""

    def __init__(self):
        self.signal = None

    def __call__(self, signum, frame):
        if self.signal is not None:  # a second signal: stop now, losing at most the running chunk
            raise KeyboardInterrupt
        self.signal = signal.Signals(signum).name


def trained_steps(cfg) -> int:
    """The agent steps a run trains: --steps rounded up to whole chunks."""
    per_chunk = cfg.chunk_steps * cfg.num_envs
    return -(-cfg.steps // per_chunk) * per_chunk


def build_trainer(cfg, log=print):
    """The run's Trainer; bad input (num_envs vs devices, a replay that cannot fit, a missing or bad
    asset folder) raises BadInput. Logs the startup line."""
    import jax

    from elvis_mjx.training.loop import make_trainer
    from tasks.assets import AssetError

    try:
        trainer = make_trainer(cfg)
    except (ValueError, MemoryError, AssetError) as err:
        raise BadInput(str(err)) from err
    log(
        f"task {cfg.task}: "
        + (f"{cfg.seeds} seeds ({cfg.seed} to {cfg.seed + cfg.seeds - 1}) x " if cfg.seeds > 1 else "")
        + f"{cfg.num_envs} envs on {len(trainer.mesh.devices)} {jax.devices()[0].platform} device(s); "
        f"replay {cfg.train.replay_capacity} transitions{' per seed' if cfg.seeds > 1 else ''} = "
        f"{trainer.replay_bytes / 2**20:.0f} MiB on device{' for all seeds' if cfg.seeds > 1 else ''}; "
        f"{cfg.updates_per_step:g} updates of {cfg.train.batch_size} x {cfg.train.seq_len} per agent step "
        f"(replay ratio {cfg.replay_ratio:.0f}); "
        f"updates {'after each chunk (host)' if trainer.host_updates else 'inside the chunk scan'}"
    )
    per_chunk, total = cfg.chunk_steps * cfg.num_envs, trained_steps(cfg)
    if total != cfg.steps:
        log(
            f"--steps {cfg.steps} rounds up to {total} agent steps: a run moves in whole chunks of "
            f"{cfg.chunk_steps} loop steps x {cfg.num_envs} envs = {per_chunk} agent steps (--chunk-steps)"
        )
    seed = cfg.train.seed_steps
    if cfg.pretrain_update_count and seed % per_chunk:
        log(
            f"the seed phase lasts {-(-seed // per_chunk) * per_chunk} agent steps, not --train.seed-steps {seed}: "
            f"the seed pretraining runs between chunks of {per_chunk} agent steps (--chunk-steps)"
        )
    return trainer


def dry_run(cfg, log=print) -> None:
    """Every check of a start that needs no training (config, task, devices, memory, the checkpoint
    a resume would start from), then what the run would do. Writes nothing."""
    from elvis_mjx.io.checkpoint import CheckpointError, newest_verified, saved_steps

    build_trainer(cfg, log)
    logdir = pathlib.Path(cfg.logdir)
    writable_parent(logdir)
    if cfg.resume:
        folder = (logdir / "checkpoints").absolute()
        steps = saved_steps(folder)
        if not steps:
            raise CheckpointError(f"no checkpoint in {folder}")
        found, failed = newest_verified(folder, steps)
        for step, problem in failed:
            log(f"would move checkpoint {folder}/{step} aside: {problem}")
        if found is None:
            raise CheckpointError(f"no checkpoint in {folder} passes verification")
        log(f"would resume {logdir} from its checkpoint at {found} agent steps and train to {cfg.steps}")
    else:
        log(f"would train {trained_steps(cfg)} agent steps into {logdir}")
    log("dry run: nothing trained or written")


def run(cfg, log=print, stop: StopRequest | None = None) -> dict:
    """Trains per `cfg`; returns a summary dict. Raises CheckpointError on a bad checkpoint.

    Stops early, with a checkpoint, after `cfg.time_limit` seconds or once `stop.signal` is set.
    """
    from elvis_mjx.io.checkpoint import Checkpointer

    logdir = pathlib.Path(cfg.logdir)
    created = not logdir.exists()
    lock = take_logdir(logdir)
    try:
        trainer = build_trainer(cfg, log)
    except BadInput:
        lock.close()
        if created:  # leave no trace of a run that never started
            (logdir / runlock.LOCK).unlink(missing_ok=True)
            logdir.rmdir()
        raise
    ckpt = Checkpointer(logdir / "checkpoints", cfg.keep_checkpoints, cfg.checkpoint_replay)
    ckpt.remove_partial()  # a write cut short by an earlier kill: this process holds the folder now
    try:
        return _train(cfg, trainer, ckpt, log, stop)
    finally:
        ckpt.close()  # also on a failed restore: orbax's threads end here, not in interpreter teardown
        lock.close()


def writable_parent(logdir: pathlib.Path) -> None:
    """BadInput unless logdir is, or can be made as, a folder this process may write in."""
    path = logdir.absolute()
    while not path.exists():
        path = path.parent
    if not path.is_dir():
        raise BadInput(f"cannot use --logdir {logdir}: {path} is not a folder")
    try:  # a real write (os.access says yes to root even where nothing can be made, as in /proc)
        tempfile.TemporaryDirectory(dir=path).cleanup()
    except OSError as err:
        raise BadInput(f"cannot use --logdir {logdir}: nothing can be made in {path} ({err.strerror or err})") from None


def take_logdir(logdir: pathlib.Path):
    """Makes the run folder and takes its one-writer lock (elvis_mjx.io.runlock); BadInput if the folder
    cannot be made or written, or another train.py holds it."""
    writable_parent(logdir)
    try:
        logdir.mkdir(parents=True, exist_ok=True)
        return runlock.acquire(logdir)
    except runlock.RunLocked as err:
        raise BadInput(str(err)) from None
    except OSError as err:
        raise BadInput(f"cannot use --logdir {logdir}: {err.strerror or err}") from None


def restore(cfg, trainer, ckpt, log):
    """(carry, the last eval's mean return or nan, TensorBoard's purge step or None): a fresh carry,
    or with --resume the latest checkpoint's, with metrics.jsonl cut back to its step."""
    import jax

    from elvis_mjx.io import outputs

    carry = trainer.shard(jax.jit(trainer.init)(trainer.seed_keys(cfg.seed)))
    if not cfg.resume:
        return carry, float("nan"), None
    step, carry = ckpt.restore(carry)
    log(f"resumed from checkpoint at {step} agent steps")
    # Rows past the checkpoint describe training that is about to be redone: cut them, so the
    # files hold each step once (TensorBoard drops them from its older event files by purge_step).
    rows, dropped = outputs.cut_metrics(pathlib.Path(cfg.logdir) / "metrics.jsonl", step)
    if dropped:
        log(f"metrics.jsonl cut back to step {step} ({dropped} rows after the checkpoint removed)")
    evals = [r["eval/return_mean"] for r in rows if "eval/return_mean" in r]
    return carry, evals[-1] if evals else float("nan"), step + 1


class Evaluations:
    """A run's evaluations: every seed's episodes, their returns logged beside the random policy's
    (measured once, at this process's first evaluation), the curves, the first seed's video and
    every seed's rollout file. `last` is the last mean return over seeds (nan before the first)."""

    def __init__(self, cfg, trainer, logger, last: float):
        import jax

        self.cfg, self.trainer, self.logger, self.last = cfg, trainer, logger, last
        self.logdir = pathlib.Path(cfg.logdir)
        self.evaluate = jax.jit(trainer.evaluate)
        self.random_return: float | None = None

    def __call__(self, carry, step: int):
        """Evaluates at agent step `step`; returns the carry after the agent's note_eval."""
        import jax
        import numpy as np

        cfg, trainer, t = self.cfg, self.trainer, time.time()
        if self.random_return is None:
            rand = jax.jit(trainer.random_return)(jax.random.PRNGKey(cfg.seed + 2))
            self.random_return = float(np.mean(np.asarray(rand)))
        keys = trainer.per_seed(lambda k: jax.random.fold_in(k, step))(trainer.seed_keys(cfg.seed + 1))
        returns, recs, extra = self.evaluate(carry, keys)
        returns = np.asarray(returns).reshape(cfg.seeds, -1)  # [seeds, episodes]
        recs = jax.tree.map(lambda x: np.asarray(x) if cfg.seeds > 1 else np.asarray(x)[None], recs)  # [seeds, ...]
        per_seed = returns.mean(1)
        self.last = float(per_seed.mean())
        carry = trainer.note_eval(carry, per_seed if cfg.seeds > 1 else self.last)
        stat = lambda v: v.tolist() if cfg.seeds > 1 else float(v[0])  # noqa: E731 - one value per seed
        self.logger.log(
            step,
            {
                "eval/return_mean": stat(per_seed),
                "eval/return_std": stat(returns.std(1)),
                "eval/return_min": stat(returns.min(1)),
                "eval/return_max": stat(returns.max(1)),
                "eval/random_return": self.random_return,
                "perf/eval_seconds": time.time() - t,
                **{f"eval/{k}": stat(np.asarray(v).reshape(cfg.seeds, -1).mean(1)) for k, v in extra.items()},
            },
        )
        self.write(step, recs, returns)
        return carry

    def write(self, step: int, recs, returns) -> None:
        """curves.png, the first seed's video, and rollouts/ (a lone run) or rollouts/seed_I/."""
        import jax

        from elvis_mjx.io import outputs, rollout

        cfg, logdir = self.cfg, self.logdir
        outputs.plot_curves(logdir, f"{cfg.task} ({cfg.agent})")
        if cfg.video:
            (logdir / "videos").mkdir(exist_ok=True)
            recon = None if recs.recon is None else recs.recon[0]
            outputs.write_video(logdir / "videos" / f"eval_{step:09d}.mp4", recs.obs[0], recon)
        if cfg.rollouts:
            for i in range(cfg.seeds):
                folder = rollout.folder(logdir, i, cfg.seeds)
                folder.mkdir(parents=True, exist_ok=True)
                rec = jax.tree.map(lambda x: x[i], recs)  # noqa: B023 - used at once
                rollout.write(folder / f"eval_{step:09d}.npz", cfg.task, step, rec, returns[i])


def progress_bar(cfg, env_steps: int):
    """tqdm's bar from `env_steps` to --steps, or None without --progress."""
    if not cfg.progress:
        return None
    from tqdm import tqdm

    return tqdm(total=cfg.steps, initial=env_steps, unit="step", dynamic_ncols=True, file=sys.stdout)


def show(bar, steps: int, summary: dict, last_eval: float) -> None:
    if bar is not None:
        import numpy as np

        bar.update(steps)
        bar.set_postfix(
            sps=f"{summary['perf/sps']:.0f}",
            eval=f"{last_eval:.1f}",
            wm=f"{np.mean(summary.get('loss/world_model', 0)):.1f}",
            refresh=False,
        )


def outcome(cfg, carry, last_eval: float, t0: float, compile_s: float | None, stopped: str | None) -> dict:
    """run()'s summary of the run."""
    import numpy as np

    return {
        "logdir": str(cfg.logdir),
        "agent_steps": int(carry.env_steps),
        "last_eval_return": None if np.isnan(last_eval) else last_eval,  # JSON has no NaN
        "wall_seconds": time.time() - t0,
        "first_chunk_seconds": compile_s,
        "updates": int(np.ravel(carry.agent.updates)[0]),  # per seed
        "updates_skipped": int(np.sum(carry.agent.skipped)),  # all seeds together
        "stopped": stopped,
    }


def _train(cfg, trainer, ckpt, log, stop) -> dict:
    import numpy as np

    from elvis_mjx.io import outputs
    from elvis_mjx.training.cadence import Deadline, Every

    logdir, t0 = pathlib.Path(cfg.logdir), time.time()
    carry, last_eval, purge = restore(cfg, trainer, ckpt, log)
    env_steps = int(carry.env_steps)
    if cfg.resume and env_steps >= cfg.steps:
        log(f"the run in {logdir} is finished ({env_steps} of --steps {cfg.steps}); a larger --steps goes on")
        return outcome(cfg, carry, last_eval, t0, None, None)
    logdir.mkdir(parents=True, exist_ok=True)
    (logdir / "config.json").write_text(cfg.replace(resume=False).to_json())  # what the run is
    logger = outputs.MetricsLogger(logdir, cfg.tensorboard, purge_step=purge, first_seed=cfg.seed)
    evals = Evaluations(cfg, trainer, logger, last_eval)
    eval_due, ckpt_due = Every.after(cfg.eval_every, env_steps), Every.after(cfg.checkpoint_every, env_steps)
    time_up, steps_per_chunk = Deadline(cfg.time_limit, t0), cfg.chunk_steps * cfg.num_envs
    bar, stopped, compile_s = progress_bar(cfg, env_steps), None, None
    while env_steps < cfg.steps and not stopped:
        t = time.time()
        carry, summary = trainer.run_chunk(carry)
        dt = time.time() - t
        compile_s = dt if compile_s is None and not cfg.resume else compile_s
        env_steps = int(carry.env_steps)
        summary.update(
            {"perf/sps": steps_per_chunk / dt, "perf/chunk_seconds": dt, "train/replay_ratio": cfg.replay_ratio}
        )
        logger.log(env_steps, summary)
        show(bar, steps_per_chunk, summary, evals.last)
        if eval_due.due(env_steps):
            carry = evals(carry, env_steps)
        if ckpt_due.due(env_steps) or env_steps >= cfg.steps:
            ckpt.save(env_steps, carry)
        if env_steps >= cfg.steps:
            break
        stopped = stop.signal if stop is not None and stop.signal else ("time_limit" if time_up.due() else None)
        if stopped:
            log(f"stopping at {env_steps} agent steps ({stopped}); go on with --resume --logdir {logdir}")
    if not stopped and (not cfg.eval_every or not (logdir / "metrics.jsonl").exists() or np.isnan(evals.last)):
        carry = evals(carry, env_steps)
    if ckpt.latest_step() != env_steps:
        ckpt.save(env_steps, carry)
    if bar is not None:
        bar.close()
    logger.close()
    return outcome(cfg, carry, evals.last, t0, compile_s, stopped)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        cfg = resolve_config(args)
    except BadInput as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    from elvis_mjx.io.checkpoint import CheckpointError

    if args.dry_run:
        try:
            dry_run(cfg)
        except (BadInput, CheckpointError) as err:
            print(f"error: {err}", file=sys.stderr)
            return EXIT_BAD_INPUT
        return 0
    stop = StopRequest()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        summary = run(cfg, stop=stop)
    except (BadInput, CheckpointError) as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    logdir = summary["logdir"]
    print(
        f"{'stopped (' + summary['stopped'] + ')' if summary['stopped'] else 'done'}: "
        f"{summary['agent_steps']} agent steps in {summary['wall_seconds']:.0f} s"
        + (f"; last eval return {summary['last_eval_return']:.1f}" if summary["last_eval_return"] is not None else "")
    )
    names = ("config.json", "metrics.jsonl", "curves.png", "tb", "videos", "rollouts", "checkpoints")
    paths = [pathlib.Path(logdir, n) for n in names]
    written = [p.name + "/" * p.is_dir() for p in paths if p.exists()]
    print(f"outputs in {logdir}: {', '.join(written)}")
    print(f"view them: python -m viewer {logdir}")
    print(json.dumps(summary, allow_nan=False))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
    sys.exit(main())
