"""The tasks as brax environments: the same physics and rewards as the task itself, brax's training
wrappers cutting episodes as truncations, and brax's PPO training on one for a few iterations."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tasks
from tasks.brax_env import BraxEnv

TASK = "cartpole_balance"


@pytest.fixture(scope="module")
def toy():
    """The pure-JAX toy task: brax's wrappers and trainers meet the same BraxEnv, compiled in seconds."""
    return BraxEnv("toy_reach", obs_type="state")


def test_steps_are_the_tasks_own(toy):
    """reset / step give the task's observations and rewards for the same key and actions. BraxEnv
    only wraps the task's own reset and step, so the toy task shows it for every task; an MJX task's
    sizes and backend are read without compiling its physics."""
    env = toy
    task = tasks.make("toy_reach", obs_type="state", action_repeat=1)
    key = jax.random.PRNGKey(3)
    actions = jax.random.uniform(jax.random.PRNGKey(4), (20, env.action_size), minval=-1, maxval=1)
    b, t = jax.jit(env.reset)(key), jax.jit(task.reset)(key)
    step_b, step_t = jax.jit(env.step), jax.jit(task.step)
    np.testing.assert_allclose(b.obs, t.obs)
    rewards = []
    for a in actions:
        b, t = step_b(b, a), step_t(t, a)
        np.testing.assert_allclose(b.obs, t.obs, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(b.reward, t.reward, rtol=1e-6)
        assert float(b.done) == 0.0  # no time limit of its own: brax's wrappers cut episodes
        rewards.append(float(b.reward))
    assert np.ptp(rewards) > 0  # the comparison saw rewards that change
    mjx_env = BraxEnv(TASK, obs_type="state")
    assert mjx_env.observation_size == 5 and mjx_env.action_size == 1 and mjx_env.backend == "mjx"
    with pytest.raises(ValueError, match="pass episode_length to brax"):
        BraxEnv(TASK, episode_length=100)


def test_brax_wrappers_truncate_and_reset(toy):
    """envs.training.wrap: the episode ends by truncation (bootstrapped in PPO), then auto-resets."""
    from brax.envs import training

    # brax counts episode_length in control steps: 10 of them are 5 agent steps at action repeat 2.
    env = toy
    wrapped = training.wrap(env, episode_length=10, action_repeat=2)
    s = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), 3))
    step = jax.jit(wrapped.step)
    for i in range(5):
        s = step(s, jnp.full((3, env.action_size), 0.5))
        assert np.all(np.asarray(s.done) == (i == 4)), i
    np.testing.assert_array_equal(s.info["truncation"], 1.0)  # a cut, not a terminal: PPO bootstraps
    np.testing.assert_allclose(s.obs, s.info["first_obs"])  # the auto-reset put back the start state
    s = step(s, jnp.zeros((3, env.action_size)))
    np.testing.assert_array_equal(s.done, 0.0)
    np.testing.assert_array_equal(s.info["steps"], 2)  # the next episode's first agent step


def test_brax_ppo_trains_a_few_iterations(toy):
    from brax.training.agents.ppo import train as ppo

    env, progress = toy, []
    make_policy, params, _ = ppo.train(
        environment=env,
        num_timesteps=400,
        episode_length=50,
        num_envs=8,
        num_eval_envs=4,
        batch_size=8,
        num_minibatches=2,
        unroll_length=5,
        num_updates_per_batch=1,
        num_evals=2,
        entropy_cost=1e-2,
        seed=0,
        progress_fn=lambda step, metrics: progress.append((step, metrics)),
    )
    assert [s for s, _ in progress] == [0, 400]
    last = progress[-1][1]
    for k in ("eval/episode_reward", "training/policy_loss", "training/v_loss"):
        assert np.isfinite(float(last[k])), k
    assert 0.0 < float(last["eval/episode_reward"]) <= 50.0  # rewards in [0, 1], 50 steps
    policy = make_policy(params, deterministic=True)
    action, _ = jax.jit(policy)(env.reset(jax.random.PRNGKey(1)).obs, jax.random.PRNGKey(2))
    assert action.shape == (env.action_size,) and np.all(np.abs(np.asarray(action)) <= 1.0)
