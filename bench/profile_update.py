"""Where an update's time goes: a `jax.profiler` trace of update phases, as two tables.

    python bench/profile_update.py                                  # default preset, 64 x 64, float32
    python bench/profile_update.py --preset tiny --batch 8x16       # the CPU check of the script itself

It times `--updates` updates of `Agent.update` in one jitted `lax.scan` (as bench/model.py), then
traces the same program once more and reads the trace's per-op events back:
  * by part: the named scopes of the learner (`world_model/{encoder,observe,decoder}`,
    `actor/{imagine,lambda_return}`, `critics`, `optimizer_*`), forward and backward apart;
  * the top ops (fusions and library calls), each with the scope its HLO metadata names.
On a GPU the events are the device's kernels; on a CPU they are XLA:CPU's per-thunk events
(`--xla_cpu_enable_xprof_traceme`, set here), so the script runs and is checked on a CPU too.
Times are summed over every call of an op (a scan body's ops count once per trip), per update.
"""

from __future__ import annotations

import os

os.environ["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "") + " --xla_cpu_enable_xprof_traceme=true"

import argparse  # noqa: E402
import collections  # noqa: E402
import gzip  # noqa: E402
import json  # noqa: E402
import pathlib  # noqa: E402
import re  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import jax  # noqa: E402

from bench.flops import LEARNER_PARTS as PARTS  # noqa: E402
from bench.model import update_scan  # noqa: E402

_INSTR = re.compile(r"^\s*(?:ROOT )?%?([\w.\-]+) = .*?(?:calls=%?([\w.\-]+))?.*?op_name=\"([^\"]*)\"")


def op_names(hlo_text: str) -> dict[str, str]:
    """{HLO instruction name: its op_name metadata} for every instruction of a compiled module."""
    out = {}
    for line in hlo_text.splitlines():
        m = _INSTR.match(line)
        if m:
            out[m.group(1)] = m.group(3)
    return out


def part_of(op_name: str) -> str:
    """The learner part an op belongs to, with `/bwd` for the gradient's ops."""
    scopes = re.split(r"[/()]", op_name)
    part = next((p for p in PARTS if any(s == p or s.startswith(p + "_") for s in scopes)), "other")
    return part + ("/bwd" if "transpose(" in op_name else "")


def device_events(trace: dict | list) -> list[dict]:
    """The trace's complete events on an accelerator ('/device:GPU' processes), else all of them."""
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    names = {e["pid"]: e["args"]["name"] for e in events if e.get("ph") == "M" and e.get("name") == "process_name"}
    gpu = {pid for pid, n in names.items() if "GPU" in n or "/device:" in n and "CPU" not in n}
    return [e for e in events if e.get("ph") == "X" and (not gpu or e.get("pid") in gpu)]


def attribute(events: list[dict], names: dict[str, str]) -> tuple[dict, dict, float]:
    """({part: µs}, {op: (µs, part)}, µs of events with no HLO op) summed over the events."""
    by_part, by_op, unmatched = collections.Counter(), {}, 0.0
    for e in events:
        op = (e.get("args") or {}).get("hlo_op") or e["name"]
        if op not in names:
            op = op.replace("_", ".") if op.replace("_", ".") in names else op
        if op not in names:
            unmatched += e.get("dur", 0.0) if "GPU" in str(e.get("pid")) else 0.0
            continue
        part = part_of(names[op])
        by_part[part] += e.get("dur", 0.0)
        t, _ = by_op.get(op, (0.0, part))
        by_op[op] = (t + e.get("dur", 0.0), part)
    return dict(by_part), by_op, unmatched


def profile(
    preset: str, dtype: str, b: int, t: int, updates: int, top: int, action_size: int = 6, image_size: int = 64
):
    _, state, batch, run = update_scan(preset, dtype, b, t, updates, action_size, image_size=image_size)
    t0 = time.perf_counter()
    compiled = jax.jit(run).lower(state, batch, jax.random.PRNGKey(2)).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(state, batch, jax.random.PRNGKey(2)))  # warm
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(state, batch, jax.random.PRNGKey(3)))
    wall = (time.perf_counter() - t0) / updates
    with tempfile.TemporaryDirectory() as d:
        jax.profiler.start_trace(d, create_perfetto_trace=True)
        jax.block_until_ready(compiled(state, batch, jax.random.PRNGKey(4)))
        jax.profiler.stop_trace()
        (path,) = pathlib.Path(d).rglob("perfetto_trace.json.gz")
        trace = json.load(gzip.open(path))
    by_part, by_op, unmatched = attribute(device_events(trace), op_names(compiled.as_text()))
    busy = sum(by_part.values())
    return {
        "device": jax.devices()[0].device_kind,
        "config": f"{preset} {dtype} {b}x{t}",
        "updates_per_s": 1.0 / wall,
        "wall_ms": wall * 1e3,
        "busy_ms": busy / 1e3 / updates,
        "unmatched_ms": unmatched / 1e3 / updates,
        "compile_s": compile_s,
        "parts": {k: v / 1e3 / updates for k, v in sorted(by_part.items(), key=lambda kv: -kv[1])},
        "ops": [(op, us / 1e3 / updates, part) for op, (us, part) in sorted(by_op.items(), key=lambda kv: -kv[1][0])][
            :top
        ],
    }


def markdown(r: dict) -> str:
    busy = max(r["busy_ms"], 1e-9)
    lines = [
        f"{r['config']} on {r['device']}: {r['updates_per_s']:.2f} updates/s ({r['wall_ms']:.1f} ms each); "
        f"ops traced {r['busy_ms']:.1f} ms per update "
        "(on a GPU, wall - traced = the card idle between kernels; on a CPU, threads overlap); "
        f"kernels with no HLO op {r['unmatched_ms']:.1f} ms; compile {r['compile_s']:.0f} s",
        "",
        "| part | ms per update | share of traced |",
        "|---|---:|---:|",
        *(f"| {k} | {v:.2f} | {v / busy:.0%} |" for k, v in r["parts"].items()),
        "",
        "| op | part | ms per update | share of traced |",
        "|---|---|---:|---:|",
        *(f"| `{op}` | {part} | {ms:.2f} | {ms / busy:.0%} |" for op, ms, part in r["ops"]),
    ]
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="default")
    p.add_argument("--batch", nargs="+", default=["64x64"], help="B x T, one profile each")
    p.add_argument("--dtypes", nargs="+", default=["float32"])
    p.add_argument("--updates", type=int, default=5)
    p.add_argument("--top", type=int, default=15)
    p.add_argument("--image-size", type=int, default=64, help="frame side (the CPU tests train on 32)")
    p.add_argument("--out", default="", help="folder for profile.md and profile.json")
    a = p.parse_args(argv)
    results = []
    for dtype in a.dtypes:
        for bt in a.batch:
            b, t = map(int, bt.split("x"))
            r = profile(a.preset, dtype, b, t, a.updates, a.top, image_size=a.image_size)
            print(markdown(r) + "\n", flush=True)
            results.append(r)
            if a.out:  # after each profile: a call cut short keeps the ones done
                out = pathlib.Path(a.out)
                out.mkdir(parents=True, exist_ok=True)
                (out / "profile.md").write_text("\n\n".join(markdown(r) for r in results) + "\n")
                (out / "profile.json").write_text(json.dumps(results, indent=1))
    return results


if __name__ == "__main__":
    main()
