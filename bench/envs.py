"""Env steps/s per task and batch size, with raw `mjx.step` of the same model as the ceiling.

    python bench/envs.py                                  # all 20 tasks at 16, 1024, 8192 envs
    python bench/envs.py --tasks cheetah_run --envs 8192 --pixels

"env steps/s" counts agent steps (action_repeat=2 control steps each) summed over envs, through
`BatchedEnv.step` (physics, post-step kinematics, reward, observation, auto-reset). The ceiling
runs exactly the same number of `mjx.step` calls on the same model and batch, with nothing else.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from mujoco import mjx  # noqa: E402

import tasks  # noqa: E402
from bench.common import print_table, save, timed  # noqa: E402
from tasks.batched import BatchedEnv  # noqa: E402


def env_rate(name: str, num_envs: int, steps: int, obs_type: str):
    env = BatchedEnv(tasks.make(name, obs_type=obs_type), num_envs)
    A = env.action_size

    @jax.jit
    def run(key):
        state = env.reset(key)

        def body(s, k):
            a = jax.random.uniform(k, (num_envs, A), minval=-1, maxval=1)
            return env.step(s, a), None

        s, _ = jax.lax.scan(body, state, jax.random.split(key, steps))
        return s.reward

    # The reset is inside `run`; time it separately and subtract.
    @jax.jit
    def reset_only(key):
        return env.reset(key).reward

    _, t_reset, _ = timed(reset_only, jax.random.PRNGKey(1))
    c, t, _ = timed(run, jax.random.PRNGKey(0))
    return c, num_envs * steps / max(t - t_reset, 1e-9), env


def raw_rate(env: BatchedEnv, num_envs: int, steps: int):
    task = env.task
    m = task.mjx_model
    n_phys = steps * task.action_repeat * task.n_sub_steps

    @jax.jit
    def run(key):
        d = jax.vmap(lambda _: mjx.make_data(m))(jnp.arange(num_envs))
        d = d.replace(qpos=d.qpos + 0.01 * jax.random.normal(key, d.qpos.shape))

        def body(d, k):
            d = d.replace(ctrl=jax.random.uniform(k, d.ctrl.shape, minval=-1, maxval=1))
            return jax.vmap(mjx.step, in_axes=(None, 0))(m, d), None

        d, _ = jax.lax.scan(body, d, jax.random.split(key, n_phys))
        return d.qpos

    _, t, _ = timed(run, jax.random.PRNGKey(0))
    return num_envs * steps / t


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
            c, rate, env = env_rate(name, n, a.steps, "state")
            ceil = raw_rate(env, n, a.steps)
            row = [name, n, rate, ceil, f"{rate / ceil:.0%}", c]
            if a.pixels:
                row.insert(4, env_rate(name, n, a.steps, "pixels")[1])
            rows.append(row)
            print(row, flush=True)
    text = print_table("Env steps/s (agent steps, action_repeat 2)", header, rows)
    save("envs", text, rows, header)


if __name__ == "__main__":
    main()
