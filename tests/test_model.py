"""World model, critic ensemble and actor on synthetic data and on real pixel episodes."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from elvis_mjx import replay_buffer
from elvis_mjx.agents.learner import make_learner
from elvis_mjx.model import actor_critic
from elvis_mjx.model.rssm import WorldModelConfig, features, init_world_model, initial_belief, observe, world_model_loss

TINY = WorldModelConfig(action_size=2, deter=32, stoch=4, classes=4, hidden=32, depth=4, num_bins=31)
TINY_AC = actor_critic.ActorCriticConfig(horizon=5, critics=3, hidden=32, layers=1, discount=0.99)


def random_batch(key, b=3, t=6, a=2):
    k1, k2, k3 = jax.random.split(key, 3)
    return replay_buffer.Step(
        obs=jax.random.randint(k1, (b, t, 64, 64, 3), 0, 255).astype(jnp.uint8),
        action=jax.random.uniform(k2, (b, t, a), minval=-1, maxval=1),
        reward=jax.random.normal(k3, (b, t)),
        cont=jnp.ones((b, t)),
        is_first=jnp.zeros((b, t), bool).at[:, 0].set(True).at[1, 3].set(True),
    )


def test_observe_shapes_and_episode_start_resets():
    model, params = init_world_model(TINY, jax.random.PRNGKey(0))
    batch = random_batch(jax.random.PRNGKey(1))
    tm = lambda x: jnp.swapaxes(x, 0, 1)
    emb = model.apply(params, tm(batch.obs), method=model.embed)
    posts, priors = observe(
        model,
        params,
        emb,
        tm(batch.action),
        tm(batch.is_first),
        initial_belief(TINY, (3,)),
        jax.random.PRNGKey(2),
    )
    assert posts.deter.shape == (6, 3, 32) and posts.stoch.shape == (6, 3, 4, 4)
    assert features(posts).shape == (6, 3, TINY.feat_size)
    # A reset at t=3 in sequence 1: the prior there is the one from the zero belief and zero action,
    # identical to the prior at t=0 of the same sequence (same observation-independent start).
    np.testing.assert_allclose(np.asarray(priors.deter[3, 1]), np.asarray(priors.deter[0, 1]), atol=1e-6)
    assert not np.allclose(np.asarray(priors.deter[3, 0]), np.asarray(priors.deter[0, 0]))


def test_losses_and_gradients_finite_and_update_runs():
    agent = make_learner(TINY, TINY_AC)
    state = agent.init(jax.random.PRNGKey(0))
    new_state, metrics, _ = jax.jit(agent.update)(state, random_batch(jax.random.PRNGKey(1)), jax.random.PRNGKey(2))
    for k, v in metrics.items():
        assert np.isfinite(float(v)), k
    assert int(new_state.updates) == 1 and int(new_state.skipped) == 0
    moved = jax.tree.map(lambda a, b: float(jnp.abs(a - b).max()), new_state.params, state.params)
    assert max(jax.tree.leaves(moved["wm"])) > 0 and max(jax.tree.leaves(moved["actor"])) > 0


def test_nan_batch_is_skipped_and_counted():
    agent = make_learner(TINY, TINY_AC)
    state = agent.init(jax.random.PRNGKey(0))
    batch = random_batch(jax.random.PRNGKey(1))
    batch = batch.replace(reward=batch.reward.at[0, 2].set(jnp.nan))
    new_state, metrics, _ = jax.jit(agent.update)(state, batch, jax.random.PRNGKey(2))
    assert int(new_state.skipped) == 1 and int(new_state.updates) == 0
    assert float(metrics["train/update_skipped"]) == 1.0
    same = jax.tree.map(lambda a, b: bool(jnp.array_equal(a, b)), new_state.params, state.params)
    assert all(jax.tree.leaves(same))


def test_free_bits_floor_has_zero_gradient():
    """With the floor above any KL the model can reach, the KL terms pass no gradient."""
    model, params = init_world_model(TINY, jax.random.PRNGKey(0))
    batch = random_batch(jax.random.PRNGKey(1))

    def kl_only(p, cfg):
        m = type(model)(cfg)
        _, (metrics, _) = world_model_loss(m, p, batch, jax.random.PRNGKey(3))
        return metrics

    import dataclasses

    high = dataclasses.replace(TINY, kl_free=1e6)

    def kl_loss(p, cfg):
        m = type(model)(cfg)
        loss, (metrics, _) = world_model_loss(m, p, batch, jax.random.PRNGKey(3))
        return loss - metrics["loss/image"] - metrics["loss/reward"] - metrics["loss/cont"]

    g_high = jax.grad(kl_loss)(params, high)
    assert max(float(jnp.abs(x).max()) for x in jax.tree.leaves(g_high)) == 0.0
    low = dataclasses.replace(TINY, kl_free=0.0)
    g_low = jax.grad(kl_loss)(params, low)
    assert max(float(jnp.abs(x).max()) for x in jax.tree.leaves(g_low)) > 0.0
    assert float(kl_only(params, TINY)["loss/kl_dyn"]) >= 0.0


def test_bfloat16_compute_keeps_float32_params():
    import dataclasses

    agent = make_learner(dataclasses.replace(TINY, dtype="bfloat16"), TINY_AC)
    state = agent.init(jax.random.PRNGKey(0))
    assert all(x.dtype == jnp.float32 for x in jax.tree.leaves(state.params))
    new_state, metrics, _ = jax.jit(agent.update)(state, random_batch(jax.random.PRNGKey(1)), jax.random.PRNGKey(2))
    assert np.isfinite(float(metrics["loss/world_model"]))


def test_bfloat16_world_model_loss_and_gradient_track_float32():
    """The same parameters and batch, float32 against bfloat16 compute (DreamerV3 trains in bf16):
    the losses agree to 1e-3 and the gradient points the same way (measured: cosine 0.971, norm
    ratio 0.957, losses to 1.5e-4 on this untrained model; 2-core CPU, 2026-12-18)."""
    import dataclasses

    m32, params = init_world_model(TINY, jax.random.PRNGKey(0))
    m16, _ = init_world_model(dataclasses.replace(TINY, dtype="bfloat16"), jax.random.PRNGKey(0))
    batch, key = random_batch(jax.random.PRNGKey(1)), jax.random.PRNGKey(2)

    def loss_and_grad(model):
        fn = jax.value_and_grad(lambda p: world_model_loss(model, p, batch, key), has_aux=True)
        (_, (metrics, _)), grads = jax.jit(fn)(params)
        return metrics, jnp.concatenate([g.ravel() for g in jax.tree.leaves(grads)])

    (m_a, g_a), (m_b, g_b) = loss_and_grad(m32), loss_and_grad(m16)
    for name in ("loss/world_model", "loss/image", "loss/kl_dyn", "loss/reward", "loss/cont"):
        np.testing.assert_allclose(float(m_b[name]), float(m_a[name]), rtol=1e-3, err_msg=name)
    cosine = float(g_a @ g_b / (jnp.linalg.norm(g_a) * jnp.linalg.norm(g_b)))
    ratio = float(jnp.linalg.norm(g_b) / jnp.linalg.norm(g_a))
    assert cosine > 0.95 and 0.9 < ratio < 1.1, (cosine, ratio)


@pytest.mark.usefixtures("optimized")  # 50 updates: they run longer than they compile
@pytest.mark.parametrize("cnn", ["strided", "dreamerv3"])
def test_world_model_learns_pixel_episodes(cnn):
    """A small world model (either image encoder and decoder, wm.cnn) on random-action pixel
    episodes of the toy task (a point and its target as two blobs; the reward is their closeness,
    so it varies): the reconstruction loss falls by at least half and the reward error beats
    predicting the mean reward. The world model knows no task; the MJX tasks' pixels are checked
    against MuJoCo's renderer in test_render."""
    import dataclasses

    import optax

    import tasks
    from elvis_mjx.model.networks import TwoHot
    from elvis_mjx.model.rssm import WorldModel
    from tasks.batched import BatchedEnv

    n_env, t_len = 4, 24
    task = tasks.make("toy_reach", episode_length=1000, image_size=32)  # 32x32: a quarter of the convolutions
    env = BatchedEnv(task, n_env)

    @jax.jit
    def collect(key):
        s = env.reset(key)

        def body(s, k):
            a = jax.random.uniform(k, (n_env, task.action_size), minval=-1, maxval=1)
            s2 = env.step(s, a)
            return s2, (s.obs, a, s2.obs, s2.reward)

        _, (obs, act, _, rew) = jax.lax.scan(body, s, jax.random.split(key, t_len))
        return obs, act, rew

    obs, act, rew = collect(jax.random.PRNGKey(0))  # [T, B, ...]: obs_t, then action a_t, reward r_{t+1}
    bm = lambda x: jnp.swapaxes(x, 0, 1)
    # Replay layout: at index t the obs, the action taken before it and the reward on arriving.
    prev_a = jnp.concatenate([jnp.zeros_like(act[:1]), act[:-1]], 0)
    prev_r = jnp.concatenate([jnp.zeros_like(rew[:1]), rew[:-1]], 0)
    batch = replay_buffer.Step(
        obs=bm(obs),
        action=bm(prev_a),
        reward=bm(prev_r),
        cont=jnp.ones((n_env, t_len)),
        is_first=jnp.zeros((n_env, t_len), bool).at[:, 0].set(True),
    )
    cfg = dataclasses.replace(
        TINY,
        action_size=task.action_size,
        image_size=task.observation_shape[0],
        deter=64,
        stoch=8,
        classes=8,
        hidden=64,
        depth=8,
        num_bins=63,
        cnn=cnn,
    )
    model, params = init_world_model(cfg, jax.random.PRNGKey(1))
    opt = optax.adam(3e-3)
    opt_state = opt.init(params)
    two_hot = TwoHot(cfg.num_bins, cfg.bin_limit)

    def loss_fn(p, key):
        loss, (metrics, _) = world_model_loss(model, p, batch, key)
        return loss, metrics

    # Top-level jitted steps, not one lax.scan: XLA:CPU runs convolutions ~3x slower in a loop body.
    @jax.jit
    def step(p, o, k):
        (_, m), g = jax.value_and_grad(loss_fn, has_aux=True)(p, k)
        u, o = opt.update(g, o, p)
        return optax.apply_updates(p, u), o, m["loss/image"]

    def train(p, o, key):
        losses = []
        for k in jax.random.split(key, 50):
            p, o, loss = step(p, o, k)
            losses.append(loss)
        return p, o, jnp.stack(losses)

    @jax.jit
    def reward_error(p):
        _, (_, posts) = world_model_loss(model, p, batch, jax.random.PRNGKey(9))
        pred = two_hot.mean(model.apply(p, features(posts), method=WorldModel.reward_logits))  # [T, B]
        return jnp.mean((pred - prev_r) ** 2)

    first = float(loss_fn(params, jax.random.PRNGKey(2))[1]["loss/image"])
    params, opt_state, losses = train(params, opt_state, jax.random.PRNGKey(3))
    last = float(jnp.mean(losses[-10:]))
    assert last <= 0.5 * first, (first, last)
    err = float(reward_error(params))
    baseline = float(jnp.var(prev_r))
    assert baseline > 0 and err < baseline, (err, baseline)
