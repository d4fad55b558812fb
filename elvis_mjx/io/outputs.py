"""Run outputs: metrics.jsonl + TensorBoard, curves.png, eval videos (rollout files: elvis_mjx.io.rollout).

Metric names are namespaced: `train/` (acting and learning statistics), `eval/` (evaluation
returns), `loss/` (loss terms), `perf/` (throughput); docs/METRICS.md explains each.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import time

import numpy as np


class MetricsLogger:
    def __init__(
        self, logdir: pathlib.Path, tensorboard: bool = True, purge_step: int | None = None, first_seed: int = 0
    ):
        """purge_step (a resume): TensorBoard hides the older event files' points at or after it;
        first_seed: the seed of a multi-seed run's index 0 (its TensorBoard tags name seeds)."""
        self.path = logdir / "metrics.jsonl"
        self.first_seed = first_seed
        self.writer = None
        if tensorboard:
            from tensorboardX import SummaryWriter

            self.writer = SummaryWriter(str(logdir / "tb"), purge_step=purge_step)

    def log(self, step: int, metrics: dict[str, float | list[float]]) -> None:
        """One JSON line; a non-finite value is left out of it (JSON has no NaN), so every line
        parses with any JSON reader and readers test `name in row`. A value given as a list (one
        per seed of a multi-seed run) is written as its mean under its name and as the list under
        row["seeds"][name] (null for a non-finite seed); TensorBoard gets NAME/seed_S per seed."""
        per_seed = {k: [float(x) for x in v] for k, v in metrics.items() if isinstance(v, list | tuple)}
        means = {k: float(np.mean(v)) for k, v in metrics.items()}  # a lone value is its own mean
        clean = {k: v for k, v in means.items() if math.isfinite(v)}
        row: dict[str, object] = {"step": int(step), "time": time.time(), **clean}
        if per_seed:
            row["seeds"] = {k: [x if math.isfinite(x) else None for x in v] for k, v in per_seed.items()}
        with self.path.open("a") as f:
            f.write(json.dumps(row, allow_nan=False) + "\n")
        if self.writer is not None:
            for k, v in clean.items():
                self.writer.add_scalar(k, v, int(step))
            for k, xs in per_seed.items():
                for i, x in enumerate(xs):
                    if math.isfinite(x):
                        self.writer.add_scalar(f"{k}/seed_{self.first_seed + i}", x, int(step))
            self.writer.flush()

    def close(self):
        if self.writer is not None:
            self.writer.close()


@dataclasses.dataclass(frozen=True)
class Points:
    """Where a program's runs write their outputs: the logdir itself, or with --sweep one folder a
    point (LOGDIR/SETTING=VALUE/), each holding its point's config.json, metrics.jsonl, curves,
    videos and rollouts as a run of `seeds` seeds would (the program's config.json and checkpoints
    stay in the logdir). Run r of the program is point r // seeds."""

    folders: tuple[pathlib.Path, ...]
    names: tuple[str, ...]  # each point's SETTING=VALUE ("" without a sweep)
    seeds: int

    @classmethod
    def of(cls, cfg) -> Points:
        from elvis_mjx.config import point_name

        logdir = pathlib.Path(cfg.logdir)
        if not cfg.sweep:
            return cls((logdir,), ("",), cfg.seeds)
        names = tuple(point_name(p) for p in cfg.points())
        return cls(tuple(logdir / n for n in names), names, cfg.seeds)

    def runs(self, point: int) -> range:
        """The program's runs of one point."""
        return range(point * self.seeds, (point + 1) * self.seeds)

    def part(self, values: dict, point: int) -> dict:
        """The values of one point's runs: a per-run list cut to its seeds (a list when seeds > 1,
        else a float); values shared by all runs (floats) as they are."""
        cut = lambda v: [v[r] for r in self.runs(point)] if self.seeds > 1 else v[point * self.seeds]  # noqa: E731
        return {k: cut(v) if isinstance(v, list | tuple) and len(self.folders) > 1 else v for k, v in values.items()}


class PointLogs:
    """A MetricsLogger per point (Points): log(step, metrics of all runs) writes each its part."""

    def __init__(self, points: Points, tensorboard: bool, purge_step: int | None, first_seed: int):
        self.points = points
        for folder in points.folders:
            folder.mkdir(parents=True, exist_ok=True)
        self.loggers = [MetricsLogger(f, tensorboard, purge_step, first_seed) for f in points.folders]

    def log(self, step: int, metrics: dict) -> None:
        for i, logger in enumerate(self.loggers):
            logger.log(step, self.points.part(metrics, i))

    def close(self) -> None:
        for logger in self.loggers:
            logger.close()


def read_metrics(path: pathlib.Path) -> list[dict]:
    """Parses metrics.jsonl, skipping a partially written last line."""
    return _parse(path.read_text().splitlines()) if path.exists() else []


def _parse(lines: list[str]) -> list[dict]:
    rows = []
    for line in lines:
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


def cut_metrics(path: pathlib.Path, step: int) -> tuple[list[dict], int]:
    """Keeps the rows of metrics.jsonl up to `step` (and drops a partial last line), rewriting the
    file atomically; returns (kept rows, number dropped)."""
    if not path.exists():
        return [], 0
    lines = path.read_text().splitlines()  # read once: the counts below and the rows agree
    rows = _parse(lines)
    kept = [r for r in rows if r.get("step", 0) <= step]
    if len(kept) == len(lines):
        return kept, 0
    tmp = path.with_suffix(".jsonl.tmp")
    tmp.write_text("".join(json.dumps(r, allow_nan=False) + "\n" for r in kept))
    tmp.replace(path)
    return kept, len(lines) - len(kept)


def plot_curves(logdir: pathlib.Path, title: str = "") -> pathlib.Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_metrics(logdir / "metrics.jsonl")
    fig, ax = plt.subplots(figsize=(6, 4))
    ev = [(r["step"], r["eval/return_mean"]) for r in rows if "eval/return_mean" in r]
    tr = [(r["step"], r["train/episode_return"]) for r in rows if r.get("train/episodes", 0) > 0]
    # A multi-seed run: the eval mean over seeds, and the band from its lowest to its highest seed.
    spread = [
        (r["step"], min(v), max(v))
        for r in rows
        if (v := [x for x in r.get("seeds", {}).get("eval/return_mean", []) if x is not None])
    ]
    if tr:
        ax.plot(*zip(*tr, strict=True), alpha=0.5, label="train episodes")
    if ev:
        ax.plot(*zip(*ev, strict=True), marker="o", label="eval" + (" (mean over seeds)" if spread else ""))
    if spread:
        x, lo, hi = zip(*spread, strict=True)
        ax.fill_between(x, lo, hi, alpha=0.2, label="eval, lowest to highest seed")
    ax.set_xlabel("agent steps")
    ax.set_ylabel("episode return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    out = logdir / "curves.png"
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def write_video(path: pathlib.Path, obs: np.ndarray, recon: np.ndarray | None, fps: int = 25, scale: int = 4) -> None:
    """obs, recon uint8 [T, H, W, 3] -> mp4 of the two side by side, upscaled; the observations
    alone when the agent reports no reconstruction (recon None)."""
    import cv2

    frames = obs if recon is None else np.concatenate([obs, recon], axis=2)
    t, h, w, _ = frames.shape
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), fps, (w * scale, h * scale))
    if not writer.isOpened():
        raise RuntimeError(f"opencv cannot write {path}")
    for f in frames:
        big = cv2.resize(f, (w * scale, h * scale), interpolation=cv2.INTER_NEAREST)
        writer.write(cv2.cvtColor(big, cv2.COLOR_RGB2BGR))
    writer.release()
