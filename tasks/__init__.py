"""Batched MJX re-builds of the DMC pixel-benchmark tasks, plus sand_spray and a pure-JAX toy task (toy_reach).

tasks.names()                 -> sorted list of task names
tasks.make(name, **overrides) -> Task  (overrides replace fields of TaskConfig)
tasks.default_config(name)    -> TaskConfig
"""

from __future__ import annotations

import dataclasses
import importlib

from tasks.assets import DOMAINS
from tasks.base import EnvConfig, EnvState, Task, TaskConfig

_DOMAIN_MODULES = DOMAINS  # one module per DMC domain, named as its MJCF file
_EXTRA_MODULES = ("sand_spray", "toy_reach")


def _registry() -> dict[str, type[Task]]:
    reg: dict[str, type[Task]] = {}
    for mod in _DOMAIN_MODULES + _EXTRA_MODULES:
        try:
            module = importlib.import_module(f"tasks.{mod}")
        except ModuleNotFoundError as err:
            if err.name == f"tasks.{mod}":
                continue
            raise
        for cls in module.TASKS:
            reg[cls.task_name] = cls
    return reg


_REGISTRY = _registry()
DMC_TASKS = tuple(sorted(n for n, c in _REGISTRY.items() if c.domain in _DOMAIN_MODULES))


def names() -> list[str]:
    return sorted(_REGISTRY)


def _lookup(name: str) -> type:
    if name not in _REGISTRY:
        raise ValueError(f"unknown task {name!r}; valid tasks: {', '.join(names())}")
    return _REGISTRY[name]


def default_config(name: str):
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


__all__ = ["EnvConfig", "EnvState", "Task", "TaskConfig", "names", "make", "default_config", "DMC_TASKS"]
