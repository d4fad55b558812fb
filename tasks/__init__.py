"""Batched MJX re-builds of the DMC pixel-benchmark tasks, plus sand_spray and a pure-JAX toy task (toy_reach).

tasks.names()                 -> sorted list of task names
tasks.make(name, **overrides) -> Task  (overrides replace fields of TaskConfig)
tasks.default_config(name)    -> TaskConfig

The registry names each task's module without importing it (a task's module loads JAX and MuJoCo):
`names()` answers at once, and `make` imports the one module it needs.
"""

from __future__ import annotations

import dataclasses
import importlib
from typing import TYPE_CHECKING

from tasks.config import EnvConfig, TaskConfig

if TYPE_CHECKING:
    from tasks.base import EnvState, Task

# One module per DMC domain, named as its MJCF file (tasks.assets.DOMAINS), with the suite's tasks
# of that domain; a task's name is DOMAIN_TASK. Then the tasks of this project.
DOMAIN_TASKS = {
    "acrobot": ("swingup",),
    "ball_in_cup": ("catch",),
    "cartpole": ("balance", "balance_sparse", "swingup", "swingup_sparse"),
    "cheetah": ("run",),
    "finger": ("spin", "turn_easy", "turn_hard"),
    "hopper": ("hop", "stand"),
    "pendulum": ("swingup",),
    "quadruped": ("run", "walk"),
    "reacher": ("easy", "hard"),
    "walker": ("run", "stand", "walk"),
}
_MODULES = {f"{d}_{t}": d for d, ts in DOMAIN_TASKS.items() for t in ts} | {
    "sand_spray": "sand_spray",
    "toy_reach": "toy_reach",
}
DMC_TASKS = tuple(sorted(n for n, m in _MODULES.items() if m in DOMAIN_TASKS))


def names() -> list[str]:
    return sorted(_MODULES)


def _lookup(name: str) -> type[Task]:
    if name not in _MODULES:
        raise ValueError(f"unknown task {name!r}; valid tasks: {', '.join(names())}")
    module = importlib.import_module(f"tasks.{_MODULES[name]}")
    return {cls.task_name: cls for cls in module.TASKS}[name]


def default_config(name: str) -> TaskConfig:
    cls = _lookup(name)
    return getattr(cls, "default_config", lambda: TaskConfig())()


def make(name: str, **overrides) -> Task:
    cls = _lookup(name)
    config = default_config(name)
    valid = {f.name for f in dataclasses.fields(config)}
    unknown = sorted(set(overrides) - valid)
    if unknown:
        raise ValueError(f"unknown option(s) for {name}: {unknown}; valid: {sorted(valid)}")
    return cls(dataclasses.replace(config, **overrides))


def __getattr__(name: str):
    """`tasks.Task` and `tasks.EnvState`, loaded (with JAX and MuJoCo) when first asked for."""
    if name in ("Task", "EnvState"):
        from tasks import base

        return getattr(base, name)
    raise AttributeError(f"module 'tasks' has no attribute {name!r}")


__all__ = ["EnvConfig", "EnvState", "Task", "TaskConfig", "names", "make", "default_config", "DMC_TASKS"]
