"""Any task as a `brax.envs.Env`, for brax's agents and wrappers (PPO, SAC, `envs.training.wrap`).

    from tasks.brax_env import BraxEnv
    from brax.training.agents.ppo import train as ppo

    env = BraxEnv("cartpole_balance", obs_type="state")   # "pixels": {"pixels/view_0": [64, 64, 3] in [0, 1]}
    make_policy, params, metrics = ppo.train(env, num_timesteps=1_000_000, episode_length=1000, ...)

The view follows brax's conventions, not this project's loop: one control step per `step` (brax's
EpisodeWrapper repeats actions and cuts episodes; pass `action_repeat` / `episode_length` to brax's
`train`), no time limit of its own (a DMC episode ends only by truncation, so `done` stays 0 and brax
bootstraps through the cut), and `reset` / `step` act on ONE env (brax vmaps them). The physics,
initial-state distribution, reward and observations are the task's own, with dm_control parity.

State: `pipeline_state` is the task's EnvState (mjx.Data plus the task's per-episode info and PRNG
key), `obs` float32 (the state vector, or {"pixels/view_0": [H, W, 3] in [0, 1]} for brax's vision
networks; bench/brax_ppo.py trains both), `reward` and `done` float32 [],
`metrics` empty, `info` for the wrappers. A non-finite physics state sets `done` (the task keeps the
last finite state and counts it), so an auto-reset starts a fresh episode.
"""

from __future__ import annotations

import contextlib
import io

import jax
import jax.numpy as jnp
import numpy as np

import tasks  # first: its import of mujoco.mjx silences MJX's optional-backend message

with contextlib.redirect_stdout(io.StringIO()):
    from brax.envs.base import Env, State


def _device_put_replicated(x, devices):
    """JAX's documented drop-in for the removed jax.device_put_replicated: x stacked once per
    device, sharded over them along the new leading axis."""
    mesh = jax.sharding.Mesh(np.array(devices), ("devices",))
    sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("devices"))
    return jax.tree.map(lambda y: jax.device_put(jnp.stack([y] * len(devices)), sharding), x)


# brax 0.14.2's training code (PPO, SAC) still calls jax.device_put_replicated, which JAX 0.10 removed
# (google/brax#671, open): provided here, only where JAX lacks it, so brax's agents run on this JAX.
try:
    jax.device_put_replicated  # noqa: B018 - an AttributeError where JAX removed it
except AttributeError:
    jax.device_put_replicated = _device_put_replicated

PIXELS = "pixels/view_0"  # the observation key of pixel envs (brax's vision PPO reads "pixels/*")

# Longer than any brax run's episode: the task's own time limit never fires; brax's wrappers cut.
_NO_LIMIT = 2**30


class BraxEnv(Env):
    def __init__(self, task_name: str, obs_type: str = "state", action_repeat: int = 1, **overrides):
        """`overrides` replace fields of the task's TaskConfig (e.g. image_size, frame_dropout).

        action_repeat: control steps per `step`, rewards summed. Leave it 1 and let brax repeat
        actions, except with pixels: brax's trainers refuse action_repeat with vision (it would
        render every control step), so the env repeats and renders once per step.
        """
        if "episode_length" in overrides:
            raise ValueError("pass episode_length to brax's train / wrappers, not the env")
        self.task = tasks.make(
            task_name, obs_type=obs_type, action_repeat=action_repeat, episode_length=_NO_LIMIT, **overrides
        )
        self._pixels = obs_type == "pixels"

    def _obs(self, obs: jax.Array):
        # Pixels as brax's vision networks take them: a dict of views keyed "pixels/...", in [0, 1].
        return {PIXELS: obs.astype(jnp.float32) / 255.0} if self._pixels else obs

    def reset(self, rng: jax.Array) -> State:
        s = self.task.reset(rng)
        zero = jnp.float32(0.0)
        return State(pipeline_state=s, obs=self._obs(s.obs), reward=zero, done=zero, metrics={}, info={})

    def step(self, state: State, action: jax.Array) -> State:
        s = self.task.step(state.pipeline_state, action)
        return state.replace(pipeline_state=s, obs=self._obs(s.obs), reward=s.reward, done=s.done.astype(jnp.float32))

    @property
    def observation_size(self) -> int | dict[str, tuple[int, ...]]:
        shape = self.task.observation_shape
        return {PIXELS: shape} if self._pixels else shape[0]

    @property
    def action_size(self) -> int:
        return self.task.action_size

    @property
    def backend(self) -> str:
        return "mjx"

    @property
    def dt(self) -> float:
        """Seconds per control step (brax's wrappers and renderers read it)."""
        return self.task.control_dt
