"""Agent env steps/s of the full training loop (one jitted chunk), with a breakdown, each agent's
FLOPs per env step (acting) and per update, and compile time.

    python bench/train.py                                    # paper preset, 16 envs, cheetah_run
    python bench/train.py --agents elvis dreamerv3 --ratios 512 2048
    python bench/train.py --preset tiny --agents elvis --ratios 4 --chunk 10   # CPU smoke

The replay ratio (replayed sequence steps per agent env step) sets updates per loop step:
updates = ratio * num_envs / (batch * seq_len). A warm-up chunk fills the replay past one sequence
(and compiles); the timed chunk then trains on every loop step. The breakdown times the chunk's
three parts as separate jitted functions on the same state: acting (posterior + planner or actor),
env step with pixels, and the update phase.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from bench.common import print_table, save, timed  # noqa: E402
from bench.flops import matmul_flops  # noqa: E402
from elvis_mjx.presets import make_config  # noqa: E402
from elvis_mjx.training.loop import make_trainer  # noqa: E402


def measure(preset, task, agent, ratio, num_envs, chunk, batch_size=None, seeds=1):
    base = make_config(preset, {"train.batch_size": batch_size}, task=task, agent=agent, num_envs=num_envs, seeds=seeds)
    t = base.train
    upd = max(1, round(ratio * num_envs / (t.batch_size * t.seq_len)))
    cfg = base.replace(chunk_steps=chunk).set(
        {
            "train.updates_per_train": upd,
            "train.train_every": 1,
            "train.seed_steps": 0,
            "train.replay_capacity": max(num_envs * (2 * chunk + t.seq_len + 1), num_envs * 256),
        }
    )
    tr = make_trainer(cfg)
    carry = tr.shard(jax.jit(tr.init)(tr.seed_keys(0)))
    # Warm-up: enough loop steps that the replay holds one sequence per env, plus compile.
    warm_cfg_steps = max(chunk, cfg.train.seq_len + 1)
    t = time.perf_counter()
    for _ in range(-(-warm_cfg_steps // chunk)):
        carry, s = tr.run_chunk(carry)  # run_chunk returns host floats: the work is done
    compile_s = time.perf_counter() - t
    t = time.perf_counter()
    carry, s = tr.run_chunk(carry)
    sec = time.perf_counter() - t
    sps = chunk * num_envs / sec  # per seed
    trained = float(s["train/update_phases"])
    name = agent + (" (host updates)" if tr.host_updates else "")
    bs, sl = tr.agent.batch_size, tr.agent.seq_len
    ratio_text = f"{upd * bs * sl / num_envs:.0f} ({upd} x {bs}x{sl})"
    head = [name, task, seeds, num_envs, ratio_text, sps, sps * seeds]
    if seeds > 1:  # the loop's rate only: the breakdown below times one seed's parts
        return [*head, "–", "–", "–", "–", "–", compile_s, f"{trained:.0f}/{chunk}"]

    # Breakdown on the same state.
    e = carry.env
    k = jax.random.PRNGKey(3)
    agent_state = carry.agent
    act_fn = jax.jit(lambda a_st, obs, first, key: tr.agent.act(agent_state, a_st, obs, first, key, True)[0])
    _, t_act, _ = timed(act_fn, carry.act, e.obs, e.first, k)
    env = tr.env
    _, t_env, _ = timed(jax.jit(env.step), e, jnp.zeros((num_envs, tr.task.action_size)))
    batch_keys = jax.random.split(k, upd)

    def one(st, kk, replay):
        return tr.update(st, replay, kk)[0]

    if tr.host_updates:  # as run_chunk does it: one top-level call per update
        one_jit = jax.jit(one)

        def updates(agent_state, replay):
            for kk in batch_keys:
                agent_state = one_jit(agent_state, kk, replay)
            return agent_state.updates
    else:

        @jax.jit
        def updates(agent_state, replay):
            return jax.lax.scan(lambda st, kk: (one(st, kk, replay), None), agent_state, batch_keys)[0].updates

    _, t_upd, _ = timed(updates, carry.agent, carry.replay)
    per_step = sec / chunk
    # Matmul FLOPs (loops times their trip counts): acting per env step, and one update.
    act_flops = matmul_flops(act_fn, carry.act, e.obs, e.first, k).flops / num_envs
    upd_flops = matmul_flops(one, carry.agent, k, carry.replay).flops
    return [
        *head,
        f"{t_act / per_step:.0%}",
        f"{t_env / per_step:.0%}",
        f"{t_upd / per_step:.0%}",
        act_flops / 1e9,
        upd_flops / 1e9,
        compile_s,
        f"{trained:.0f}/{chunk}",
    ]


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="paper")
    p.add_argument("--tasks", nargs="*", default=["cheetah_run"])
    p.add_argument("--agents", nargs="*", default=["elvis", "dreamerv3", "tdmpc2"])
    p.add_argument("--ratios", nargs="*", type=float, default=[512, 2048])
    p.add_argument("--num-envs", type=int, default=16)
    p.add_argument("--chunk", type=int, default=50, help="loop steps in the timed chunk")
    p.add_argument("--batch-size", type=int, default=None, help="sequences per update (default: the preset's)")
    p.add_argument("--seeds", nargs="*", type=int, default=[1], help="runs vmapped in one program (train.py --seeds)")
    a = p.parse_args()
    rows = []
    for task in a.tasks:
        for agent in a.agents:
            for ratio in a.ratios:
                for seeds in a.seeds:
                    rows.append(measure(a.preset, task, agent, ratio, a.num_envs, a.chunk, a.batch_size, seeds))
                    print(rows[-1], flush=True)
    header = [
        "agent",
        "task",
        "seeds",
        "envs per seed",
        "replay ratio (updates x BxT per loop step)",
        "agent steps/s per seed",
        "agent steps/s, all seeds",
        "acting",
        "env+render",
        "updates",
        "GFLOP/env step (acting)",
        "GFLOP/update",
        "warm-up+compile s",
        "trained steps",
    ]
    text = print_table("Full training loop", header, rows)
    save("train", text, rows, header)


if __name__ == "__main__":
    main()
