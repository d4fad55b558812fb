"""MJX vs dm_control: qpos divergence over 100 agent steps from identical states and actions (CPU).

    python bench/divergence.py                   # all 20 tasks
    python bench/divergence.py --tasks hopper_hop
    python bench/divergence.py --solver playground --episodes 100   # + returns of 100 random episodes

For each task: a dm_control episode is reset (seed 3), its state is copied into our task with
`state_from_physics`, and both step the same 100 uniform random actions. The table gives the largest
|qpos difference| over the horizon and the step where it first exceeds 1e-3. Smooth tasks
(cartpole, pendulum, acrobot) are asserted in tests/test_tasks.py; contact tasks diverge because
MJX's collision and solver differ from MuJoCo's in float32 and chaotic contact amplifies that.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "osmesa")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import tasks  # noqa: E402
from bench.common import print_table, save  # noqa: E402


def divergence(name: str, steps: int = 100, solver: str = "playground", episodes: int = 0):
    from dm_control import suite

    task = tasks.make(name, obs_type="state", solver=solver)
    cls = type(task)
    env = suite.load(cls.domain, name[len(cls.domain) + 1 :], task_kwargs={"random": 3})
    env.reset()
    state = task.state_from_physics(env.physics)
    actions = np.random.default_rng(2).uniform(-1, 1, size=(steps, task.action_size))
    step = jax.jit(task.step)
    worst, first_bad, ret_ours, ret_dm = 0.0, None, 0.0, 0.0
    for i, a in enumerate(actions):
        ret_dm += sum(env.step(a).reward for _ in range(task.action_repeat))
        state = step(state, jnp.asarray(a, jnp.float32))
        ret_ours += float(state.reward)
        err = float(np.max(np.abs(np.asarray(state.data.qpos) - env.physics.data.qpos)))
        worst = max(worst, err)
        if first_bad is None and err > 1e-3:
            first_bad = i + 1
    row = [name, f"{worst:.2e}", first_bad if first_bad else "-", f"{ret_ours:.2f}", f"{ret_dm:.2f}"]
    if episodes:
        ours, theirs = random_returns(task, env, episodes)
        row += [f"{ours.mean():.1f} ± {ours.std():.1f}", f"{theirs.mean():.1f} ± {theirs.std():.1f}"]
    return row


def random_returns(task, env, episodes: int):
    """Returns of `episodes` whole episodes of uniform random actions: ours (batched, one program)
    and dm_control's (one after another), each from its own resets."""
    from tasks.batched import BatchedEnv

    batch = BatchedEnv(task, episodes)
    shape = (episodes, task.action_size)

    @jax.jit
    def run(key):
        def body(st, k):
            return batch.step(st, jax.random.uniform(k, shape, minval=-1, maxval=1)), None

        k_reset, k_steps = jax.random.split(key)
        st, _ = jax.lax.scan(body, batch.reset(k_reset), jax.random.split(k_steps, task.episode_length))
        return st.metrics["episode_return"]

    ours = np.asarray(run(jax.random.PRNGKey(0)))
    rng = np.random.default_rng(0)
    spec = env.action_spec()
    theirs = []
    for _ in range(episodes):
        ts, total = env.reset(), 0.0
        for _ in range(task.episode_length):  # one action per agent step, held for the action repeat
            a = rng.uniform(spec.minimum, spec.maximum)
            for _ in range(task.action_repeat):
                ts = env.step(a)
                total += ts.reward or 0.0
        theirs.append(total)
    return ours, np.asarray(theirs)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", nargs="*", default=None)
    p.add_argument("--solver", default="playground", choices=("playground", "dm_control"), help="our tasks' solver")
    p.add_argument("--episodes", type=int, default=0, help="also compare the returns of this many random episodes")
    a = p.parse_args()
    rows = []
    for name in a.tasks or tasks.DMC_TASKS:
        rows.append(divergence(name, solver=a.solver, episodes=a.episodes))
        print(rows[-1], flush=True)
    header = [
        "task",
        "max |qpos diff| over 100 agent steps",
        "first step > 1e-3",
        "return (ours)",
        "return (dm_control)",
    ]
    if a.episodes:
        header += [f"{a.episodes} random episodes (ours)", f"{a.episodes} random episodes (dm_control)"]
    text = print_table(f"MJX ({a.solver} solver) vs dm_control divergence (same state, same actions)", header, rows)
    save("divergence", text, rows, header)


if __name__ == "__main__":
    main()
