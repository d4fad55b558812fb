"""The shared UCB-gated λ-return against the paper's recursion written as a plain loop."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from elvis_mjx.model.returns import (
    LambdaScales,
    RunningScale,
    lambda_map,
    lambda_return,
    ucb_lambdas,
    update_lambda_scales,
    update_scale,
)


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


class RefRunningScale:
    """The reference's RunningScale (elvis/common/scale.py) in numpy, with its own percentile code."""

    def __init__(self, tau):
        self.tau, self.offset, self.value = tau, 0.0, 1.0

    @staticmethod
    def percentile(x, q):
        x = np.sort(np.asarray(x, np.float64).ravel())
        pos = q * (len(x) - 1) / 100
        lo = int(np.floor(pos))
        hi = min(lo + 1, len(x) - 1)
        w = pos - lo
        return x[lo] * (1 - w) + x[hi] * w

    def update(self, x):
        p5, p95 = self.percentile(x, 5), self.percentile(x, 95)
        self.offset += self.tau * (p5 - self.offset)
        self.value += self.tau * (max(p95 - p5, 1.0) - self.value)


def ref_lambdas(values_ens, scale, use_ucb, sigma=0.1, lam_base=0.95, lam_min=0.1):
    """DMPC._estimate_value_dream_with_unc_lam's λ_t, in numpy."""
    mu, std = values_ens.mean(0), values_ens.std(0)  # population std (unbiased=False)
    x = sigma * std + mu if use_ucb else 1 + std / (np.abs(mu) + 1e-6)
    norm = (x - scale.offset) / (scale.value + 1e-6)
    alpha = 1 / (1 + np.exp(-(norm - 0.5) * 10.0))
    return np.maximum(lam_base * (1 - alpha), lam_min)


@pytest.mark.parametrize("use_ucb", [True, False])
def test_lambdas_match_the_reference_formula_over_updates(use_ucb):
    """Scales updated from batch after batch of values, λ_t on another set, against the numpy
    reference: includes flat critics (30 ± 0.01), spread critics and values far off the scale."""
    rng = np.random.default_rng(2)
    ref_ucb, ref_spread = RefRunningScale(0.05), RefRunningScale(0.05)
    scales = LambdaScales.create().replace(ucb_on=jnp.bool_(use_ucb))
    for i in range(40):
        real = 30.0 + rng.normal(size=(5, 128)) * (0.01 if i % 2 else 3.0)
        mu, std = real.mean(0), real.std(0)
        ref_ucb.update(0.1 * std + mu)
        ref_spread.update(1 + std / (np.abs(mu) + 1e-6))
        scales = update_lambda_scales(scales, jnp.asarray(real, jnp.float32), 0.1, 0.05)
    ref = ref_ucb if use_ucb else ref_spread
    ours = scales.ucb if use_ucb else scales.spread
    np.testing.assert_allclose([float(ours.offset), float(ours.value)], [ref.offset, ref.value], rtol=1e-4)
    table = np.concatenate(
        [30.0 + 0.01 * rng.normal(size=(5, 64)), 30.0 + 5.0 * rng.normal(size=(5, 64)), rng.normal(size=(5, 64))], 1
    )
    lam = np.asarray(ucb_lambdas(jnp.asarray(table, jnp.float32), 0.1, 0.1, 0.95, scales, "sigmoid")[0])
    np.testing.assert_allclose(lam, ref_lambdas(table, ref, use_ucb), atol=2e-4)
    assert lam.min() >= 0.1 - 1e-6 and lam.max() <= 0.95 + 1e-6


def test_flat_critics_keep_lambda_near_its_maximum():
    """Critics of 30 ± 0.01 (early training): once the running scale has followed them, every λ_t is
    near λ_max (the reference gives ~0.94), under either gate; the old batch-centred map put a third
    of these states below 0.3."""
    rng = np.random.default_rng(4)
    flat = lambda: jnp.asarray(30.0 + 0.01 * rng.normal(size=(5, 256)), jnp.float32)
    scales = LambdaScales.create()
    for _ in range(1000):
        scales = update_lambda_scales(scales, flat(), 0.1, 0.01)
    for on in (False, True):
        lam = np.asarray(ucb_lambdas(flat(), 0.1, 0.1, 0.95, scales.replace(ucb_on=jnp.bool_(on)), "sigmoid")[0])
        assert lam.min() > 0.92 and abs(lam.mean() - 0.94) < 0.01, (on, lam.min(), lam.mean())


def test_lambda_falls_with_ucb_and_linear_is_the_papers_map():
    scales = LambdaScales(RunningScale(jnp.float32(0.0), jnp.float32(10.0)), RunningScale.create(), jnp.bool_(True))
    mu = jnp.linspace(-5.0, 15.0, 41)
    values = jnp.stack([mu - 1.0, mu, mu + 1.0])  # σ = sqrt(2/3) everywhere
    ucb = np.asarray(mu + 0.1 * np.sqrt(2 / 3))
    for schedule in ("sigmoid", "linear"):
        lam = np.asarray(ucb_lambdas(values, 0.1, 0.1, 0.95, scales, schedule)[0])
        assert np.all(np.diff(lam) <= 1e-7), schedule
        assert lam.min() >= 0.1 - 1e-6 and lam.max() <= 0.95 + 1e-6
    norm = np.clip(ucb / 10.0, 0, 1)
    np.testing.assert_allclose(lam, 0.95 - 0.85 * norm, atol=1e-5)
    np.testing.assert_allclose(np.asarray(lambda_map(jnp.float32(0.5), 0.1, 0.95)), 0.475, atol=1e-6)


def test_running_scale_starts_at_offset_0_value_1_and_floors_the_width_at_1():
    s = update_scale(RunningScale.create(), jnp.full((100,), 7.0), 0.5)  # zero width: value target 1
    np.testing.assert_allclose([float(s.offset), float(s.value)], [3.5, 1.0], atol=1e-6)
    s = update_scale(s, jnp.arange(101.0), 0.5)  # P5 = 5, P95 = 95
    np.testing.assert_allclose([float(s.offset), float(s.value)], [4.25, 45.5], atol=1e-5)


def test_a_bad_lambda_range_is_refused_by_the_config():
    """Checked where it is read as numbers (a sweep traces ucb_lambdas at arrays)."""
    from elvis_mjx.config.sections import ActorCriticConfig

    with pytest.raises(ValueError, match="need 0 <= lambda_min <= lambda_max <= 1, got 0.9, 0.5"):
        ActorCriticConfig(lambda_min=0.9, lambda_max=0.5)
    ActorCriticConfig(lambda_min=0.5, lambda_max=0.5)  # equal bounds: a fixed λ
