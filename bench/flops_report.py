"""True matmul FLOPs of a preset: per acting env step, per update, per env step of the whole loop,
and the env steps/s a card of the given peak could reach at best (the FLOP roofline).

    python bench/flops_report.py --presets default --tasks cheetah_run [--peak 798]
    python bench/flops_report.py --presets default --by-part     # one update's FLOPs by learner part

Traced, not run (bench/flops.py walks the jaxpr; loops count as often as they run), so it needs no
accelerator and gives the same numbers on any machine. --peak: the card's dense bf16 matmul rate
in TFLOP/s (798 on an H100, as `python bench/peak.py` measures it).
"""

from __future__ import annotations

import argparse
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import jax  # noqa: E402

from bench.common import print_table, save  # noqa: E402
from bench.flops import LEARNER_PARTS, flops_by_part, matmul_flops  # noqa: E402
from elvis_mjx.presets import make_config  # noqa: E402
from elvis_mjx.training.loop import make_trainer  # noqa: E402


def measure(preset: str, task: str, agent: str, peak: float, **overrides):
    cfg = make_config(preset, {"train.replay_capacity": 4096, **overrides}, task=task, agent=agent)
    tr = make_trainer(cfg)
    carry = jax.eval_shape(tr.init, jax.random.PRNGKey(0))
    e, n = carry.env, cfg.num_envs
    act = lambda st, a_st, obs, first, k: tr.agent.act(st, a_st, obs, first, k, True)[0]
    key = jax.random.PRNGKey(0)
    act_f = matmul_flops(act, carry.agent, carry.act, e.obs, e.first, key).flops / n
    upd_f = matmul_flops(tr.update, carry.agent, carry.replay, key).flops
    per_step = act_f + upd_f * cfg.train.updates_per_train / (cfg.train.train_every * n)
    return [
        agent,
        preset,
        task,
        f"{cfg.replay_ratio:.0f}",
        act_f / 1e9,
        upd_f / 1e12,
        per_step / 1e12,
        peak * 1e12 / per_step,
    ]


def by_part(preset: str, task: str, agent: str) -> list[list]:
    """Rows (part, GFLOP per update, share) of one update of the preset's learner, forward and
    backward apart (the learner's named scopes; optimizer steps have no matmuls)."""
    cfg = make_config(preset, {"train.replay_capacity": 4096}, task=task, agent=agent)
    tr = make_trainer(cfg)
    carry = jax.eval_shape(tr.init, jax.random.PRNGKey(0))
    parts = flops_by_part(tr.update, carry.agent, carry.replay, jax.random.PRNGKey(0), parts=LEARNER_PARTS)
    total = sum(parts.values())
    return [[k, v / 1e9, f"{100 * v / total:.1f}%"] for k, v in sorted(parts.items(), key=lambda kv: -kv[1])] + [
        ["all", total / 1e9, "100%"]
    ]


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--presets", nargs="*", default=["default", "paper"])
    p.add_argument("--tasks", nargs="*", default=["cheetah_run"])
    p.add_argument("--agents", nargs="*", default=["elvis"])
    p.add_argument("--peak", type=float, default=798.0, help="dense bf16 TFLOP/s of the card")
    p.add_argument("--by-part", action="store_true", help="one update's FLOPs by learner part instead")
    a = p.parse_args()
    if a.by_part:
        for pr in a.presets:
            rows = by_part(pr, a.tasks[0], a.agents[0])
            title = f"Matmul FLOPs of one {pr} update ({a.agents[0]}, {a.tasks[0]}) by learner part"
            print_table(title, ["part", "GFLOP/update", "share"], rows)
        return
    rows = [measure(pr, t, ag, a.peak) for pr in a.presets for t in a.tasks for ag in a.agents]
    header = [
        "agent",
        "preset",
        "task",
        "replay ratio",
        "GFLOP/env step (acting)",
        "TFLOP/update",
        "TFLOP/env step (loop)",
        f"roofline env steps/s at {a.peak:.0f} TFLOP/s",
    ]
    save("flops", print_table("Matmul FLOPs of the training loop (trip counts included)", header, rows), rows, header)


if __name__ == "__main__":
    main()
