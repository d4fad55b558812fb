"""The TD-MPC2 baseline: frame stacking, its loss terms against a plain per-step reference, its
MPPI on analytic objectives, and an end-to-end tiny training run through train.py."""

from __future__ import annotations

import dataclasses
import json
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from elvis_mjx.agents import tdmpc2_learner as td  # noqa: E402
from tests.conftest import run_train  # noqa: E402

SMALL = td.TDMPC2Config(action_size=2, channels=4, hidden=32, num_q=3, num_bins=21, shift_pad=0, discount=0.99)


def test_frame_stacks_repeat_an_episodes_first_frame():
    # Frame t is the constant image t; an episode starts at t = 3.
    t_len, f = 6, 3
    obs = jnp.broadcast_to(jnp.arange(t_len, dtype=jnp.uint8)[None, :, None, None, None], (1, t_len, 2, 2, 3))
    first = jnp.zeros((1, t_len), bool).at[0, 3].set(True)
    stacks = np.asarray(td.stack_frames(obs, first, f))[0, :, 0, 0, ::3]  # [T - f + 1, f]: frame ids
    expected = [[0, 1, 2], [3, 3, 3], [3, 3, 4], [3, 4, 5]]
    np.testing.assert_array_equal(stacks, expected)


def _two_hot_ce(logits, x, num_bins, vmax):
    """Plain reference: symlog two-hot cross-entropy, bins linspace(-vmax, vmax)."""
    logits, x = np.asarray(logits, np.float64), np.asarray(x, np.float64)
    bins = np.linspace(-vmax, vmax, num_bins)
    y = np.clip(np.sign(x) * np.log1p(np.abs(x)), bins[0], bins[-1])
    lo = np.clip(np.searchsorted(bins, y, side="right") - 1, 0, num_bins - 2)
    w_hi = (y - bins[lo]) / (bins[lo + 1] - bins[lo])
    target = np.zeros(x.shape + (num_bins,))
    np.put_along_axis(target, lo[..., None], (1 - w_hi)[..., None], -1)
    np.put_along_axis(target, lo[..., None] + 1, w_hi[..., None], -1)
    logp = logits - logits.max(-1, keepdims=True)
    logp = logp - np.log(np.exp(logp).sum(-1, keepdims=True))
    return -(target * logp).sum(-1)


def _decode(logits, num_bins, vmax):
    p = np.exp(logits - logits.max(-1, keepdims=True))
    p /= p.sum(-1, keepdims=True)
    y = (p * np.linspace(-vmax, vmax, num_bins)).sum(-1)
    return np.sign(y) * np.expm1(np.abs(y))


def test_model_loss_matches_a_per_step_reference():
    cfg, h, b = SMALL, SMALL.horizon, 3
    agent = td.make_tdmpc2(cfg)
    state = agent.init(jax.random.PRNGKey(0))
    key = jax.random.PRNGKey(1)
    ks = jax.random.split(jax.random.PRNGKey(2), 4)
    window = td.Window(
        obs=jax.random.randint(ks[0], (h + 1, b, 64, 64, 3 * cfg.frames), 0, 256).astype(jnp.uint8),
        action=jax.random.uniform(ks[1], (h, b, cfg.action_size), minval=-1, maxval=1),
        reward=jax.random.uniform(ks[2], (h, b), minval=0, maxval=2),
        cont=jnp.ones((h, b)),
        valid=jnp.ones((h, b)).at[2, 0].set(0.0),  # one transition across an episode start
    )
    params = td.full_params(state.params)
    # Perturb the target heads so that target and online Q differ.
    target_q = jax.tree.map(lambda x: x + 0.05, state.params["target_q"])
    loss, (metrics, _) = td.model_loss(agent.model, params, target_q, window, key, cfg)

    # Reference: the same model functions, one time step and one head at a time, in numpy.
    m, ap = agent.model, lambda *a, method: np.asarray(agent.model.apply(params, *a, method=method))
    _, k_pi, k_q = jax.random.split(key, 3)
    heads = np.asarray(jax.random.choice(k_q, cfg.num_q, (2,), replace=False))
    tparams = {"params": {**params["params"], "qs": target_q}}
    z_obs = [ap(window.obs[t], method=td.Model.encode) for t in range(h + 1)]
    pi_next = np.asarray(m.apply(params, jnp.stack(z_obs[1:]), k_pi, method=td.Model.pi)[0])
    z = z_obs[0]
    cons = rew = val = 0.0
    for t in range(h):
        a, r, w = np.asarray(window.action[t]), np.asarray(window.reward[t]), np.asarray(window.valid[t])
        q_next = np.asarray(m.apply(tparams, z_obs[t + 1], pi_next[t], method=td.Model.q))
        v_next = np.min([_decode(q_next[i], cfg.num_bins, cfg.vmax) for i in heads], 0)
        target = r + cfg.discount * v_next
        r_logits = ap(z, a, method=td.Model.reward)
        q_logits = ap(z, a, method=td.Model.q)
        z_next = ap(z, a, method=td.Model.next)
        weight = cfg.rho**t * w
        cons += np.mean(weight * np.mean((z_next - z_obs[t + 1]) ** 2, -1))
        rew += np.mean(weight * _two_hot_ce(r_logits, r, cfg.num_bins, cfg.vmax))
        val += sum(np.mean(weight * _two_hot_ce(q_logits[i], target, cfg.num_bins, cfg.vmax)) for i in range(cfg.num_q))
        z = z_next
    cons, rew, val = cons / h, rew / h, val / (h * cfg.num_q)
    np.testing.assert_allclose(float(metrics["loss/consistency"]), cons, rtol=2e-4)
    np.testing.assert_allclose(float(metrics["loss/reward"]), rew, rtol=2e-4)
    np.testing.assert_allclose(float(metrics["loss/value"]), val, rtol=2e-4)
    total = cfg.consistency_coef * cons + cfg.reward_coef * rew + cfg.value_coef * val
    np.testing.assert_allclose(float(loss), total, rtol=2e-4)
    spread = np.mean(np.var(np.concatenate(z_obs[1:]), 0))
    np.testing.assert_allclose(float(metrics["train/latent_spread"]), spread, rtol=1e-3)


def _mppi(value_fn, cfg, key, steps=1, h=4, a_dim=2):
    """`steps` receding-horizon calls; the policy candidates are uniform random sequences."""
    mean, init = jnp.zeros((h, a_dim)), jnp.bool_(False)
    for k in jax.random.split(key, steps):
        k_pi, k = jax.random.split(k)
        pi = jax.random.uniform(k_pi, (cfg.num_pi_trajs, h, a_dim), minval=-1, maxval=1)
        action, mean, std = td.mppi(value_fn, pi, mean, init, k, cfg, explore=False)
        init = jnp.bool_(True)
    return action, mean, std


def test_mppi_solves_a_quadratic_bowl():
    target = jnp.array([[0.3, -0.5], [0.1, 0.2], [-0.4, 0.6], [0.0, 0.25]])
    cfg = td.TDMPC2Config(action_size=2, discount=0.99)  # published planner: 512 samples, 64 elites, 6 iterations
    action, mean, std = jax.jit(lambda k: _mppi(lambda a, _: -5.0 * jnp.sum((a - target) ** 2, (-2, -1)), cfg, k))(
        jax.random.PRNGKey(0)
    )
    # Values of order 1 (as TD-MPC2's returns are): its exp(0.5 (G - max G)) weights then average
    # many elites. The executed action is one elite's, so it is looser than the mean.
    np.testing.assert_allclose(np.asarray(mean), np.asarray(target), atol=0.03)
    np.testing.assert_allclose(np.asarray(action), np.asarray(target[0]), atol=0.1)
    assert float(std.max()) < 0.2  # the search has narrowed


def test_mppi_warm_start_and_policy_candidates():
    cfg = td.TDMPC2Config(action_size=1, num_samples=64, num_elites=8, num_pi_trajs=4, iterations=1, discount=0.99)
    # One policy candidate is the optimum (all +0.9) on an objective sampling cannot hit by chance.
    value = lambda a, _: -1000.0 * jnp.sum((a - 0.9) ** 2, (-2, -1))
    pi = jnp.concatenate([jnp.full((1, 3, 1), 0.9), jnp.full((3, 3, 1), -0.9)], 0)
    action, mean, _ = td.mppi(value, pi, jnp.zeros((3, 1)), jnp.bool_(False), jax.random.PRNGKey(0), cfg, False)
    assert abs(float(action[0]) - 0.9) < 1e-3
    # Warm start: the next call starts from the mean shifted by one step (last step zero).
    prev = jnp.array([[0.1], [0.2], [0.3]])
    narrow = dataclasses.replace(cfg, max_std=0.05, min_std=0.05)
    flat = lambda a, _: jnp.zeros(a.shape[0])
    _, mean, _ = td.mppi(flat, pi[:0], prev, jnp.bool_(True), jax.random.PRNGKey(1), narrow, False)
    np.testing.assert_allclose(np.asarray(mean[:, 0]), [0.2, 0.3, 0.0], atol=0.05)


def test_tdmpc2_trains_end_to_end_in_the_tiny_preset(cache_env, tmp_path):
    logdir = tmp_path / "td"
    # TD-MPC2's conv stack takes the task's own 64x64 frames.
    # Two chunks: the seed phase, then the seed pretraining and updates, the final eval and checkpoint.
    args = [f"--logdir={logdir}", "--steps=200", "--agent=tdmpc2", "--video=false", "--env.image-size=0"]
    assert run_train(args) == 0
    rows = [json.loads(line) for line in (logdir / "metrics.jsonl").read_text().splitlines()]
    trained = [r for r in rows if r.get("train/update_phases", 0) > 0]
    assert trained, "no update ran"
    for k in ("loss/consistency", "loss/reward", "loss/value", "loss/actor"):
        assert all(np.isfinite(r[k]) for r in trained), k
    assert all(r["train/nonfinite_wm"] == 0 and r["train/nonfinite_actor"] == 0 for r in trained)
    assert rows[-1]["step"] == 200 and np.isfinite(rows[-1]["eval/return_mean"])
    ro = np.load(sorted((logdir / "rollouts").glob("*.npz"))[-1])
    assert ro["mean"].shape[1:] == (1, 3, 2)  # one mode, horizon 3, the toy task's two actions
    assert "recon" not in ro and "imagined" not in ro  # no decoder: it reports no images
    assert (logdir / "checkpoints").exists()


@pytest.mark.parametrize("bad", [dict(num_elites=0), dict(num_pi_trajs=512), dict(num_q=1)])
def test_bad_tdmpc2_config_is_rejected(bad):
    with pytest.raises(ValueError):
        td.TDMPC2Config(**bad)


def test_dynamics_simnorm_takes_unit_scale_logits_at_init_on_cartpole_frames():
    """TD-MPC2's NormedLinear: a LayerNorm before the dynamics' SimNorm, so that at init each
    group's logits have unit scale and its softmax is far from uniform. Within a group, log SimNorm
    = logits - logsumexp, so the std of the group-centred log-probabilities is the logits' own:
    about 1 with the LayerNorm (0.63 on these frames without it). Different states give different
    latents. The frames are MuJoCo's own renders of 16 dm_control cartpole_swingup episodes after
    10 random steps each (our renderer matches MuJoCo's: test_render)."""
    import mujoco
    from dm_control import suite

    rng = np.random.default_rng(0)
    env = suite.load("cartpole", "swingup")
    renderer = mujoco.Renderer(env.physics.model.ptr, 64, 64)
    frames = []
    for _ in range(16):
        env.reset()
        for _ in range(10):
            env.step(rng.uniform(-1, 1, (1,)))
        renderer.update_scene(env.physics.data.ptr, camera=0)
        frames.append(renderer.render().copy())
    renderer.close()
    cfg = dataclasses.replace(SMALL, action_size=1)
    agent = td.make_tdmpc2(cfg)
    params = td.full_params(agent.init(jax.random.PRNGKey(0)).params)
    stacked = jnp.tile(jnp.asarray(np.stack(frames)), (1, 1, 1, cfg.frames))
    z = agent.model.apply(params, stacked, method=td.Model.encode)
    a = jax.random.uniform(jax.random.PRNGKey(2), (16, 1), minval=-1, maxval=1)
    nz = agent.model.apply(params, z, a, method=td.Model.next)
    spread = float(jnp.mean(jnp.var(nz, 0)))
    assert spread > 1e-4, spread
    log_p = jnp.log(nz.reshape(16, -1, cfg.simnorm_dim))
    scale = float(jnp.mean(jnp.std(log_p - log_p.mean(-1, keepdims=True), (-2, -1))))
    assert 0.85 < scale < 1.1, scale
