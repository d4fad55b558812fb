"""A batch of `num_envs` environments with auto-reset, as one set of jittable functions.

Why not brax's `AutoResetWrapper`: it resets a finished env to the *first* state it was ever reset to
(a cached `first_pipeline_state`), so every later episode would start from the same pose; dm_control
samples a fresh initial state per episode. Here a finished env is reset with its own key.

Auto-reset happens at the start of the step after `done` (the terminal observation is returned
first, as DreamerV3's driver sees it), and the reset work is behind one batch-level `lax.cond`:
DMC episodes all have the same length, so the (expensive: cheetah settles for 200 physics steps)
reset runs only on steps where some env actually finished, not inside every vmapped step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from tasks.base import EnvState, Task


class BatchedEnv:
    """Wraps one `Task` for `num_envs` envs. `reset(key) -> EnvState[B]`, `step(state, a[B, A])`."""

    def __init__(self, task: Task, num_envs: int):
        if num_envs <= 0:
            raise ValueError(f"num_envs must be positive, got {num_envs}")
        self.task = task
        self.num_envs = num_envs
        self.action_size = task.action_size

    def reset(self, key: jax.Array) -> EnvState:
        return jax.vmap(self.task.reset)(jax.random.split(key, self.num_envs))

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        """Steps every env; envs whose previous state was `done` are reset instead (reward 0)."""
        want = (self.num_envs, self.action_size)
        if tuple(action.shape) != want:
            raise ValueError(f"action must have shape {want} (num_envs, action_size), got {action.shape}")
        stepped = jax.vmap(self.task.step)(state, action)

        def reset_done(s: EnvState) -> EnvState:
            keys = jax.vmap(lambda k: jax.random.split(k)[0])(state.rng)
            fresh = jax.vmap(self.task.reset)(keys)
            # Carry the running non-finite counter across the reset.
            fresh = fresh.replace(
                metrics={**fresh.metrics, "nonfinite": state.metrics["nonfinite"]},
            )

            def pick(a, b):
                mask = state.done.reshape(state.done.shape + (1,) * (a.ndim - 1))
                return jnp.where(mask, a, b)

            return jax.tree.map(pick, fresh, s)

        return jax.lax.cond(jnp.any(state.done), reset_done, lambda s: s, stepped)
