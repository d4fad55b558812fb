"""Env steps/s per task and batch size, with raw `mjx.step` of the same model as the ceiling.

    python bench/envs.py                                  # all 20 tasks at 16, 1024, 8192 envs
    python bench/envs.py --tasks cheetah_run --envs 8192 --pixels

"env steps/s" counts agent steps (action_repeat=2 control steps each) summed over envs, through
`BatchedEnv.step` (physics, reward, observation, auto-reset), timed from a reset batch. The ceiling
runs exactly the same number of `mjx.step` calls on the same model, batch and reset states (the
constraint solver's work depends on the contacts, so both start settled), with nothing else.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
from mujoco import mjx  # noqa: E402

import tasks  # noqa: E402
from bench.common import print_table, save, timed  # noqa: E402
from tasks.batched import BatchedEnv  # noqa: E402


def env_rate(name: str, num_envs: int, steps: int, obs_type: str):
    """(compile s, env steps/s, env, reset state): `steps` batched env steps from a reset batch."""
    env = BatchedEnv(tasks.make(name, obs_type=obs_type), num_envs)
    A = env.action_size
    state = jax.block_until_ready(jax.jit(env.reset)(jax.random.PRNGKey(1)))

    @jax.jit
    def run(state, key):
        def body(s, k):
            a = jax.random.uniform(k, (num_envs, A), minval=-1, maxval=1)
            return env.step(s, a), None

        s, _ = jax.lax.scan(body, state, jax.random.split(key, steps))
        return s.reward

    c, t, _ = timed(run, state, jax.random.PRNGKey(0))
    return c, num_envs * steps / t, env, state


def raw_rate(env: BatchedEnv, state, steps: int):
    """The ceiling: the same number of plain `mjx.step` calls from the same reset states (so the
    same contacts and solver work), random controls, nothing else."""
    task = env.task
    m = task.mjx_model
    n_phys = task.action_repeat * task.n_sub_steps  # physics steps per agent step
    step = jax.vmap(mjx.step, in_axes=(None, 0))

    @jax.jit
    def run(d, key):
        # Same loop nesting as the env (agent steps outside, physics steps inside, one control per
        # agent step): XLA's per-iteration cost differs between nestings, most visibly on CPU.
        def body(d, k):
            d = d.replace(ctrl=jax.random.uniform(k, d.ctrl.shape, minval=-1, maxval=1))
            return jax.lax.fori_loop(0, n_phys, lambda _, x: step(m, x), d), None

        d, _ = jax.lax.scan(body, d, jax.random.split(key, steps))
        return d.qpos

    _, t, _ = timed(run, state.data, jax.random.PRNGKey(0))
    return env.num_envs * steps / t


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", nargs="*", default=None, help="task names (default: all 20 DMC tasks)")
    p.add_argument("--envs", nargs="*", type=int, default=[16, 1024, 8192])
    p.add_argument("--steps", type=int, default=100, help="agent steps per timed run")
    p.add_argument("--pixels", action="store_true", help="also time obs_type=pixels")
    a = p.parse_args()
    names = a.tasks or tasks.DMC_TASKS
    header = ["task", "envs", "env steps/s (state)", "raw mjx.step ceiling", "share of ceiling", "compile s"]
    if a.pixels:
        header.insert(4, "env steps/s (pixels)")
    rows = []
    for name in names:
        for n in a.envs:
            c, rate, env, state = env_rate(name, n, a.steps, "state")
            ceil = raw_rate(env, state, a.steps)
            row = [name, n, rate, ceil, f"{rate / ceil:.0%}", c]
            if a.pixels:
                row.insert(4, env_rate(name, n, a.steps, "pixels")[1])
            rows.append(row)
            print(row, flush=True)
    text = print_table("Env steps/s (agent steps, action_repeat 2)", header, rows)
    save("envs", text, rows, header)


if __name__ == "__main__":
    main()
