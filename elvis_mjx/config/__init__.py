"""The run's config: a frozen tree of dataclasses whose fields document themselves in `--help`.

`Config` holds the run's own settings and one section per part (elvis_mjx.config.sections; the
`env` section is tasks.config.EnvConfig), all plain Python, so that a command line is read and
checked before JAX loads:

    env      EnvConfig          what the run changes of its task
    train    TrainConfig        replay and the update schedule
    wm       WorldModelConfig   world model and its optimiser
    ac       ActorCriticConfig  imagination, λ-return, actor, critics
    planner  PlannerConfig      GMM-MPPI
    tdmpc2   TDMPC2Config       the TD-MPC2 baseline

Every setting has a dotted path ("planner.modes", "num_envs") and a flag (`--planner.modes`,
`--num-envs`). The dataclass defaults are the paper's and the reference code's settings; presets and
the agents' own settings change them (elvis_mjx.presets.make_config). The resolved config is saved
as `config.json` in the logdir, and a resume checks it.

A field's help is its docstring (a string right after it) or else its trailing comment.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import io
import itertools
import json
import pathlib
import textwrap
import tokenize
from collections.abc import Iterator, Mapping
from dataclasses import field

from elvis_mjx.config.sections import (
    ActorCriticConfig,
    PlannerConfig,
    TDMPC2Config,
    TrainConfig,
    WorldModelConfig,
    checking,
)
from tasks.config import EnvConfig


@dataclasses.dataclass(frozen=True)
class Config:
    """A training run."""

    task: str = "cartpole_balance"  # task name (python -c 'import tasks; print(tasks.names())')
    agent: str = "elvis"
    """agent: elvis (planner + actor-critic) | dreamerv3 (actor only, one critic, fixed lambda) |
    tdmpc2 (TD-MPC2: 3 stacked frames, SimNorm latent, no decoder, MPPI over H=3)"""
    steps: int = 100_000  # total agent steps summed over envs
    num_envs: int = 16  # parallel training envs (sharded over local devices)
    seed: int = 0  # PRNG seed
    seeds: int = 1
    """independent runs of the task in one compiled program (vmapped: their own parameters, optimiser
    states, replay, envs and keys); run i has the PRNG stream of a lone run with --seed seed + i;
    --num-envs is per seed"""
    sweep: str = ""
    """settings swept in one compiled program, each value a run of its own on the seeds' vmapped axis
    (`ac.entropy=0.3,3e-4`; several settings, separated by spaces, run every combination; each
    point runs --seeds seeds): each point's config.json and metrics in LOGDIR/SETTING=VALUE/; only
    numbers that the jitted program computes with (elvis_mjx.config.SWEEPABLE), not shapes or switches"""
    logdir: str = ""
    """output folder (config, metrics, checkpoints, videos, rollouts); empty = a new one per run,
    runs/TASK-AGENT-PRESET-YYYYmmdd-HHMMSS"""
    resume: bool = False  # continue the run in --logdir from its newest verified checkpoint
    chunk_steps: int = 500  # loop steps (per env) per jitted training chunk; logging happens between chunks
    time_limit: float = 0.0
    """wall-clock seconds after which the run checkpoints at the next chunk boundary and stops, to go on
    later with --resume (0 = no limit); SIGTERM and Ctrl-C stop it the same way"""
    eval_every: int = 50_000  # agent steps between evaluations (0 = only at the end)
    eval_episodes: int = 10  # episodes per evaluation (run in parallel)
    checkpoint_every: int = 50_000  # agent steps between checkpoints
    keep_checkpoints: int = 3  # checkpoints kept
    checkpoint_replay: bool = True  # include the replay buffer in checkpoints (exact resume)
    video: bool = True  # write an eval video (observation | reconstruction)
    rollouts: bool = True  # write per-eval rollout files for the viewer
    tensorboard: bool = True  # write TensorBoard events
    progress: bool = True  # show a progress bar
    env: EnvConfig = field(default_factory=EnvConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    wm: WorldModelConfig = field(default_factory=WorldModelConfig)
    ac: ActorCriticConfig = field(default_factory=ActorCriticConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    tdmpc2: TDMPC2Config = field(default_factory=TDMPC2Config)

    def __post_init__(self):
        if not checking():
            return
        errors = []
        if self.num_envs <= 0:
            errors.append(f"num_envs must be positive, got {self.num_envs}")
        if self.steps < 1:
            errors.append(f"steps must be >= 1, got {self.steps}")
        for name in ("chunk_steps", "eval_episodes", "seeds"):
            if getattr(self, name) < 1:
                errors.append(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.time_limit < 0:
            errors.append(f"time_limit must be >= 0 seconds (0 = no limit), got {self.time_limit}")
        if self.train.replay_capacity < self.num_envs * (self.train.seq_len + 1):
            errors.append(
                f"train.replay_capacity {self.train.replay_capacity} cannot hold one sequence of "
                f"{self.train.seq_len} per env"
            )
        if errors:
            raise ValueError("; ".join(errors))
        self._check_sweep()

    def _check_sweep(self) -> None:
        """ValueError in one line for a sweep that cannot run: its syntax, a setting that is not a
        number of the program, fewer than two values, a value its setting refuses."""
        if not self.sweep:
            return
        swept = parse_sweep(self.sweep)
        for path, values in swept:
            if path not in paths():
                raise ValueError(f"--sweep: unknown setting {path}{_hint(path)}")
            if path not in SWEEPABLE:
                why = (
                    "use --seeds"
                    if path == "seed"
                    else "a shape, a switch or the run's own, not a number it computes with"
                )
                raise ValueError(f"--sweep cannot vary {path}: {why} (sweepable: {', '.join(sorted(SWEEPABLE))})")
            if len(set(values)) < 2 or len(set(values)) != len(values):
                raise ValueError(f"--sweep {path}: give two or more different values (one value is --{path} VALUE)")
        if len({p for p, _ in swept}) != len(swept):
            raise ValueError("--sweep names a setting twice")
        for point in self.points():
            try:
                self.point(point)
            except ValueError as err:
                raise ValueError(f"--sweep {point_name(point)}: {err}") from None

    # -- a sweep's runs
    def points(self) -> list[dict[str, float]]:
        """Every combination of the swept values ({dotted path: value}; [{}] without --sweep), the
        first setting's values varying slowest."""
        swept = parse_sweep(self.sweep)
        return [dict(zip([p for p, _ in swept], vs, strict=True)) for vs in itertools.product(*[v for _, v in swept])]

    @property
    def runs(self) -> int:
        """Runs in the program: seeds x sweep points; run r is point r // seeds with seed seed + r % seeds."""
        return self.seeds * len(self.points())

    def point(self, values: Mapping[str, object]) -> Config:
        """The config of one point of the sweep: its values set, no sweep left."""
        return self.replace(sweep="").set(values)

    def run_values(self) -> dict[str, list[float]]:
        """{dotted path: each run's value} of the swept settings ({} without --sweep)."""
        points = self.points()
        return {p: [pt[p] for pt in points for _ in range(self.seeds)] for p in points[0]}

    def lone(self, run: int) -> Config:
        """The lone run that run `run` of the program stands for: its point, seed seed + run % seeds."""
        return self.point(self.points()[run // self.seeds]).replace(seed=self.seed + run % self.seeds, seeds=1)

    # -- derived
    @property
    def conv_form(self) -> str:
        """wm.conv with auto decided: matmul where runs are vmapped (--seeds, --sweep), where XLA's
        convolutions would become grouped ones; xla in a lone run."""
        return self.wm.conv if self.wm.conv != "auto" else ("matmul" if self.runs > 1 else "xla")

    @property
    def replay_ratio(self) -> float:
        """Replayed sequence steps per agent env step."""
        return self.train.replay_ratio(self.num_envs)

    @property
    def updates_per_step(self) -> float:
        """Gradient updates per agent env step."""
        return self.train.updates_per_step(self.num_envs)

    @property
    def pretrain_update_count(self) -> int:
        return self.train.pretrain_update_count(self.num_envs)

    # -- paths
    def get(self, path: str):
        """The value at a dotted path ("planner.modes")."""
        return functools.reduce(getattr, path.split("."), self)

    def set(self, changes: Mapping[str, object]) -> Config:
        """A copy with the values at the given dotted paths replaced; ValueError for an unknown path."""
        known = paths()
        unknown = sorted(set(changes) - set(known))
        if unknown:
            raise ValueError(f"unknown config settings: {', '.join(unknown)}{_hint(unknown[0])}")
        return _set(self, [(p.split("."), v) for p, v in changes.items()])

    def flat(self) -> dict:
        """{dotted path: value} of every setting."""
        return {p: self.get(p) for p in paths()}

    # -- files
    def to_json(self) -> str:
        return json.dumps(_nest(self.flat()), indent=2, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> Config:
        """The config a config.json holds; a retired setting at the value this version always has is
        dropped, at another value it is an error (the run needs the version that had it)."""
        flat = dict(_flatten(json.loads(text)))
        for path, value in RETIRED.items():
            if path in flat and flat.pop(path) != value:
                raise ValueError(f"{path} is retired (this version always runs it as {value!r})")
        unknown = sorted(set(flat) - set(paths()))
        if unknown:
            raise ValueError(f"unknown settings {', '.join(unknown[:5])} (written by another version?)")
        return cls().set(flat)

    @classmethod
    def of_run(cls, run_dir: str | pathlib.Path) -> Config:
        """The config a train.py run saved (RUN_DIR/config.json); ValueError naming what is wrong."""
        saved = pathlib.Path(run_dir) / "config.json"
        if not saved.exists():
            raise ValueError(f"no run in {run_dir} (config.json missing)")
        try:
            return cls.from_json(saved.read_text())
        except (ValueError, TypeError) as err:
            raise ValueError(f"{saved} is unreadable: {err}") from err

    def replace(self, **kw) -> Config:
        return dataclasses.replace(self, **kw)


SECTIONS = tuple(f.name for f in dataclasses.fields(Config) if dataclasses.is_dataclass(f.default_factory))

# Settings a sweep may vary: numbers that the jitted program only computes with, so that each run
# can carry its own as an array (tests/test_sweep.py traces the agents with all of them traced).
SWEEPABLE = frozenset(
    {
        "wm.lr", "wm.kl_free", "wm.dyn_scale", "wm.rep_scale", "wm.unimix", "wm.clip",
        "ac.lr", "ac.entropy", "ac.rho", "ac.lambda_fixed", "ac.lambda_min", "ac.lambda_max", "ac.ucb_beta",
        "ac.ucb_after_return", "ac.norm_rate", "ac.slow_critic_rate", "ac.slowreg", "ac.return_norm_rate",
        "ac.clip", "ac.min_std", "ac.max_std",
        "planner.temperature", "planner.bonus_depth", "planner.min_std",
        "planner.max_std",
        "tdmpc2.lr", "tdmpc2.entropy_coef", "tdmpc2.tau", "tdmpc2.temperature", "tdmpc2.consistency_coef",
        "tdmpc2.reward_coef", "tdmpc2.value_coef", "tdmpc2.grad_clip", "tdmpc2.rho",
    }
)  # fmt: skip


def parse_sweep(text: str) -> list[tuple[str, tuple[float, ...]]]:
    """[(dotted path, values)] of a --sweep ("ac.entropy=0.3,3e-4 wm.lr=1e-4,3e-4"); ValueError in
    one line for text that is not of that form."""
    out = []
    for item in text.split():
        path, eq, values = item.partition("=")
        try:
            out.append((path.replace("-", "_"), tuple(float(v) for v in values.split(","))))
        except ValueError:
            eq = ""
        if not eq or not path:
            raise ValueError(f"--sweep {item!r}: expected SETTING=VALUE,VALUE[,...] (e.g. ac.entropy=0.3,3e-4)")
    return out


def point_name(values: Mapping[str, float]) -> str:
    """A sweep point's folder name: "ac.entropy=0.0003" (",".join of them for several settings)."""
    return ",".join(f"{p}={v:g}" for p, v in values.items())


@dataclasses.dataclass(frozen=True)
class Setting:
    """One leaf of the config tree: its dotted path, dataclass field and help text."""

    path: str
    field: dataclasses.Field
    help: str

    @property
    def flag(self) -> str:
        return "--" + self.path.replace("_", "-")

    @property
    def type(self) -> type:
        kind = self.field.type
        return kind if isinstance(kind, type) else {"int": int, "float": float, "str": str, "bool": bool}[kind]


@functools.cache
def settings() -> tuple[Setting, ...]:
    """Every setting a user may change, in the order of the dataclasses (task-derived fields left out)."""
    out = []
    for f in dataclasses.fields(Config):
        if f.name in SECTIONS:
            cls = f.default_factory
            assert isinstance(cls, type)  # each section field defaults to its config class
            docs, derived = field_docs(cls), getattr(cls, "FROM_TASK", frozenset())
            out += [
                Setting(f"{f.name}.{g.name}", g, docs.get(g.name, ""))
                for g in dataclasses.fields(cls)
                if g.name not in derived
            ]
        else:
            out.append(Setting(f.name, f, field_docs(Config).get(f.name, "")))
    return tuple(out)


@functools.cache
def paths() -> tuple[str, ...]:
    return tuple(s.path for s in settings())


@functools.cache
def field_docs(cls) -> dict[str, str]:
    """{field: help} from a dataclass's source: the string right after a field, else its trailing comment."""
    try:
        src = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):  # no source (a frozen install): flags without help
        return {}
    comments = {t.start[0]: t.string.lstrip("#").strip() for t in _tokens(src) if t.type == tokenize.COMMENT}
    body = getattr(ast.parse(src).body[0], "body", [])
    docs: dict[str, str] = {}
    for node, nxt in zip(body, [*body[1:], None], strict=True):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            if isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant):
                docs[node.target.id] = " ".join(str(nxt.value.value).split())
            elif node.end_lineno in comments:
                docs[node.target.id] = comments[node.end_lineno]
    return docs


def _tokens(src: str) -> Iterator[tokenize.TokenInfo]:
    return tokenize.generate_tokens(io.StringIO(src).readline)


def _set(obj, changes: list[tuple[list[str], object]]):
    """Nested dataclasses.replace: each change is (path parts, value)."""
    direct = {parts[0]: v for parts, v in changes if len(parts) == 1}
    nested: dict[str, list] = {}
    for parts, v in changes:
        if len(parts) > 1:
            nested.setdefault(parts[0], []).append((parts[1:], v))
    direct |= {name: _set(getattr(obj, name), sub) for name, sub in nested.items()}
    return dataclasses.replace(obj, **direct) if direct else obj


def _nest(flat: dict) -> dict:
    out: dict = {}
    for path, v in flat.items():
        *heads, last = path.split(".")
        node = out
        for h in heads:
            node = node.setdefault(h, {})
        node[last] = v
    return out


def _flatten(tree: dict, prefix: str = "") -> Iterator[tuple[str, object]]:
    for k, v in tree.items():
        if isinstance(v, dict):
            yield from _flatten(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


def near(name: str) -> list[str]:
    """The settings whose last part is `name`'s ("modes" -> ["planner.modes"]), other than itself."""
    leaf = name.split(".")[-1]
    return [p for p in paths() if p.split(".")[-1] == leaf and p != name]


def _hint(name: str) -> str:
    """' (did you mean planner.modes?)' for a setting named without (or with another) section."""
    found = near(name)
    return f" (did you mean {' or '.join(found)}?)" if found else ""


# Config fields that only the driver (train.py) reads: no program depends on them.
DRIVER_FIELDS = (
    "steps", "seed", "logdir", "resume", "time_limit", "eval_every", "checkpoint_every", "keep_checkpoints",
    "checkpoint_replay", "video", "rollouts", "tensorboard", "progress",
)  # fmt: skip

# Settings that change how a run is run or measured, not the agent it trains: runs that differ only in
# these are runs of one agent (elvis_mjx.report groups them). Seeds in one program, the updates'
# placement and the convolutions' form change only rounding.
NOT_THE_AGENT = frozenset(DRIVER_FIELDS) | {"seeds", "eval_episodes", "train.update_placement", "wm.conv", "wm.unroll"}

# Settings that are gone, with the value that the code now always has (older runs' config.json
# still name them).
RETIRED = {"planner.reuse_policy_scores": True}

# Settings that may differ between a run and its resumption.
RESUMABLE = frozenset(
    {
        "steps",
        "resume",
        "time_limit",
        "progress",
        "eval_every",
        "checkpoint_every",
        "logdir",
        "video",
        "rollouts",
        "tensorboard",
        "keep_checkpoints",
        "train.update_placement",  # same updates, other placement: results differ only by timing of data
    }
)
