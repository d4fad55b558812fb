"""Evaluation episodes and the rollout file they leave for the viewer (docs/DESIGN.md, Data).

`make_evaluate(...)` returns evaluate(agent_state, key) -> (returns [E], Rollout of env 0, extra):
E episodes in parallel from fresh resets, the agent acting without exploration noise.

The rollout file (`rollouts/eval_STEP.npz`, `write` / `read`) holds one `Rollout` flattened to
arrays plus `task`, `step` and `returns` [E]; its keys are the field names below, the planner's
and the task's entries at top level. Writer, evaluation and viewer share this one schema.
"""

from __future__ import annotations

import pathlib

import jax
import numpy as np
from flax import struct


class Rollout(struct.PyTreeNode):
    """One episode of env 0, step-major [T, ...].

    obs: uint8 [T, S, S, 3] the observation
    reward [T], action [T, A]: the reward on arriving at obs, the action taken from it
    task: the task's own per-step arrays (`Task.rollout_extras`: qpos [T, nq], qvel [T, nv];
          sand_spray adds height [T, G, G])
    plan: the planner's outputs per step when the agent plans (ELVIS: mean [T, M, H, A],
          std, mode_scores [T, M], best_mode [T], top_samples [T, K, H, A], top_scores [T, K]), else {}
    images: what the agent reports of each step (`Agent.report`): ELVIS "recon" uint8 [T, S, S, 3] (its
          reconstruction of obs) and, when planning, "imagined" [T, H, S, S, 3]; {} for TD-MPC2
    """

    obs: jax.Array
    reward: jax.Array
    action: jax.Array
    task: dict[str, jax.Array]
    plan: dict[str, jax.Array]
    images: dict[str, jax.Array]

    @property
    def recon(self):
        """The agent's reconstructions [T, S, S, 3], or None if it reports none."""
        return self.images.get("recon")

    def arrays(self) -> dict[str, jax.Array]:
        """The file's arrays: the fixed fields, then the task's, the planner's and the agent's images
        at top level."""
        out = {"obs": self.obs, "reward": self.reward, "action": self.action}
        out.update(self.task)
        out.update(self.plan)
        out.update(self.images)
        return out


def make_evaluate(agent, eval_env, task, episode_length: int, num_episodes: int):
    """evaluate(agent_state, key) -> (episode returns [E], Rollout of env 0, task's end metrics)."""

    def evaluate(agent_state, key):
        k_env, key = jax.random.split(key)
        e0 = eval_env.reset(k_env)
        a0 = agent.init_act_state(num_episodes)

        def step(c, k):
            e, a_state = c
            k_act, k_img = jax.random.split(k)
            action, a_new, info = agent.act(agent_state, a_state, e.obs, e.first, k_act, False)
            rec = Rollout(
                obs=e.obs[0],
                reward=e.reward[0],
                action=action[0],
                task={k: v[0] for k, v in task.rollout_extras(e.data).items()},
                plan={k: v[0] for k, v in info.items()} if agent.plans else {},
                images=agent.report(agent_state, a_new, info, k_img),
            )
            return (eval_env.step(e, action), a_new), rec

        (e_end, _), recs = jax.lax.scan(step, (e0, a0), jax.random.split(key, episode_length))
        # Task-specific episode-end metrics (sand_spray's surface quality) ride along.
        extra = {k: v for k, v in e_end.metrics.items() if k.startswith("r_")}
        return e_end.metrics["episode_return"], recs, extra

    return evaluate


def make_random_return(eval_env, episode_length: int, num_episodes: int):
    """random_return(key) -> episode returns [E] of uniform random actions in [-1, 1]: the floor an
    evaluation's return is read against (eval/random_return)."""

    def random_return(key):
        k_env, key = jax.random.split(key)
        shape = (num_episodes, eval_env.action_size)

        def step(e, k):
            return eval_env.step(e, jax.random.uniform(k, shape, minval=-1.0, maxval=1.0)), None

        e_end, _ = jax.lax.scan(step, eval_env.reset(k_env), jax.random.split(key, episode_length))
        return e_end.metrics["episode_return"]

    return random_return


def check_seed_index(index: int, seeds: int) -> None:
    """ValueError in one line unless `index` names a seed of a run of `seeds` (--seed-index)."""
    if not 0 <= index < seeds:
        raise ValueError(f"--seed-index {index}: the run has seeds 0 to {seeds - 1}")


def folder(logdir: pathlib.Path, seed_index: int = 0, seeds: int = 1) -> pathlib.Path:
    """Where a run's rollout files are: rollouts/, or rollouts/seed_I/ for seed index I of a
    multi-seed run (--seeds); ValueError for an index the run does not have."""
    check_seed_index(seed_index, seeds)
    return logdir / "rollouts" if seeds == 1 else logdir / "rollouts" / f"seed_{seed_index}"


def write(path: pathlib.Path, task: str, step: int, rollout: Rollout, returns) -> None:
    """The rollout file (npz, written to a temp name then renamed)."""
    data = {k: np.asarray(v) for k, v in rollout.arrays().items()}
    tmp = path.with_suffix(".tmp.npz")
    head = {"task": np.array(task), "step": np.array(step), "returns": np.asarray(returns)}
    np.savez_compressed(tmp, allow_pickle=False, **head, **data)
    tmp.replace(path)


def read(path: pathlib.Path) -> dict[str, np.ndarray]:
    """A rollout file's arrays by name (raises ValueError for a file holding Python objects)."""
    with np.load(path) as f:
        return {k: f[k] for k in f.files}
