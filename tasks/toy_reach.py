"""toy_reach: a pure-JAX task for fast tests of the loop, resume and CLI (no MJX, no renderer).

It meets the same contract as `tasks.base.Task` (reset/step of one env, pixels or state, action
repeat, frame dropout, EnvState), so the loop, the agents and the checkpoints treat it as any
task; it compiles in a fraction of a second where an MJX task takes tens of seconds on a CPU.

A point in the square [-1, 1]^2 moves at its commanded velocity (action [2] in [-1, 1], times
`SPEED`) for `action_repeat` control steps of `DT` seconds, stopped by the walls. A target is drawn
per episode. Reward per control step: 1 - distance / (2 sqrt 2), summed over the action repeat.
Pixels: the point as a red blob, the target as a green one, on black. State: (qpos, qvel, target).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from tasks.base import EnvState, TaskConfig, finish_step

SPEED, DT, BLOB = 1.0, 0.1, 0.3


class PointData(struct.PyTreeNode):
    qpos: jax.Array  # float32 [2] the point
    qvel: jax.Array  # float32 [2] its velocity


class ToyReach:
    """The toy task (see the module docstring); same contract as `tasks.base.Task`."""

    domain = "toy"
    task_name = "toy_reach"
    action_size = 2
    control_dt = DT

    @staticmethod
    def default_config() -> TaskConfig:
        return TaskConfig(episode_length=50)

    def __init__(self, config: TaskConfig | None = None):
        self.config = config or self.default_config()
        self.action_repeat = self.config.action_repeat
        self.episode_length = self.config.episode_length
        n = self.config.image_size
        self._grid = jnp.stack(jnp.meshgrid(jnp.linspace(-1, 1, n), jnp.linspace(1, -1, n)), -1)  # [n, n, 2] (x, y)

    @property
    def observation_shape(self) -> tuple[int, ...]:
        if self.config.obs_type == "state":
            return (6,)
        return (self.config.image_size, self.config.image_size, 3)

    def observe(self, data: PointData, info: dict, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        if self.config.obs_type == "state":
            return jnp.concatenate([data.qpos, data.qvel, info["target"]]), jnp.float32(0.0)
        blob = lambda p: jnp.exp(-jnp.sum((self._grid - p) ** 2, -1) / (2 * BLOB**2))
        img = jnp.stack([blob(data.qpos), blob(info["target"]), jnp.zeros(self._grid.shape[:2])], -1)
        img = jnp.round(img * 255.0).astype(jnp.uint8)
        dropped = jnp.float32(0.0)
        if self.config.frame_dropout > 0:
            drop = jax.random.bernoulli(key, self.config.frame_dropout)
            img = jnp.where(drop, jnp.zeros_like(img), img)
            dropped = drop.astype(jnp.float32)
        return img, dropped

    def reward_of(self, data: PointData, info: dict) -> jax.Array:
        return 1.0 - jnp.linalg.norm(data.qpos - info["target"]) / (2 * jnp.sqrt(2.0))

    def reset(self, key: jax.Array) -> EnvState:
        key, k_pos, k_target, k_obs = jax.random.split(key, 4)
        data = PointData(qpos=jax.random.uniform(k_pos, (2,), minval=-1, maxval=1), qvel=jnp.zeros(2))
        info = {"target": jax.random.uniform(k_target, (2,), minval=-0.8, maxval=0.8)}
        obs, dropped = self.observe(data, info, k_obs)
        return EnvState.start(data, obs, dropped, info, key)

    def reward(self, state: EnvState) -> jax.Array:
        return self.reward_of(state.data, state.info)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        action = jnp.asarray(action)
        if action.shape != (self.action_size,):
            raise ValueError(f"toy_reach: action must have shape ({self.action_size},), got {tuple(action.shape)}")

        def control(d, _):
            vel = jnp.clip(action, -1.0, 1.0) * SPEED
            pos = jnp.clip(d.qpos + vel * DT, -1.0, 1.0)
            d = PointData(qpos=pos, qvel=jnp.where(jnp.abs(pos) >= 1.0, 0.0, vel))
            return d, self.reward_of(d, state.info)

        data, rewards = jax.lax.scan(control, state.data, None, length=self.action_repeat)
        reward = jnp.sum(rewards)
        finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.isfinite(reward)
        return finish_step(state, data, reward, finite, self.observe, self.episode_length)

    def rollout_extras(self, data: PointData) -> dict[str, jax.Array]:
        return {"qpos": data.qpos, "qvel": data.qvel}

    def describe(self) -> dict[str, Any]:
        return {"task": self.task_name, **dataclasses.asdict(self.config)}


TASKS = [ToyReach]
