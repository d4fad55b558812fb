"""The learner's pieces against the reference code's formulas, written out in numpy: the REINFORCE
actor loss and its gradient, the action bound's gradient, the critics' two targets, warm replay
windows from stored beliefs and their write-back."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from elvis_mjx import replay_buffer
from elvis_mjx.model import actor_critic
from elvis_mjx.model.rssm import (
    Belief,
    WorldModel,
    WorldModelConfig,
    features,
    imagine_actions,
    init_world_model,
    initial_belief,
    stored_belief,
    world_model_loss,
)
from tests.test_tdmpc2 import _two_hot_ce

TINY = WorldModelConfig(action_size=2, deter=16, stoch=4, classes=4, hidden=16, depth=4, num_bins=31, bin_limit=10.0)
TINY_AC = actor_critic.ActorCriticConfig(horizon=4, critics=3, hidden=16, layers=1, discount=0.99)


def np_reinforce(mean, std, a, adv, w, eta):
    logp = (-0.5 * ((a - mean) / std) ** 2 - np.log(std) - 0.5 * np.log(2 * np.pi)).sum(-1)
    ent = (np.log(std) + 0.5 * np.log(2 * np.pi * np.e)).sum(-1)
    return np.mean(w * (-eta * ent - logp * adv))


def test_reinforce_loss_and_gradient_match_numpy():
    rng = np.random.default_rng(0)
    mean = rng.uniform(-0.8, 0.8, (4, 5, 2))
    std = rng.uniform(0.1, 1.0, (4, 5, 2))
    a = np.clip(mean + std * rng.normal(size=mean.shape), -1, 1)
    adv, w = rng.normal(size=(4, 5)), 0.99 ** np.arange(4)[:, None] * np.ones((4, 5))
    f = lambda m, s: actor_critic.reinforce_loss(m, s, jnp.asarray(a), jnp.asarray(adv), jnp.asarray(w), 0.3)
    np.testing.assert_allclose(
        float(f(jnp.asarray(mean), jnp.asarray(std))), np_reinforce(mean, std, a, adv, w, 0.3), rtol=1e-5
    )
    g_mean, g_std = jax.grad(f, (0, 1))(jnp.asarray(mean, jnp.float32), jnp.asarray(std, jnp.float32))
    # Analytic: d/dmean = -w A (a - mean) / std^2 / N; d/dstd = (-w η / std - w A ((a-mean)^2/std^3 - 1/std)) / N
    n = w.size
    np.testing.assert_allclose(
        np.asarray(g_mean), -(w * adv)[..., None] * (a - mean) / std**2 / n, rtol=1e-4, atol=1e-7
    )
    expect_std = (-(w[..., None] * 0.3) / std - (w * adv)[..., None] * ((a - mean) ** 2 / std**3 - 1 / std)) / n
    np.testing.assert_allclose(np.asarray(g_std), expect_std, rtol=1e-4, atol=1e-7)


@pytest.mark.parametrize("mu", [0.0, 0.6])
def test_reinforce_gradient_is_unbiased_at_a_constant_advantage(mu):
    """With A = 1 everywhere the score's expectation is E[∇ log π(x)] = 0: the per-sample gradients
    (numpy, from the same draws) average to zero within 4 standard errors, and JAX's gradient of
    the loss is their mean. Scoring the bounded action instead (the old code) gives +0.46 per
    sample for the std at mean 0, std 0.89, and +0.22 for the mean at mean 0.6: both fail here."""
    n, std0 = 200_000, 0.89
    mean, std = jnp.full((n, 1), mu), jnp.full((n, 1), std0)
    draw = actor_critic.sample_action(mean, std, jax.random.PRNGKey(0))  # the sampler imagination uses
    assert float(jnp.mean(jnp.abs(draw.raw) > 1)) > 0.2  # many samples land outside the bound
    np.testing.assert_allclose(np.asarray(draw.action), np.clip(np.asarray(draw.raw), -1, 1), atol=1e-6)
    ones = jnp.ones(n)
    g_mean, g_std = jax.grad(lambda m, s: actor_critic.reinforce_loss(m, s, draw.raw, ones, ones, 0.0), (0, 1))(
        mean, std
    )
    x = np.asarray(draw.raw, np.float64)[:, 0]
    per_mean = -(x - mu) / std0**2  # d/dmean of -log N(x; mean, std) per sample
    per_std = -((x - mu) ** 2 / std0**3 - 1 / std0)
    for jax_g, per in ((g_mean, per_mean), (g_std, per_std)):
        g, se = float(jnp.sum(jax_g)), per.std() / np.sqrt(n)  # the loss is a mean: its gradient sums to it
        assert abs(g) < 4 * se, f"REINFORCE gradient {g:+.4f} at a constant advantage (standard error {se:.4f})"
        np.testing.assert_allclose(g, per.mean(), rtol=1e-3, atol=1e-5)


def test_imagination_steps_on_bounded_actions_and_returns_the_raw_samples():
    nets = actor_critic.make_nets(TINY, dataclasses.replace(TINY_AC, horizon=3))
    _, wm_params = init_world_model(TINY, jax.random.PRNGKey(0))
    feat = jnp.zeros((1, TINY.feat_size))
    actor = nets.actor.init(jax.random.PRNGKey(1), feat)
    params = {"wm": wm_params, "actor": actor}
    start = initial_belief(TINY, (64,))
    feats, draws, _ = actor_critic.imagine_with_actor(nets, params, start, jax.random.PRNGKey(2))
    assert draws.raw.shape == (3, 64, 2) and float(jnp.mean(jnp.abs(draws.raw) > 1)) > 0.05
    # Replaying step 0 by hand: the world model took bound(x), whose values are clip(x).
    k_a, k_s = jax.random.split(jax.random.split(jax.random.PRNGKey(2), 3)[0])
    nb = nets.wm.apply(wm_params, start, jnp.clip(draws.raw[0], -1, 1), k_s, method=WorldModel.img_step)
    np.testing.assert_allclose(np.asarray(feats[1]), np.asarray(features(nb)), atol=1e-5)


def test_bound_keeps_a_gradient_where_a_clip_has_none():
    x = jnp.asarray([0.3, 1.5, -3.0])
    np.testing.assert_allclose(np.asarray(actor_critic.bound(x)), [0.3, 1.0, -1.0], atol=1e-7)
    g_bound = np.asarray(jax.grad(lambda v: jnp.sum(actor_critic.bound(v) * jnp.asarray([1.0, 2.0, 3.0])))(x))
    g_clip = np.asarray(jax.grad(lambda v: jnp.sum(jnp.clip(v, -1, 1) * jnp.asarray([1.0, 2.0, 3.0])))(x))
    np.testing.assert_allclose(g_bound, [1.0, 2.0 / 1.5, 3.0 / 3.0], rtol=1e-6)
    assert g_clip[1] == 0.0 and g_clip[2] == 0.0 and np.all(g_bound != 0.0)


def test_critic_loss_is_the_reference_sum_of_two_cross_entropies():
    nets = actor_critic.make_nets(TINY, TINY_AC)
    kc, ks, kf, kr, kp = jax.random.split(jax.random.PRNGKey(0), 5)
    feat = jnp.zeros((1, TINY.feat_size))
    critic, slow = nets.critics.init(kc, feat), nets.critics.init(ks, feat)
    feats = jax.random.normal(kf, (TINY_AC.horizon + 1, 6, TINY.feat_size))
    ret = 3.0 * jax.random.normal(kr, (TINY_AC.horizon, 6))
    weight = jnp.ones((TINY_AC.horizon + 1, 6)).at[3:, 2].set(0.0)
    loss, metrics = actor_critic.critic_loss(nets, critic, slow, feats, ret, weight, kp)
    logits = np.asarray(nets.critics.apply(critic, feats[:-1]))  # [E, H, N, bins]
    slow_v = np.asarray(actor_critic.critic_values(nets, slow, feats[:-1]))  # [E, H, N]
    pair = np.asarray(jax.random.permutation(kp, 3)[:2])
    target = np.minimum(slow_v[pair[0]], slow_v[pair[1]])
    ce = _two_hot_ce(logits, np.broadcast_to(np.asarray(ret), logits.shape[:-1]), 31, 10.0)
    ce += _two_hot_ce(logits, np.broadcast_to(target, logits.shape[:-1]), 31, 10.0)
    w = 0.99 ** np.arange(TINY_AC.horizon)[:, None] * np.asarray(weight[:-1])
    np.testing.assert_allclose(float(loss), np.mean(w * ce), rtol=2e-5)
    assert float(metrics["loss/critic_slowreg"]) > 0


def _batch(key, b=2, t=5):
    k1, k2, k3, k4 = jax.random.split(key, 4)
    return replay_buffer.Step(
        obs=jax.random.randint(k1, (b, t, 64, 64, 3), 0, 255).astype(jnp.uint8),
        action=jax.random.uniform(k2, (b, t, 2), minval=-1, maxval=1),
        reward=jnp.zeros((b, t)),
        cont=jnp.ones((b, t)),
        is_first=jnp.zeros((b, t), bool).at[1, 0].set(True),  # window 1 starts an episode
        belief_deter=jax.random.normal(k3, (b, t, TINY.deter)).astype(jnp.bfloat16),
        belief_stoch=jax.random.randint(k4, (b, t, TINY.stoch), 0, TINY.classes).astype(jnp.uint8),
    )


def test_a_window_starting_mid_episode_starts_from_the_stored_belief():
    model, params = init_world_model(TINY, jax.random.PRNGKey(0))
    batch = _batch(jax.random.PRNGKey(1))
    key = jax.random.PRNGKey(2)
    _, (_, posts) = world_model_loss(model, params, batch, key)
    cold = batch.replace(belief_deter=None, belief_stoch=None)
    _, (_, posts_cold) = world_model_loss(model, params, cold, key)
    # Window 0 (mid-episode): its first step is the posterior after the stored belief.
    stored = stored_belief(TINY, batch.belief_deter[:, 0], batch.belief_stoch[:, 0])
    emb = model.apply(params, batch.obs[:, 0], method=WorldModel.embed)
    k0 = jax.random.split(key, 5)[0]  # observe's key for step 0
    expect, _ = model.apply(params, stored, batch.action[:, 0], emb, k0, method=WorldModel.obs_step)
    np.testing.assert_allclose(np.asarray(posts.deter[0, 0]), np.asarray(expect.deter[0]), atol=1e-5)
    assert not np.allclose(np.asarray(posts.deter[0, 0]), np.asarray(posts_cold.deter[0, 0]), atol=1e-3)
    # Window 1 starts an episode: the stored belief is ignored, as a reset should.
    np.testing.assert_allclose(np.asarray(posts.deter[:, 1]), np.asarray(posts_cold.deter[:, 1]), atol=1e-6)
    z = initial_belief(TINY, (2,))
    assert z.deter.shape == stored.deter.shape


def test_write_latents_puts_each_posterior_before_the_next_row():
    rb = replay_buffer.create(4 * 10, 4, (64, 64, 3), 2, latent=(TINY.deter, TINY.stoch))
    for i in range(10):
        row = jax.tree.map(lambda v: jnp.zeros(v.shape[1:], v.dtype), rb.data).replace(reward=jnp.full((4,), float(i)))
        rb = replay_buffer.add(rb, row)
    # Three non-overlapping windows (rows a window shares with another get either's posterior).
    t, env = jnp.asarray([[0, 1, 2, 3, 4], [5, 6, 7, 8, 9], [3, 4, 5, 6, 7]]), jnp.asarray([1, 1, 2])
    st, se = replay_buffer.sample_index(rb, jax.random.PRNGKey(0), 3, 5)
    assert st.shape == (3, 5) and se.shape == (3,) and bool(jnp.all(jnp.diff(st, axis=1) % 10 == 1))
    deter = jnp.arange(3 * 5 * TINY.deter, dtype=jnp.float32).reshape(3, 5, TINY.deter) / 100
    stoch = (jnp.arange(3 * 5 * TINY.stoch).reshape(3, 5, TINY.stoch) % TINY.classes).astype(jnp.uint8)
    out = replay_buffer.write_latents(rb, t, env, deter, stoch)
    t, env = np.asarray(t), np.asarray(env)
    got_d = np.asarray(out.data.belief_deter, np.float32)
    got_s = np.asarray(out.data.belief_stoch)
    for i in range(3):
        for j in range(4):  # row t+1 holds the posterior after row t
            np.testing.assert_allclose(got_d[t[i, j + 1], env[i]], np.asarray(deter[i, j]), rtol=1e-2)
            np.testing.assert_array_equal(got_s[t[i, j + 1], env[i]], np.asarray(stoch[i, j]))
    # The rows no window wrote keep their zeros; each window's first row is never written.
    written = {(int(t[i, j]), int(env[i])) for i in range(3) for j in range(1, 5)}
    for r in range(10):
        for e in range(4):
            if (r, e) not in written:
                assert not got_d[r, e].any()
    assert dataclasses.is_dataclass(out)


class ScoreCase(NamedTuple):
    """A planner score's inputs: TINY's agent with perturbed parameters (critics that disagree, so
    the gate signal varies across states), one env's initial belief, 7 random 6-step sequences and a
    key; `score` is the planner's score of those sequences, `rollout` their imagined features."""

    nets: actor_critic.Nets
    params: dict
    norms: actor_critic.ACNorms
    belief: Belief
    acts: jax.Array
    key: jax.Array

    def score(self, key=None, **kw):
        from elvis_mjx.agents.policy import make_world_model_score

        fn = make_world_model_score(
            self.nets, self.params, self.norms, self.belief, self.key if key is None else key, **kw
        )
        return np.asarray(fn(self.acts))

    def rollout(self, mode: bool):
        start = jax.tree.map(lambda x: jnp.broadcast_to(x, self.acts.shape[:1] + x.shape), self.belief)
        acts = jnp.swapaxes(self.acts, 0, 1)
        return features(imagine_actions(self.nets.wm, self.params["wm"], start, acts, self.key, mode=mode))


def _score_case() -> ScoreCase:
    from elvis_mjx.agents.learner import make_learner

    agent = make_learner(TINY, TINY_AC)
    st = agent.init(jax.random.PRNGKey(0))
    params = jax.tree.map(lambda x: x + 0.3 * jax.random.normal(jax.random.PRNGKey(5), x.shape), st.params)
    belief = jax.tree.map(lambda x: x[0], initial_belief(TINY, (1,)))
    acts = jax.random.uniform(jax.random.PRNGKey(1), (7, 6, 2), minval=-1, maxval=1)
    return ScoreCase(agent.nets, params, st.norms, belief, acts, jax.random.PRNGKey(2))


def test_planner_uncertainty_bonus_adds_the_depth_weighted_gate_signal():
    """Training-time optimism (reference unc_beta, gamma_depth): score + b Σ_t 0.97^t norm_t."""
    case = _score_case()
    plain, bonus = case.score(), case.score(bonus=0.5, depth=0.9)
    vals = np.asarray(
        actor_critic.critic_values(case.nets, case.params["critic"], case.rollout(mode=True))
    )  # [E, H+1, N]
    mu, sd = vals.mean(0), vals.std(0)
    norm = (1 + sd / (np.abs(mu) + 1e-6) - 0.0) / (1.0 + 1e-6)  # spread gate, scales at offset 0 / value 1
    expect = 0.5 * np.sum(0.9 ** np.arange(6)[:, None] * norm[:6], 0)
    np.testing.assert_allclose(bonus - plain, expect, rtol=1e-4, atol=1e-5)
    assert np.ptp(expect) > 0


def test_planner_score_on_sampled_latents_is_the_return_of_that_sampled_rollout():
    """`sample_latents` (the reference's): a candidate's score is G_0 of the prior rollout with its
    latents drawn by the call's key, the same at every call with that key, not the mode's score."""
    case = _score_case()
    sampled = case.score(mode=False)
    want = np.asarray(
        actor_critic.imagined_return(case.nets, case.params, case.rollout(mode=False), case.norms.lam).ret[0]
    )
    np.testing.assert_allclose(sampled, want, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(case.score(mode=False), sampled)
    other = case.score(jax.random.PRNGKey(3), mode=False)
    assert np.abs(sampled - case.score()).max() > 1e-3 and np.abs(sampled - other).max() > 1e-3


def test_scan_unroll_changes_no_number():
    """--wm.unroll only changes the loop structure: the same update, the same metrics."""
    from elvis_mjx.agents.learner import make_learner

    outs = []
    for unroll in (1, 3):
        agent = make_learner(dataclasses.replace(TINY, unroll=unroll), TINY_AC)
        st = agent.init(jax.random.PRNGKey(0))
        st, metrics, _ = jax.jit(agent.update)(st, _batch(jax.random.PRNGKey(1)), jax.random.PRNGKey(2))
        outs.append((st, metrics))
    (s1, m1), (s3, m3) = outs
    for k in m1:
        np.testing.assert_allclose(float(m1[k]), float(m3[k]), rtol=1e-4, atol=1e-5, err_msg=k)
    for a, b in zip(jax.tree.leaves(s1.params), jax.tree.leaves(s3.params), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-6)


def test_checkpoints_prove_their_integrity(tmp_path, capsys):
    """Garbled bytes (same size) in the newest checkpoint: restore falls back to the previous one
    and says so; the bad one is moved aside and a new save at its step works; none verifying is a
    CheckpointError. A checkpoint whose manifest never got written counts as bad."""
    import pytest
    from flax import struct

    from elvis_mjx.io.checkpoint import MANIFEST, Checkpointer, CheckpointError

    @struct.dataclass
    class Carry:
        w: jax.Array
        replay: jax.Array

    ck = Checkpointer(tmp_path / "ck", keep=3)
    for step in (1, 2):
        ck.save(step, Carry(jnp.full((64,), float(step)), jnp.arange(8.0)))
    like = Carry(jnp.zeros((64,)), jnp.zeros((8,)))
    biggest = max(
        (p for p in (tmp_path / "ck" / "2").rglob("*") if p.is_file() and p.name != MANIFEST),
        key=lambda p: p.stat().st_size,
    )
    data = bytearray(biggest.read_bytes())
    data[len(data) // 2] ^= 0xFF
    biggest.write_bytes(bytes(data))
    step, carry = ck.restore(like)
    assert step == 1 and float(carry.w[0]) == 1.0
    assert "fails verification" in capsys.readouterr().err
    assert (tmp_path / "ck" / "2.unverified").exists() and not (tmp_path / "ck" / "2").exists()
    ck.save(2, Carry(jnp.full((64,), 5.0), jnp.arange(8.0)))  # the step is free again
    assert ck.restore(like)[0] == 2
    for step in (1, 2):
        (tmp_path / "ck" / str(step) / MANIFEST).unlink()
    with pytest.raises(CheckpointError, match="passes verification"):
        Checkpointer(tmp_path / "ck", keep=3).restore(like)


def np_laprop(grads, params, lr, clip, b1=0.9, b2=0.999, eps=1e-20, warmup=0):
    """DreamerV3's optimiser written as a loop: per-tensor AGC, RMS scaling, momentum, warm-up."""
    m = {k: np.zeros_like(v) for k, v in params.items()}
    v = {k: np.zeros_like(x) for k, x in params.items()}
    p = {k: x.copy() for k, x in params.items()}
    for t, g in enumerate(grads, 1):
        rate = lr * min(1.0, (t - 1) / warmup) if warmup else lr
        for k in p:
            upper = clip * max(1e-3, np.linalg.norm(p[k]))
            gk = g[k] / max(1.0, np.linalg.norm(g[k]) / upper)
            v[k] = b2 * v[k] + (1 - b2) * gk**2
            m[k] = b1 * m[k] + (1 - b1) * gk / (np.sqrt(v[k] / (1 - b2**t)) + eps)
            p[k] = p[k] - rate * m[k] / (1 - b1**t)
    return p


def test_laprop_with_agc_matches_a_numpy_loop():
    from elvis_mjx.model.optim import make_optimizer

    rng = np.random.default_rng(0)
    params = {"w": rng.normal(size=(3, 4)), "b": rng.normal(size=4) * 1e-4}  # b: AGC's floor of 1e-3
    grads = [{k: rng.normal(size=x.shape) * s for k, x in params.items()} for s in (5.0, 0.01, 1.0, 3.0)]
    opt = make_optimizer("laprop", lr=1e-2, eps=1e-20, clip=0.3, warmup=2)
    p = jax.tree.map(jnp.asarray, params)
    state = opt.init(p)
    for g in grads:
        upd, state = opt.update(jax.tree.map(jnp.asarray, g), state, p)
        p = optax.apply_updates(p, upd)
    expect = np_laprop(grads, params, 1e-2, 0.3, warmup=2)
    for k in params:
        np.testing.assert_allclose(np.asarray(p[k]), expect[k], rtol=1e-5, atol=1e-7)
    assert not np.allclose(expect["w"], params["w"])  # it moved


def np_dreamer_lambda_return(last, term, rew, boot, disc, lam):
    """danijar/dreamerv3 `agent.lambda_return`, written out in numpy (rows 0..T-2)."""
    rets = [boot[:, -1]]
    live = (1 - term)[:, 1:] * disc
    cont = (1 - last)[:, 1:] * lam
    interm = rew[:, 1:] + (1 - cont) * live * boot[:, 1:]
    for t in reversed(range(live.shape[1])):
        rets.append(interm[:, t] + live[:, t] * cont[:, t] * rets[-1])
    return np.stack(list(reversed(rets))[:-1], 1)


def test_replay_return_is_dreamerv3s_with_episode_ends_from_is_first():
    rng = np.random.default_rng(1)
    b, t = 3, 9
    reward, boot = rng.normal(size=(b, t)), rng.normal(size=(b, t))
    cont = np.ones((b, t))
    cont[1, 6] = 0.0  # a terminal row
    is_first = np.zeros((b, t), bool)
    is_first[0, 4] = is_first[2, 1] = is_first[2, 7] = True  # auto-reset: the row before is the last obs
    last = np.concatenate([is_first[:, 1:], np.zeros((b, 1), bool)], 1).astype(float)
    ret, weight = actor_critic.replay_return(
        jnp.asarray(reward), jnp.asarray(cont), jnp.asarray(is_first), jnp.asarray(boot), 0.997, 0.95
    )
    expect = np_dreamer_lambda_return(last, 1 - cont, reward, boot, 0.997, 0.95)
    np.testing.assert_allclose(np.asarray(ret), expect, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(np.asarray(weight), 1 - last[:, :-1])  # DreamerV3's weight = ~last
    # The row before an episode's last bootstraps from the last row alone: r + γ boot.
    np.testing.assert_allclose(float(ret[0, 2]), reward[0, 3] + 0.997 * boot[0, 3], rtol=1e-6)


def test_the_replayed_state_loss_trains_the_world_model_with_repval_grad():
    """With ac.repval_grad the world model's gradient is that of its own loss plus the critics'
    (the replayed-state term depends on it through the posteriors), written as one jax.grad of the
    sum; without it, its own loss's alone."""
    from elvis_mjx.agents.learner import compute_grads, critic_loss, make_learner

    ac = dataclasses.replace(TINY_AC, repval=0.3, critics=1)
    batch, key = _batch(jax.random.PRNGKey(1)), jax.random.PRNGKey(2)
    grads = {}
    for on in (False, True):
        agent = make_learner(TINY, dataclasses.replace(ac, repval_grad=on))
        state = agent.init(jax.random.PRNGKey(0))
        # Trained critics (their output layer starts at zero, and so would their input gradient).
        leaves, tree = jax.tree.flatten(state.params["critic"])
        noisy = [x + 0.1 * jax.random.normal(jax.random.PRNGKey(i), x.shape) for i, x in enumerate(leaves)]
        state = state.replace(params={**state.params, "critic": jax.tree.unflatten(tree, noisy)})
        grads[on] = compute_grads(agent.nets, state, batch, key, True)
    nets, params = agent.nets, state.params
    k_wm, k_ac, k_c = jax.random.split(key, 3)
    start = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), grads[True].posts)
    _, aux = actor_critic.actor_loss(nets, params["actor"], params, start, grads[True].norms, k_ac)

    def total(p, with_critic):
        loss, (_, posts) = world_model_loss(nets.wm, p, batch, k_wm)
        if not with_critic:
            return loss
        c, _ = critic_loss(nets, params["critic"], params["slow_critic"], aux, features(posts), batch, k_c)
        return loss + c

    for on in (False, True):
        want = jax.grad(total)(params["wm"], on)
        for a, b in zip(jax.tree.leaves(grads[on].grads["wm"]), jax.tree.leaves(want), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-6)
    diff = max(
        float(jnp.max(jnp.abs(a - b)))
        for a, b in zip(*(jax.tree.leaves(grads[o].grads["wm"]) for o in (0, 1)), strict=True)
    )
    assert diff > 1e-6, diff  # the critics' term moves the world model's gradient
    # The critics' own gradient does not depend on where the world model's goes.
    for a, b in zip(
        jax.tree.leaves(grads[False].grads["critic"]), jax.tree.leaves(grads[True].grads["critic"]), strict=True
    ):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-7)
