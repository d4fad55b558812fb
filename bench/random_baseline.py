"""Return of a uniform random policy (the floor a learning result must clearly beat), or of a
constant action (--constant A: what a policy that has collapsed to one action earns).

python bench/random_baseline.py --task cartpole_balance --episode-length 200 --episodes 100
python bench/random_baseline.py --task cartpole_balance --episode-length 200 --constant 0 1
"""

from __future__ import annotations

import argparse
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import tasks  # noqa: E402
from tasks.batched import BatchedEnv  # noqa: E402


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="cartpole_balance")
    p.add_argument("--episode-length", type=int, default=500)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--action-repeat", type=int, default=2, help="control steps per agent step (DMC: 2)")
    p.add_argument("--constant", nargs="*", type=float, default=None, help="constant actions to evaluate instead")
    a = p.parse_args()
    task = tasks.make(a.task, obs_type="state", episode_length=a.episode_length, action_repeat=a.action_repeat)
    env = BatchedEnv(task, a.episodes)

    shape = (a.episodes, env.action_size)

    @jax.jit
    def run(key, const, use_const):
        s = env.reset(key)

        def body(s, k):
            rand = jax.random.uniform(k, shape, minval=-1, maxval=1)
            return env.step(s, jnp.where(use_const, jnp.full(shape, const), rand)), None

        return jax.lax.scan(body, s, jax.random.split(key, a.episode_length))[0].metrics["episode_return"]

    policies = [("uniform random actions", 0.0, False)]
    if a.constant is not None:
        policies = [(f"constant action {c:+g}", c, True) for c in a.constant]
    for name, c, use in policies:
        r = np.asarray(run(jax.random.PRNGKey(a.seed), jnp.float32(c), use))
        print(
            f"{a.task}, {a.episode_length}-step episodes, action repeat {a.action_repeat}, {name}, "
            f"{a.episodes} episodes: "
            f"return {r.mean():.1f} ± {r.std():.1f} (min {r.min():.1f}, max {r.max():.1f})"
        )


if __name__ == "__main__":
    main()
