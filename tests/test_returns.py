"""The shared UCB-gated λ-return against the paper's recursion written as a plain loop."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from elvis_mjx.returns import NormState, lambda_return, normalise, ucb_lambdas


def loop_return(r, v, lam, gamma):
    t_len = len(r)
    g = np.zeros(t_len)
    g[-1] = v[-1]
    for t in range(t_len - 2, -1, -1):
        g[t] = r[t] + gamma * ((1 - lam[t]) * v[t + 1] + lam[t] * g[t + 1])
    return g


def test_lambda_return_equals_loop():
    rng = np.random.default_rng(0)
    r, v, lam = rng.normal(size=(3, 7, 15))
    lam = 1 / (1 + np.exp(-lam))
    ours = np.asarray(lambda_return(jnp.asarray(r), jnp.asarray(v), jnp.asarray(lam), 0.97))
    ref = np.stack([loop_return(r[i], v[i], lam[i], 0.97) for i in range(7)])
    np.testing.assert_allclose(ours, ref, atol=1e-6, rtol=1e-6)


def test_lambda_zero_is_one_step_td_and_one_is_discounted_sum():
    rng = np.random.default_rng(1)
    r, v = rng.normal(size=(2, 10))
    g0 = np.asarray(lambda_return(r, v, np.zeros(10), 0.9))
    np.testing.assert_allclose(g0[:-1], r[:-1] + 0.9 * v[1:], atol=1e-6)
    g1 = np.asarray(lambda_return(r, v, np.ones(10), 0.9))
    expected = sum(0.9**k * r[k] for k in range(9)) + 0.9**9 * v[9]
    np.testing.assert_allclose(g1[0], expected, atol=1e-5)


def test_ucb_lambdas_bounds_monotone_and_linear_formula():
    rng = np.random.default_rng(2)
    values = jnp.asarray(rng.normal(size=(5, 64, 16)))
    lam, state = ucb_lambdas(values, 0.1, 0.1, 0.95, NormState.create(), "linear")
    lam = np.asarray(lam)
    assert lam.min() >= 0.1 - 1e-6 and lam.max() <= 0.95 + 1e-6
    mu, sd = values.mean(0), values.std(0, ddof=1)
    ucb = np.asarray(mu + 0.1 * sd)
    norm = np.clip(0.5 + (ucb - np.median(ucb)) / (np.percentile(ucb, 95) - np.percentile(ucb, 5)), 0, 1)
    np.testing.assert_allclose(norm, normalise(state, jnp.asarray(ucb), "linear", location=np.median(ucb)), atol=1e-6)
    expected = 0.95 - (0.95 - 0.1) * norm
    np.testing.assert_allclose(lam, expected, atol=1e-6)
    # the normaliser spans the 5th..95th percentile of this batch (first update copies it)
    np.testing.assert_allclose(float(state.low), np.percentile(ucb, 5), rtol=1e-5)
    np.testing.assert_allclose(float(state.high), np.percentile(ucb, 95), rtol=1e-5)
    order = np.argsort(ucb.ravel())
    assert np.all(np.diff(lam.ravel()[order]) <= 1e-7), "higher UCB must not give larger lambda"
    lam_s, _ = ucb_lambdas(values, 0.1, 0.1, 0.95, NormState.create(), "sigmoid")
    lam_s = np.asarray(lam_s)
    assert lam_s.min() >= 0.1 - 1e-6 and lam_s.max() <= 0.95 + 1e-6
    assert np.all(np.diff(lam_s.ravel()[order]) <= 1e-7)


def test_norm_is_an_ema_after_the_first_batch():
    state = NormState.create()
    _, state = ucb_lambdas(jnp.zeros((3, 100)) + jnp.arange(100.0), 0.0, 0.1, 0.9, state, rate=0.5)
    lo1 = float(state.low)
    _, state = ucb_lambdas(jnp.zeros((3, 100)) + 1000.0, 0.0, 0.1, 0.9, state, rate=0.5)
    np.testing.assert_allclose(float(state.low), 0.5 * lo1 + 0.5 * 1000.0, rtol=1e-5)


def test_bad_lambda_range_raises():
    with pytest.raises(ValueError):
        ucb_lambdas(jnp.zeros((2, 3)), 0.1, 0.9, 0.5, NormState.create())


def test_drifting_values_do_not_pin_lambda_at_its_minimum():
    """Values far above the running range (critics that learned since) still spread λ_t."""
    rng = np.random.default_rng(3)
    state = NormState(jnp.float32(0.0), jnp.float32(1.0), jnp.bool_(True))
    values = jnp.asarray(100.0 + rng.normal(size=(5, 64, 16)))  # 100 range-widths above the window
    lam, state = ucb_lambdas(values, 0.1, 0.1, 0.95, state, "linear", rate=0.01)
    lam = np.asarray(lam)
    assert float(state.high) < 3.0  # the EMA has barely moved
    assert 0.4 < lam.mean() < 0.65 and lam.min() < 0.2 and lam.max() > 0.85
