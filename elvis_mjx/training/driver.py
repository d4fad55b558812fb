"""The run itself, around the Trainer's chunks (training.loop): the run folder and its lock, the
checkpoints, evaluations and log rows between chunks, each on its cadence, and the stop.

    summary = run(cfg, stop=StopRequest())   # train.py's main, after the config is resolved

A stop (SIGTERM, Ctrl-C, --time-limit) ends the chunk in flight and writes the checkpoint; an
evaluation that falls due then is the first thing --resume does, so a stopped run's metrics are an
unstopped one's.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import signal
import tempfile
import time
from typing import Any

from elvis_mjx.io import runlock
from elvis_mjx.io.outputs import Points
from elvis_mjx.training.progress import Progress


class BadInput(Exception):
    pass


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


def build_trainer(cfg, log=print, given: frozenset[str] = frozenset()):
    """The run's Trainer; bad input (num_envs vs devices, a replay that cannot fit, a missing or bad
    asset folder) raises BadInput. Logs the startup line, and where the run does other than a
    setting the user gave (`given`: dotted paths), says so in the flag's words."""
    import jax

    from elvis_mjx.training.loop import make_trainer
    from tasks.assets import AssetError

    try:
        trainer = make_trainer(cfg)
    except (ValueError, MemoryError, AssetError) as err:
        raise BadInput(str(err)) from err
    each = "run" if cfg.sweep else "seed"
    log(
        f"task {cfg.task}: "
        + (f"{len(cfg.points())} sweep points ({'; '.join(Points.of(cfg).names)}) x " if cfg.sweep else "")
        + (f"{cfg.seeds} seeds ({cfg.seed} to {cfg.seed + cfg.seeds - 1}) x " if cfg.seeds > 1 else "")
        + f"{cfg.num_envs} envs on {len(trainer.mesh.devices)} {jax.devices()[0].platform} device(s); "
        f"replay {cfg.train.replay_capacity} transitions{f' per {each}' if cfg.runs > 1 else ''} = "
        f"{trainer.replay_bytes / 2**20:.0f} MiB on device{f' for all {each}s' if cfg.runs > 1 else ''}; "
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
    if "train.seed_steps" in given and cfg.pretrain_update_count and seed % per_chunk:
        log(
            f"--train.seed-steps {seed} becomes {-(-seed // per_chunk) * per_chunk} agent steps of random acting: "
            f"the seed pretraining runs between chunks of {per_chunk} agent steps (--chunk-steps)"
        )
    return trainer


def dry_run(cfg, log=print, given: frozenset[str] = frozenset()) -> None:
    """Every check of a start that needs no training (config, task, devices, memory, the checkpoint
    a resume would start from), then what the run would do. Writes nothing."""
    from elvis_mjx.io.checkpoint import CheckpointError, newest_verified, saved_steps

    build_trainer(cfg, log, given)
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


def run(cfg, log=print, stop: StopRequest | None = None, given: frozenset[str] = frozenset()) -> dict:
    """Trains per `cfg`; returns a summary dict. Raises CheckpointError on a bad checkpoint, and
    BadInput, with nothing written, where the run cannot start (its folder, its devices, no room on
    disk for its checkpoints).

    Stops early, with a checkpoint, after `cfg.time_limit` seconds or once `stop.signal` is set: the
    chunk in flight ends, an evaluation that falls due then waits for --resume.
    """
    from elvis_mjx.io.checkpoint import Checkpointer

    logdir = pathlib.Path(cfg.logdir)
    created = not logdir.exists()
    lock = take_logdir(logdir)
    try:
        trainer = build_trainer(cfg, log, given)
        check_room(cfg, trainer, logdir)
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


def check_room(cfg, trainer, logdir: pathlib.Path) -> None:
    """BadInput unless the disk under logdir holds the checkpoints the run keeps (each the size of
    the agent state, with the replay where checkpointed), counted from the carry's shapes."""
    import shutil

    import jax

    from elvis_mjx.io.checkpoint import checkpoint_bytes

    like = jax.eval_shape(trainer.init, trainer.seed_keys(cfg.seed))
    need = checkpoint_bytes(like, cfg.checkpoint_replay) * (cfg.keep_checkpoints + 1)
    free = shutil.disk_usage(logdir).free
    if free < need:
        raise BadInput(
            f"no room for the run's checkpoints in {logdir}: {cfg.keep_checkpoints} (and one being written) need "
            f"~{need / 2**20:.0f} MiB, {free / 2**20:.0f} MiB are free (--keep-checkpoints, --checkpoint-replay false)"
        )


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
    """(carry, the last eval's mean return or nan, the step of the last eval or -1, TensorBoard's
    purge step or None): a fresh carry, or with --resume the latest checkpoint's, with
    metrics.jsonl cut back to its step."""
    import jax

    from elvis_mjx.io import outputs

    carry = trainer.shard(jax.jit(trainer.init)(trainer.seed_keys(cfg.seed)))
    if not cfg.resume:
        return carry, float("nan"), -1, None
    step, carry = ckpt.restore(carry)
    log(f"resumed from checkpoint at {step} agent steps")
    # Rows past the checkpoint describe training that is about to be redone: cut them, so the
    # files hold each step once (TensorBoard drops them from its older event files by purge_step).
    lasts = []
    for folder in Points.of(cfg).folders:
        rows, dropped = outputs.cut_metrics(folder / "metrics.jsonl", step)
        if dropped:
            log(f"{folder / 'metrics.jsonl'} cut back to step {step} ({dropped} rows after the checkpoint removed)")
        evals = [r for r in rows if "eval/return_mean" in r]
        lasts.append((evals[-1]["eval/return_mean"], evals[-1]["step"]) if evals else (float("nan"), -1))
    last = sum(x for x, _ in lasts) / len(lasts)  # the mean over the points' (each over its seeds)
    return carry, last, lasts[0][1], step + 1


class Evaluations:
    """A run's evaluations: every run's episodes (each seed's, of each sweep point), their returns
    logged beside the random policy's (measured once, at this process's first evaluation), and in
    each point's folder the curves, its first seed's video and every seed's rollout file. `last` is
    the last mean return over all runs (nan before the first)."""

    def __init__(self, cfg, trainer, logger, last: float, progress: Progress):
        self.cfg, self.trainer, self.logger, self.last, self.progress = cfg, trainer, logger, last, progress
        self.points = Points.of(cfg)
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
        returns, recs, extra = trainer.evaluate(carry.agent, keys)  # jitted (Trainer.evaluate)
        returns = np.asarray(returns).reshape(cfg.runs, -1)  # [runs, episodes]
        recs = jax.tree.map(lambda x: np.asarray(x) if cfg.runs > 1 else np.asarray(x)[None], recs)  # [runs, ...]
        per_run = returns.mean(1)
        self.last = float(per_run.mean())
        carry = trainer.note_eval(carry, per_run if cfg.runs > 1 else self.last)
        stat = lambda v: v.tolist() if cfg.runs > 1 else float(v[0])  # noqa: E731 - one value per run
        self.logger.log(
            step,
            {
                "eval/return_mean": stat(per_run),
                "eval/return_std": stat(returns.std(1)),
                "eval/return_min": stat(returns.min(1)),
                "eval/return_max": stat(returns.max(1)),
                "eval/random_return": self.random_return,
                "perf/eval_seconds": time.time() - t,
                **{f"eval/{k}": stat(np.asarray(v).reshape(cfg.runs, -1).mean(1)) for k, v in extra.items()},
            },
        )
        self.write(step, recs, returns)
        if cfg.sweep:
            each = [f"{n} {per_run[list(self.points.runs(i))].mean():.1f}" for i, n in enumerate(self.points.names)]
            spread = f" ({'; '.join(each)})"
        else:
            spread = (
                f" (seeds {', '.join(f'{r:.1f}' for r in per_run)})" if cfg.seeds > 1 else f" ± {returns.std():.1f}"
            )
        self.progress.evaluated(self.last)
        self.progress.write(
            f"eval at {step} agent steps: return {self.last:.1f}{spread}, random policy {self.random_return:.1f}"
        )
        return carry

    def write(self, step: int, recs, returns) -> None:
        """In each point's folder: curves.png, its first seed's video, and rollouts/ (one seed) or
        rollouts/seed_I/."""
        import jax

        from elvis_mjx.io import outputs, rollout

        cfg, points = self.cfg, self.points
        for p, (logdir, name) in enumerate(zip(points.folders, points.names, strict=True)):
            first = points.runs(p)[0]
            outputs.plot_curves(logdir, f"{cfg.task} ({cfg.agent}{', ' + name if name else ''})")
            if cfg.video:
                (logdir / "videos").mkdir(exist_ok=True)
                recon = None if recs.recon is None else recs.recon[first]
                outputs.write_video(logdir / "videos" / f"eval_{step:09d}.mp4", recs.obs[first], recon)
            if cfg.rollouts:
                for i, r in enumerate(points.runs(p)):
                    folder = rollout.folder(logdir, i, cfg.seeds)
                    folder.mkdir(parents=True, exist_ok=True)
                    rec = jax.tree.map(lambda x: x[r], recs)  # noqa: B023 - used at once
                    rollout.write(folder / f"eval_{step:09d}.npz", cfg.task, step, rec, returns[r])


def outcome(cfg, carry, last_eval, random_return, t0: float, compile_s: float | None, stopped: str | None) -> dict:
    """run()'s summary of the run."""
    import numpy as np

    return {
        "logdir": str(cfg.logdir),
        "agent_steps": int(carry.env_steps),
        "last_eval_return": None if np.isnan(last_eval) else last_eval,  # JSON has no NaN
        "random_return": random_return,  # the random policy's, measured at this process's first evaluation
        "wall_seconds": time.time() - t0,
        "first_chunk_seconds": compile_s,
        "updates": int(np.ravel(carry.agent.updates)[0]),  # per seed
        "updates_skipped": int(np.sum(carry.agent.skipped)),  # all seeds together
        "stopped": stopped,
    }


@dataclasses.dataclass(frozen=True)
class RunContext:
    """What a run's chunks act through: its config and trainer, the checkpointer, the metrics log,
    the screen, the evaluations, the stop request and the run's start time."""

    cfg: Any
    trainer: Any
    ckpt: Any
    logger: Any
    progress: Progress
    evals: Evaluations
    stop: StopRequest | None
    t0: float


def _train(cfg, trainer, ckpt, log, stop) -> dict:
    import numpy as np

    from elvis_mjx.io import outputs

    logdir, t0 = pathlib.Path(cfg.logdir), time.time()
    carry, last_eval, last_eval_step, purge = restore(cfg, trainer, ckpt, log)
    env_steps = int(carry.env_steps)
    if cfg.resume and env_steps >= cfg.steps:
        log(f"the run in {logdir} is finished ({env_steps} of --steps {cfg.steps}); a larger --steps goes on")
        return outcome(cfg, carry, last_eval, None, t0, None, None)
    (logdir / "config.json").write_text(cfg.replace(resume=False).to_json())  # what the run is
    points = Points.of(cfg)
    if cfg.sweep:  # what each point's runs are
        for folder, values in zip(points.folders, cfg.points(), strict=True):
            folder.mkdir(exist_ok=True)
            (folder / "config.json").write_text(cfg.point(values).replace(resume=False, logdir=str(folder)).to_json())
    logger = outputs.PointLogs(points, cfg.tensorboard, purge_step=purge, first_seed=cfg.seed)
    progress = Progress(trained_steps(cfg) if cfg.progress else None, env_steps, log)
    evals = Evaluations(cfg, trainer, logger, last_eval, progress)
    if cfg.eval_every and env_steps // cfg.eval_every > max(last_eval_step, 0) // cfg.eval_every:
        carry = evals(carry, env_steps)  # the evaluation a stop left for the resume
    ctx = RunContext(cfg, trainer, ckpt, logger, progress, evals, stop, t0)
    carry, compile_s, stopped = chunks(ctx, carry)
    env_steps = int(carry.env_steps)
    first_log = points.folders[0] / "metrics.jsonl"
    if not stopped and (not cfg.eval_every or not first_log.exists() or np.isnan(evals.last)):
        carry = evals(carry, env_steps)
    if ckpt.latest_step() != env_steps:
        ckpt.save(env_steps, carry)
    progress.close()
    logger.close()
    summary = outcome(cfg, carry, evals.last, evals.random_return, t0, compile_s, stopped)
    (logdir / "summary.json").write_text(json.dumps(summary, allow_nan=False, indent=1) + "\n")
    return summary


def chunks(ctx: RunContext, carry):
    """Chunk after chunk to the run's end or a stop, each followed by its log row and the evaluation
    and checkpoint that fall due; (carry, the first chunk's seconds, why it stopped or None)."""
    from elvis_mjx.training.cadence import Deadline, Every

    cfg, say = ctx.cfg, ctx.progress.write
    env_steps = int(carry.env_steps)
    eval_due, ckpt_due = Every.after(cfg.eval_every, env_steps), Every.after(cfg.checkpoint_every, env_steps)
    time_up, steps_per_chunk = Deadline(cfg.time_limit, ctx.t0), cfg.chunk_steps * cfg.num_envs
    stopped, times, trained = None, [], []
    while env_steps < cfg.steps and not stopped:
        t = time.time()
        carry, summary = ctx.trainer.run_chunk(carry)
        times.append(time.time() - t)
        env_steps = int(carry.env_steps)
        summary.update(
            {
                "perf/sps": steps_per_chunk / times[-1],
                "perf/chunk_seconds": times[-1],
                "train/replay_ratio": cfg.replay_ratio,
            }
        )
        ctx.logger.log(env_steps, summary)
        ctx.progress.chunk(steps_per_chunk, summary)
        trained.append(bool(summary.get("train/update_phases", 0)))
        if sum(trained) in (1, 2) and trained[-1] and env_steps < cfg.steps:
            say(rate_line(cfg, env_steps, times, compiled=sum(trained) == 1))
        if env_steps < cfg.steps:
            asked = ctx.stop.signal if ctx.stop is not None else None
            stopped = asked or ("time_limit" if time_up.due() else None)
        if eval_due.due(env_steps):
            if stopped:
                say(f"the evaluation due at {env_steps} agent steps runs first thing after --resume")
            else:
                carry = ctx.evals(carry, env_steps)
        if ckpt_due.due(env_steps) or env_steps >= cfg.steps:
            ctx.ckpt.save(env_steps, carry)
        if stopped:
            say(f"stopping at {env_steps} agent steps ({stopped}); go on with --resume --logdir {cfg.logdir}")
    return carry, (times[0] if times and not cfg.resume else None), stopped


def rate_line(cfg, env_steps: int, times: list[float], compiled: bool) -> str:
    """What the rest of the run takes at the rate of its last chunk, a chunk that learned: at most
    that after the first (it also compiled the updates), about that after the second."""
    rate = cfg.chunk_steps * cfg.num_envs / times[-1]
    left, bound = (trained_steps(cfg) - env_steps) / rate, "at most " if compiled else "~"
    return (
        f"{rate:.1f} agent steps/s while learning{' (and compiling)' if compiled else ''}: the other "
        f"{trained_steps(cfg) - env_steps} agent steps take {bound}{_duration(left)}, evaluations aside "
        f"({sum(times):.0f} s so far)"
    )


def _duration(seconds: float) -> str:
    return (
        f"{seconds:.0f} s"
        if seconds < 120
        else f"{seconds / 60:.0f} min"
        if seconds < 7200
        else f"{seconds / 3600:.1f} h"
    )
