"""Renderer frames/s per task at 1024 and 4096 envs, and render time / physics time per agent step.

    python bench/render.py                         # all 20 tasks
    python bench/render.py --tasks cheetah_run --envs 4096

Frames are 64x64 RGB of the task's pixel camera, rendered with `jax.vmap(Renderer.rgb)` over a batch
of distinct states (reset + 20 random agent steps). "physics" is one agent step (action_repeat=2
control steps with state observations) of the same batch through `BatchedEnv.step`.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import jax  # noqa: E402

import tasks  # noqa: E402
from bench.common import print_table, save, timed  # noqa: E402
from tasks.batched import BatchedEnv  # noqa: E402


def states(name: str, n: int):
    """(env, its jitted step, a batch of n distinct states: reset + 20 random agent steps). The
    steps run as a Python loop over the same jitted `env.step` that the physics column times, so
    only one env-step program is compiled (at 4096 envs a scanned roll-out doubled compile time)."""
    env = BatchedEnv(tasks.make(name, obs_type="state"), n)
    step = jax.jit(env.step)
    s = jax.jit(env.reset)(jax.random.PRNGKey(0))
    for k in jax.random.split(jax.random.PRNGKey(1), 20):
        s = step(s, jax.random.uniform(k, (n, env.action_size), minval=-1, maxval=1))
    return env, step, s


def measure(name: str, n: int, reps: int):
    env, step, s = states(name, n)
    r = tasks.make(name, obs_type="pixels").renderer
    render = jax.jit(lambda d: jax.vmap(r.rgb)(d))
    c, t_render, _ = timed(render, s.data, repeats=reps)
    a = jax.numpy.zeros((n, env.action_size))
    _, t_phys, _ = timed(step, s, a, repeats=reps)
    return n / t_render, t_render / t_phys, c


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", nargs="*", default=None, help="task names (default: all 20)")
    p.add_argument("--envs", nargs="*", type=int, default=[1024, 4096])
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args()
    rows = []
    for name in a.tasks or tasks.DMC_TASKS:
        for n in a.envs:
            fps, ratio, c = measure(name, n, a.repeats)
            rows.append([name, n, fps, f"{ratio:.2f}", c])
            print(rows[-1], flush=True)
    header = ["task", "envs", "frames/s (64x64 RGB)", "render / physics time per agent step", "compile s"]
    text = print_table("Renderer throughput", header, rows)
    save("render", text, rows, header)


if __name__ == "__main__":
    main()
