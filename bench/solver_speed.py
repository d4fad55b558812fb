"""The constraint solver's share of an MJX step: MuJoCo Playground's solver settings (its iterations,
line-search iterations and contact culling) against dm_control's (iterations 100, line search 50,
every candidate contact), same states, same actions, on this machine.

    python bench/solver_speed.py --tasks cheetah_run walker_walk --envs 64 --steps 20

For each task: a batch of reset states, then `--steps` agent steps of uniform random actions under
`jax.vmap(task.step)`, jitted as one scan, with the task built both ways. Prints the best of 3
timed runs of each, their ratio, and the largest qpos difference between the two after the steps.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import numpy as np  # noqa: E402

import tasks  # noqa: E402
from bench.common import device_line, print_table  # noqa: E402


def rollout_fn(task, envs: int, steps: int):
    @jax.jit
    def run(key):
        k_reset, k_act = jax.random.split(key)
        s = jax.vmap(task.reset)(jax.random.split(k_reset, envs))
        acts = jax.random.uniform(k_act, (steps, envs, task.action_size), minval=-1, maxval=1)
        s, _ = jax.lax.scan(lambda st, a: (jax.vmap(task.step)(st, a), None), s, acts)
        return s.data.qpos

    return run


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", nargs="+", default=["cheetah_run"])
    p.add_argument("--envs", type=int, default=64)
    p.add_argument("--steps", type=int, default=20)
    a = p.parse_args()
    rows = []
    for name in a.tasks:
        times, qpos = {}, {}
        for solver in ("dm_control", "playground"):
            task = tasks.make(name, obs_type="state", solver=solver)
            run = rollout_fn(task, a.envs, a.steps)
            qpos[solver] = np.asarray(run(jax.random.PRNGKey(0)))  # compile + the states compared
            best = float("inf")
            for _ in range(3):
                t = time.perf_counter()
                jax.block_until_ready(run(jax.random.PRNGKey(0)))
                best = min(best, time.perf_counter() - t)
            times[solver] = best
            it = (task.mj_model.opt.iterations, task.mj_model.opt.ls_iterations)
            culled = task.playground_contacts if solver == "playground" else None
            print(f"{name} {solver} iterations {it}, contacts {culled or 'all'}: {best * 1000:.0f} ms", flush=True)
        diff = float(np.max(np.abs(qpos["playground"] - qpos["dm_control"])))
        rows.append(
            [
                name,
                times["dm_control"] * 1000,
                times["playground"] * 1000,
                times["dm_control"] / times["playground"],
                diff,
            ]
        )
    print_table(
        f"{a.envs} envs x {a.steps} agent steps, jax.vmap(task.step) in one jitted scan ({device_line()})",
        ["task", "dm_control solver ms", "playground solver ms", "speed-up", "max |qpos diff|"],
        rows,
    )


if __name__ == "__main__":
    main()
