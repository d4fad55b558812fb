"""Shared helpers for the benchmark scripts: timing, the device line, table and JSON output."""

from __future__ import annotations

import datetime
import json
import os
import pathlib
import time

import jax


def device_line() -> str:
    d = jax.devices()[0]
    kind = getattr(d, "device_kind", d.platform)
    return f"{len(jax.devices())} x {kind} ({d.platform}), jax {jax.__version__}"


def timed(fn, *args, repeats: int = 3):
    """Compiles `fn` (first call, timed separately), then returns (compile_s, best run seconds, out)."""
    t = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    compile_s = time.perf_counter() - t
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t)
    return compile_s, best, out


def xla_flops(fn, *args) -> float:
    """FLOPs of one call of `fn` (jitted here if it is not) as XLA's cost analysis counts them."""
    jitted = fn if hasattr(fn, "lower") else jax.jit(fn)
    cost = jitted.lower(*args).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    return float((cost or {}).get("flops", float("nan")))


def print_table(title: str, header: list[str], rows: list[list]) -> str:
    def cell(v):
        if isinstance(v, float):
            return f"{v:,.0f}" if abs(v) >= 100 else f"{v:.3g}"
        return str(v)

    lines = [f"## {title}", "", f"{datetime.date.today()} · {device_line()}", ""]
    lines.append("| " + " | ".join(header) + " |")
    lines.append("|" + "---|" * len(header))
    for r in rows:
        lines.append("| " + " | ".join(cell(v) for v in r) + " |")
    text = "\n".join(lines) + "\n"
    print(text, flush=True)
    return text


def save(name: str, text: str, rows: list, header: list[str]) -> None:
    """Writes NAME.md and NAME.json under $OUT (the device tool's output folder) or bench/out/."""
    out = pathlib.Path(os.environ.get("OUT") or pathlib.Path(__file__).parent / "out")
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.md").write_text(text)
    payload = {"device": device_line(), "date": str(datetime.date.today()), "header": header, "rows": rows}
    (out / f"{name}.json").write_text(json.dumps(payload, indent=1, default=float))


def restore_run(run_dir: pathlib.Path):
    """A train.py run's (config, trainer, step, carry) from its config.json and latest checkpoint."""
    from elvis_mjx.config import Config
    from elvis_mjx.io.checkpoint import Checkpointer
    from elvis_mjx.training.loop import make_trainer

    cfg = Config.of_run(run_dir)
    tr = make_trainer(cfg)
    carry = tr.shard(jax.jit(tr.init)(jax.random.PRNGKey(0)))
    step, carry = Checkpointer(run_dir / "checkpoints", cfg.keep_checkpoints, cfg.checkpoint_replay).restore(carry)
    return cfg, tr, step, carry
