"""Shape checks fail at trace time (jax.eval_shape: nothing compiles or runs) with a message that
names the array and the shape it should have."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import pytest

from elvis_mjx.agents.learner import make_learner
from elvis_mjx.model import planner
from elvis_mjx.model.returns import lambda_return
from elvis_mjx.shapes import expect
from tests.test_model import TINY, TINY_AC, random_batch


def test_expect_binds_named_sizes_and_holds_later_checks_to_them():
    dims = expect("x", jnp.zeros((4, 7, 3)), ("B", "T", 3))
    assert dims == {"B": 4, "T": 7}
    expect("y", jnp.zeros((4, 7)), ("B", "T"), dims)
    expect("z", jnp.zeros((4, 9)), ("B", None), dims)
    with pytest.raises(ValueError, match=r"^y has shape \(4, 8\); expected \(4, 7\)$"):
        expect("y", jnp.zeros((4, 8)), ("B", "T"), dims)
    with pytest.raises(ValueError, match=r"^x has shape \(4, 7\); expected \(B, T, 3\)$"):
        expect("x", jnp.zeros((4, 7)), ("B", "T", 3))


def test_a_wrong_batch_fails_the_update_at_trace_time():
    learner = make_learner(TINY, TINY_AC)
    state = jax.eval_shape(learner.init, jax.random.PRNGKey(0))
    good = random_batch(jax.random.PRNGKey(1))  # [3, 6] of 64 x 64 frames, 2 actions
    jax.eval_shape(learner.update, state, good, jax.random.PRNGKey(2))
    small = good.replace(obs=good.obs[:, :, :32, :32])
    with pytest.raises(ValueError, match=r"batch.obs has shape \(3, 6, 32, 32, 3\); expected \(B, T, 64, 64, 3\)"):
        jax.eval_shape(learner.update, state, small, jax.random.PRNGKey(2))
    short = good.replace(reward=good.reward[:, :5])
    with pytest.raises(ValueError, match=r"batch.reward has shape \(3, 5\); expected \(3, 6\)"):
        jax.eval_shape(learner.update, state, short, jax.random.PRNGKey(2))


def test_planner_and_lambda_return_check_their_inputs():
    cfg = planner.PlannerConfig(
        modes=2, samples=8, horizon=4, iterations=1, elites=2, policy_samples_min=0, policy_samples_max=0
    )
    state = planner.PlannerState.create(cfg, 3)
    score = lambda acts: -jnp.sum(acts**2, (1, 2))
    jax.eval_shape(lambda k: planner.plan(score, state, jnp.zeros((4, 3)), k, cfg), jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match=r"prior_actions has shape \(5, 3\); expected \(4, 3\)"):
        jax.eval_shape(lambda k: planner.plan(score, state, jnp.zeros((5, 3)), k, cfg), jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match=r"values has shape \(2, 6\); expected \(2, 5\)"):
        lambda_return(jnp.zeros((2, 5)), jnp.zeros((2, 6)), 0.95, 0.99)
