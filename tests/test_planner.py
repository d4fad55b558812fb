"""GMM-MPPI on analytic objectives (no world model)."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from elvis_mjx.model.planner import (
    Iterate,
    PlannerConfig,
    PlannerState,
    initial_means,
    mode_weights,
    next_state,
    plan,
    select_action,
    shift,
)

# The analytic objectives have no actor to propose candidates.
NO_ACTOR = dict(policy_samples_min=0, policy_samples_max=0)


def bowl(target):
    return lambda a: -jnp.sum((a - target) ** 2, axis=(-2, -1))


def bump(x):
    return jnp.exp(-((x - 0.6) ** 2) / 0.125) + jnp.exp(-((x + 0.6) ** 2) / 0.125)


def bimodal(a):
    """Two separated optima (a_t = +-0.6, score ~1) with a valley (score 0.11) at 0 between them."""
    return jnp.mean(bump(a[..., 0]), axis=-1)


def _run(score, cfg, key, steps=1, action_size=1):
    state = PlannerState.create(cfg, action_size)
    prior = jnp.zeros((cfg.horizon, action_size))
    res = None
    for k in jax.random.split(key, steps):
        res = plan(score, state, prior, k, cfg)
        state = next_state(res)
    return res


def test_quadratic_bowl_is_solved():
    target = jnp.array([[0.3, -0.5], [0.1, 0.2], [-0.4, 0.6], [0.0, 0.25]])
    cfg = PlannerConfig(horizon=4, modes=4, samples=256, iterations=30, min_std=1e-3, **NO_ACTOR)
    res = jax.jit(lambda k: _run(bowl(target), cfg, k, action_size=2))(jax.random.PRNGKey(0))
    err = np.abs(np.asarray(res.mean[res.best_mode]) - np.asarray(target)).max()
    assert err < 1e-2, err
    np.testing.assert_allclose(np.asarray(res.action), np.asarray(target[0]), atol=1e-2)


def test_bimodal_gmm_finds_an_optimum_where_unimodal_averages():
    def success_rate(modes):
        cfg = PlannerConfig(horizon=3, modes=modes, samples=64, iterations=6, temperature=0.5, **NO_ACTOR)
        run = jax.jit(jax.vmap(lambda k: plan(bimodal, PlannerState.create(cfg, 1), jnp.zeros((3, 1)), k, cfg).action))
        actions = run(jax.random.split(jax.random.PRNGKey(42), 100))
        return float(jnp.mean(bump(actions[:, 0]) >= 0.95))

    # The paper's planner size (M=10, K=64, L=6) on a 3-step horizon, 100 seeds.
    gmm = success_rate(10)
    small = success_rate(4)
    single = success_rate(1)
    print(f"bimodal success over 100 seeds: M=10 {gmm:.2f}, M=4 {small:.2f}, M=1 {single:.2f}")
    assert gmm >= 0.95
    assert single < gmm


def test_all_negative_scores_keep_the_best_sample_heaviest():
    scores = -jnp.array([[5.0, 1.0, 3.0], [2.0, 9.0, 4.0]])
    w = np.asarray(mode_weights(scores, 0.5, 1e-6))
    assert w[0].argmax() == 1 and w[1].argmax() == 0
    np.testing.assert_allclose(w.sum(1), 1.0, rtol=1e-6)
    # the unguarded formula would flip the ordering when G* < 0:
    naive = jax.nn.softmax(scores / (jnp.max(scores) + 1e-6) / 0.5, -1)
    assert np.asarray(naive)[0].argmax() != 1
    # and with negative scores the planner still descends a shifted bowl
    target = jnp.full((3, 1), 0.4)
    cfg = PlannerConfig(horizon=3, modes=2, samples=128, iterations=20, min_std=1e-3, **NO_ACTOR)
    res = _run(lambda a: bowl(target)(a) - 1.0, cfg, jax.random.PRNGKey(1))
    np.testing.assert_allclose(np.asarray(res.action), [0.4], atol=2e-2)


def test_warm_start_shifts_means_by_one_step():
    mean = jnp.arange(2 * 4 * 1, dtype=jnp.float32).reshape(2, 4, 1)
    out = np.asarray(shift(mean))
    np.testing.assert_array_equal(out[:, :-1], np.asarray(mean)[:, 1:])
    np.testing.assert_array_equal(out[:, -1], np.asarray(mean)[:, -1])
    cfg = PlannerConfig(horizon=4, modes=2, samples=16, iterations=2, **NO_ACTOR)
    res = plan(bimodal, PlannerState.create(cfg, 1), jnp.zeros((4, 1)), jax.random.PRNGKey(0), cfg)
    st = next_state(res)
    np.testing.assert_array_equal(np.asarray(st.mean[:, :-1]), np.asarray(res.mean[:, 1:]))
    assert bool(st.initialised)


def test_same_key_same_result_and_vmap_over_envs_matches_loop():
    cfg = PlannerConfig(horizon=5, modes=3, samples=16, iterations=3, policy_samples_min=2, policy_samples_max=6)
    targets = jnp.linspace(-0.5, 0.5, 4)[:, None, None] * jnp.ones((4, 5, 2))
    pol = jnp.zeros((3, 16, 5, 2))

    def one(target, key):
        return plan(bowl(target), PlannerState.create(cfg, 2), jnp.zeros((5, 2)), key, cfg, policy_samples=pol)

    keys = jax.random.split(jax.random.PRNGKey(3), 4)
    batched = jax.jit(jax.vmap(one))(targets, keys)
    again = jax.jit(jax.vmap(one))(targets, keys)
    np.testing.assert_array_equal(np.asarray(batched.action), np.asarray(again.action))
    for i in range(4):
        single = jax.jit(functools.partial(one))(targets[i], keys[i])
        np.testing.assert_allclose(np.asarray(single.action), np.asarray(batched.action[i]), atol=1e-5)
    assert batched.mean.shape == (4, 3, 5, 2) and batched.mode_scores.shape == (4, 3)
    assert batched.top_samples.shape == (4, 8, 5, 2)


def test_gumbel_selection_returns_an_elite_first_action():
    cfg = PlannerConfig(horizon=2, modes=2, samples=32, iterations=4, select="gumbel", elites=4, **NO_ACTOR)
    res = plan(bimodal, PlannerState.create(cfg, 1), jnp.zeros((2, 1)), jax.random.PRNGKey(5), cfg)
    assert float(bump(res.action[0])) > 0.5


def test_reference_weights_are_the_reference_codes_formula():
    """`weights="reference"`: within each mode, exp(τ (G - max G)) over its elites, normalised (the
    reference's DMPC._plan, τ a multiplier), against a numpy loop; -inf (a non-elite) weighs 0."""
    scores = np.array([[3.0, 1.0, -np.inf, 2.5], [-4.0, -6.0, -5.0, -np.inf]], np.float32)
    tau = 0.5
    want = np.zeros_like(scores)
    for m in range(2):
        finite = np.isfinite(scores[m])
        e = np.exp(tau * (scores[m][finite] - scores[m][finite].max()))
        want[m][finite] = e / e.sum()
    got = np.asarray(mode_weights(jnp.asarray(scores), tau, 1e-6, "reference"))
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)
    # The paper's weights differ on the same scores (relative to the global best 3.0).
    assert not np.allclose(np.asarray(mode_weights(jnp.asarray(scores), tau, 1e-6)), want)


def test_gumbel_selection_draws_among_every_modes_elites_with_the_reference_probabilities():
    """`select="gumbel"`: the executed first action is one elite's (the top `elites` of each mode's
    last scores), drawn with p ∝ exp(G - max G) over every mode's elites (the reference's
    gumbel_softmax_sample over E x G x K); 20,000 draws against those probabilities."""
    cfg = PlannerConfig(horizon=2, modes=2, samples=4, iterations=1, elites=2, select="gumbel", **NO_ACTOR)
    scores = jnp.array([[0.0, 1.0, -3.0, 0.5], [2.0, -1.0, 1.5, -2.0]])
    # Sample k of mode m has the first action 10 m + k, so the action names the pick.
    first = (10 * jnp.arange(2)[:, None] + jnp.arange(4)[None]).astype(jnp.float32)
    samples = jnp.zeros((2, 4, 2, 1)).at[:, :, 0, 0].set(first)
    it = Iterate(jnp.zeros((2, 2, 1)), jnp.full((2, 2, 1), 0.3), samples, scores)
    keys = jax.random.split(jax.random.PRNGKey(0), 20_000)
    # The clip to [-1, 1] would fold the names: scale them down, and read them back.
    small = it.replace(samples=samples / 100)
    draw = jax.jit(jax.vmap(lambda k: select_action(small, jnp.int32(0), k, k, cfg, 0.0)))
    picks = np.rint(np.asarray(draw(keys))[:, 0] * 100).astype(int)
    elites = {1: 1.0, 3: 0.5, 10: 2.0, 12: 1.5}  # the top 2 of each mode, named 10 m + k
    z = np.exp(np.array(list(elites.values())) - 2.0)
    want = z / z.sum()
    got = np.array([np.mean(picks == name) for name in elites])
    assert set(np.unique(picks)) <= set(elites), np.unique(picks)
    np.testing.assert_allclose(got, want, atol=0.012)


def test_shift_init_starts_from_zero_then_from_the_shifted_mean_with_its_last_step_zero():
    """`init="shift"` (the reference's): zeros at an episode's first plan, then the warm start with its
    last step 0, whatever the actor's prior; `blend` mixes the prior in by α_m."""
    cfg = PlannerConfig(horizon=3, modes=2, samples=4, init="shift", **NO_ACTOR)
    prior = jnp.full((3, 1), 0.7)
    key = jax.random.PRNGKey(0)
    fresh = PlannerState.create(cfg, 1)
    np.testing.assert_array_equal(np.asarray(initial_means(fresh, prior, key, cfg)), 0.0)
    warm = PlannerState(shift(jnp.arange(6.0).reshape(2, 3, 1) / 10), jnp.bool_(True))
    got = np.asarray(initial_means(warm, prior, key, cfg))[..., 0]
    np.testing.assert_allclose(got, [[0.1, 0.2, 0.0], [0.4, 0.5, 0.0]], atol=1e-7)
    blend = np.asarray(initial_means(warm, prior, key, PlannerConfig(horizon=3, modes=2, samples=4, **NO_ACTOR)))
    alphas = np.array([0.25, 0.75])[:, None]
    np.testing.assert_allclose(blend[..., 0], alphas * 0.7 + (1 - alphas) * np.asarray(warm.mean)[..., 0], atol=1e-6)


@pytest.mark.parametrize("field", ["select", "weights", "init"])
def test_unknown_planner_variant_is_a_clear_error(field):
    with pytest.raises(ValueError, match=f"{field} must be one of"):
        PlannerConfig(**{field: "nope"})


def test_policy_scores_once_per_call_equal_scoring_them_every_iteration(monkeypatch):
    """The actor's candidates are scored once per call (they do not change across iterations): the
    plan, every mode's mean and std agree with the plain per-iteration scoring, and the score's
    matmul work (counted with loop trip counts) shrinks by exactly the skipped sequences."""
    import functools

    from bench.flops import matmul_flops
    from elvis_mjx.model import planner

    cfg = PlannerConfig(
        horizon=6, modes=3, samples=16, iterations=4, elites=4, policy_samples_min=2, policy_samples_max=12
    )
    target = jnp.linspace(-0.5, 0.5, 6)[:, None]
    w = jnp.linspace(0.0, 0.1, 6)[:, None]
    pol = jax.random.uniform(jax.random.PRNGKey(3), (3, 16, 6, 1), minval=-1, maxval=1)

    def score(a):  # a [N, 6, 1]: the bowl plus a small linear term through one matmul per sequence
        return bowl(target)(a) + (a[..., 0] @ w)[:, 0]

    state = PlannerState.create(cfg, 1)
    prior = jnp.zeros((6, 1))

    def run():  # a new function each time: its traces are its own
        return plan(score, state, prior, jax.random.PRNGKey(0), cfg, policy_samples=pol)

    fast, fast_flops = run(), matmul_flops(lambda: run()).flops
    monkeypatch.setattr(planner, "make_iteration", functools.partial(planner.make_iteration, reuse_scores=False))
    slow, slow_flops = run(), matmul_flops(lambda: run()).flops
    for f in ("action", "mean", "std", "mode_scores", "top_scores"):
        np.testing.assert_allclose(np.asarray(getattr(fast, f)), np.asarray(getattr(slow, f)), atol=1e-6, err_msg=f)
    n_pol = 2 + 7 + 12  # round(linspace(2, 12, 3)) actor candidates in all
    per_seq = 2 * 6  # one [6] @ [6, 1] product per scored sequence
    assert slow_flops - fast_flops == per_seq * (4 - 1) * n_pol  # the candidates' scoring in iterations 2..4


def test_planner_with_toy_reachs_true_dynamics_as_score_reaches_the_target():
    """Closed loop on the real task: GMM-MPPI at the tiny preset's size, scoring with toy_reach's own
    dynamics and reward, nearly earns the most a 50-step episode gives (~96), far above the random
    policy (66.5). The learning test's agents plan or act on a learned model of the same task."""
    import dataclasses

    import tasks
    import tasks.toy_reach as toy
    from elvis_mjx.presets import make_config
    from tasks.batched import BatchedEnv

    pc = dataclasses.replace(make_config("tiny").planner, **NO_ACTOR)
    task = tasks.make("toy_reach", obs_type="state", episode_length=50)
    env, n = BatchedEnv(task, 20), 20

    def score_for(pos, target):
        def score(actions):  # [N, H, A] -> discounted true reward sums [N]
            def step(p, a):
                r = 0.0
                for _ in range(task.action_repeat):
                    p = jnp.clip(p + jnp.clip(a, -1, 1) * toy.SPEED * toy.DT, -1, 1)
                    r = r + 1 - jnp.linalg.norm(p - target, axis=-1) / (2 * jnp.sqrt(2.0))
                return p, r

            _, rs = jax.lax.scan(step, jnp.broadcast_to(pos, (actions.shape[0], 2)), jnp.swapaxes(actions, 0, 1))
            return jnp.sum(rs * 0.95 ** jnp.arange(rs.shape[0])[:, None], 0)

        return score

    @jax.jit
    def episode(key):
        states = jax.tree.map(lambda x: jnp.broadcast_to(x, (n, *x.shape)), PlannerState.create(pc, 2))

        def body(c, k):
            s, ps = c
            plan_one = lambda o, p, kk: plan(score_for(o[:2], o[4:6]), p, jnp.zeros((pc.horizon, 2)), kk, pc)
            res = jax.vmap(plan_one)(s.obs, ps, jax.random.split(k, n))
            return (env.step(s, res.action), jax.vmap(next_state)(res)), None

        (s, _), _ = jax.lax.scan(body, (env.reset(key), states), jax.random.split(key, 50))
        return s.metrics["episode_return"]

    returns = np.asarray(episode(jax.random.PRNGKey(0)))
    assert returns.mean() > 90.0, returns.mean()
