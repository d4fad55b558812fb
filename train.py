"""Train ELVIS on a batched MJX task from pixels.

    python train.py --task cheetah_run --num-envs 16
    python train.py --preset toy                       # above the random policy in minutes on a CPU
    python train.py --logdir runs/x --resume           # continue from the latest checkpoint
    python train.py --time-limit 540                   # checkpoint and stop after 9 minutes
    python train.py --task walker_walk --dry-run       # what it would do, checked; nothing written

SIGTERM or Ctrl-C also checkpoint and stop at the next chunk boundary (a second one stops at once);
an evaluation that falls due then runs first thing after --resume.

Flags are read and checked before JAX loads. Compiled programs are kept in a cache (--compile-cache,
ELVIS_COMPILE_CACHE) that the next run, a resume, evaluate, export and the viewer read.

Every flag is a setting of `elvis_mjx.config.Config` (see --help): the run's own (`--num-envs`)
or one of a section's (`--planner.modes`, `--train.batch-size`). Outputs in --logdir: config.json,
metrics.jsonl, tb/ (TensorBoard), curves.png, videos/, rollouts/ (for `python -m viewer`),
checkpoints/, and summary.json (the run's outcome for programs: steps, last eval return, seconds; also
printed as the last line when stdout is not a terminal). Bad input prints one line and exits with
code 2 without touching existing files.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import pathlib
import signal
import sys
import threading
import time

from elvis_mjx.io import runlock, xla_cache
from elvis_mjx.training.driver import BadInput, StopRequest, dry_run, run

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
        "its own settings, elvis_mjx/agents/AGENT.py DEFAULTS). A flag given here wins over both. "
        "A run ends with its outcome in LOGDIR/summary.json, also printed as one JSON line when stdout "
        "is not a terminal (a pipe or a file: a program reading it).",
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
    xla_cache.add_flags(p)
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


NOT_SETTINGS = ("preset", "dry_run", *xla_cache.FLAGS)  # flags of this process, not of the run


def settings_given(args: argparse.Namespace) -> dict:
    """{dotted path: value} of the config settings given on the command line."""
    return {k: v for k, v in vars(args).items() if k not in NOT_SETTINGS and v is not None}


def accelerator_preset() -> tuple[str, str]:
    """(preset, why) when none is given: default where JAX sees an accelerator, else tiny."""
    import jax

    if any(d.platform != "cpu" for d in jax.devices()):
        return "default", "an accelerator is visible"
    return "tiny", "no accelerator"


def guessed_preset() -> str:
    """The preset accelerator_preset would pick, guessed without loading JAX (for the early check)."""
    if os.environ.get("JAX_PLATFORMS", "").strip() == "cpu":
        return "tiny"
    return "default" if glob.glob("/dev/nvidia[0-9]*") or glob.glob("/dev/accel[0-9]*") else "tiny"


def resolve_config(args: argparse.Namespace, preset: str | None = None, why: str = "given", log=print):
    """The run's Config from the command line: a resume's saved config with the resumable flags, or
    `preset` (default: args.preset, else accelerator_preset()) with the agent's settings and the
    flags. BadInput, with nothing written, for anything wrong; `log` gets the preset line."""
    import tasks
    from elvis_mjx.config import RESUMABLE, Config
    from elvis_mjx.presets import make_config

    overrides = settings_given(args)
    if preset is None:
        preset, why = (args.preset, "given") if args.preset else accelerator_preset()
    if overrides.get("resume"):
        if not overrides.get("logdir"):
            raise BadInput("--resume needs --logdir RUN_DIR (the run to continue)")
        logdir = pathlib.Path(overrides["logdir"])
        try:  # a writer in the folder first: its config.json may not be there yet
            runlock.check(logdir)
        except runlock.RunLocked as err:
            raise BadInput(str(err)) from None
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
        log(f"resuming the run in {logdir}")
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
        log(f"preset {preset} ({why}), agent {cfg.agent}, logdir {logdir}")
        found = earlier_outputs(logdir)
        if found:
            hint = (
                f"continue it with --resume --logdir {logdir}"
                if "checkpoints/" in found
                else "it has no checkpoint to resume; remove it"
            )
            raise BadInput(f"{logdir} holds an earlier run ({', '.join(found)}); {hint}, or choose another --logdir")
    return cfg


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:  # every flag checked before JAX loads: the guess of the preset is checked again below
        resolve_config(args, args.preset or guessed_preset(), log=lambda *_: None)
        xla_cache.setup(args)
        cfg = resolve_config(args)
    except BadInput as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    from elvis_mjx.io.checkpoint import CheckpointError

    if args.dry_run:
        try:
            dry_run(cfg, given=frozenset(settings_given(args)))
        except (BadInput, CheckpointError) as err:
            print(f"error: {err}", file=sys.stderr)
            return EXIT_BAD_INPUT
        return 0
    stop = StopRequest()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        summary = run(cfg, stop=stop, given=frozenset(settings_given(args)))
    except (BadInput, CheckpointError) as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    report(summary)
    return 0


def report(summary: dict) -> None:
    """The lines a finished or stopped run ends with."""
    logdir, last, rand = summary["logdir"], summary["last_eval_return"], summary["random_return"]
    print(
        f"{'stopped (' + summary['stopped'] + ')' if summary['stopped'] else 'done'}: "
        f"{summary['agent_steps']} agent steps in {summary['wall_seconds']:.0f} s"
        + (f"; last eval return {last:.1f}" if last is not None else "")
        + (f", random policy {rand:.1f}" if last is not None and rand is not None else "")
    )
    names = ("config.json", "metrics.jsonl", "summary.json", "curves.png", "tb", "videos", "rollouts", "checkpoints")
    paths = [pathlib.Path(logdir, n) for n in names]
    written = [p.name + "/" * p.is_dir() for p in paths if p.exists()]
    # a sweep's points, each its folder (elvis_mjx.io.outputs.Points)
    written += sorted(p.name + "/" for p in pathlib.Path(logdir).glob("*=*") if p.is_dir())
    print(f"outputs in {logdir}: {', '.join(written)}")
    points = [p for p in written if "=" in p]
    print(f"view them: python -m viewer {pathlib.Path(logdir, points[0]) if points else logdir}")
    if not sys.stdout.isatty():  # for a program reading the output; a person has summary.json
        print(json.dumps(summary, allow_nan=False))


if __name__ == "__main__":
    os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
    sys.exit(main())
