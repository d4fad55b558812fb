"""XLA's persistent compilation cache, on by default and shared by every command of the project
(train.py, its --resume, evaluate, export, the viewer): a program compiled once on a machine loads
from disk in the next process instead of compiling again.

    python train.py ... --compile-cache DIR      # another folder (or ELVIS_COMPILE_CACHE=DIR)
    python train.py ... --compile-cache off      # none (or ELVIS_COMPILE_CACHE=off)

The folder defaults to $XDG_CACHE_HOME/elvis_mjx/xla (~/.cache/elvis_mjx/xla). JAX's own
JAX_COMPILATION_CACHE_DIR, where set, wins. XLA's C++ log lines ("Very slow compile? ...") are
silenced unless --verbose.
"""

from __future__ import annotations

import argparse
import os
import pathlib

ENV = "ELVIS_COMPILE_CACHE"
FLAGS = ("compile_cache", "verbose")  # the argparse dests of add_flags


def add_flags(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--compile-cache",
        default=None,
        metavar="DIR",
        help=f"folder of XLA's persistent compilation cache, shared by every command of the project; off = "
        f"none (default: ${ENV}, else {default_folder()})",
    )
    parser.add_argument("--verbose", action="store_true", help="keep XLA's C++ log lines (slow-compile alarms)")


def default_folder() -> pathlib.Path:
    base = os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache"
    return pathlib.Path(base) / "elvis_mjx" / "xla"


def folder(given: str | None) -> pathlib.Path | None:
    """The cache folder for a --compile-cache value (None: the environment's, else the default)."""
    choice = given if given is not None else os.environ.get(ENV)
    if choice is not None and choice.strip().lower() in ("off", "none", "0", "false", ""):
        return None
    return pathlib.Path(choice).expanduser() if choice else default_folder()


def setup(args: argparse.Namespace) -> pathlib.Path | None:
    """Before JAX's first compile: XLA's log level, then the cache; returns the folder or None.
    Must run before jax is imported for the log level to hold."""
    if not getattr(args, "verbose", False):
        os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")  # C++ logs: fatal only
    import jax

    where = folder(getattr(args, "compile_cache", None))
    if where is None or os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return None if where is None else pathlib.Path(os.environ["JAX_COMPILATION_CACHE_DIR"])
    try:
        where.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None  # a read-only home: run without the cache rather than not at all
    jax.config.update("jax_compilation_cache_dir", str(where))  # programs that compile for >= 1 s
    return where
