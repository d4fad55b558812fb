"""How fast the world model learns toy_reach's dynamics from random data, as the planner sees it.

    python bench/toy_model_probe.py --updates 1500 [--blob 0.15] [config.path=value ...]

Collects 16 envs x 250 steps of uniform random actions on toy_reach (32x32 pixels), trains the
world model alone on windows of it (agent.pretrain, the seed-pretraining update) and every 250
updates scores 9 action sequences (8 constant directions and standing still, over the planner's
horizon) from 20 fresh states with the planner's own score (the shared lambda-return of the
model's imagination) beside the true discounted reward sum. Prints the Spearman correlation
between the two, how often both pick the same best sequence, and the spread of the model's
scores over the 9 sequences against the true spread: a spread near 0 means the imagination
ignores the actions, and a planner on it acts on noise.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from scipy.stats import spearmanr  # noqa: E402

import tasks.toy_reach as toy  # noqa: E402
from elvis_mjx import agents, replay_buffer  # noqa: E402
from elvis_mjx.agents.policy import make_world_model_score  # noqa: E402
from elvis_mjx.model.rssm import WorldModel, initial_belief  # noqa: E402
from elvis_mjx.presets import make_config  # noqa: E402
from elvis_mjx.training.loop import make_task  # noqa: E402
from tasks.batched import BatchedEnv  # noqa: E402


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--updates", type=int, default=1500)
    p.add_argument(
        "--blob", type=float, default=None, help="the blobs' radius (tasks/toy_reach.py BLOB) for this probe"
    )
    p.add_argument("changes", nargs="*", help="config settings path=value (tiny preset, toy_reach, 32x32)")
    a = p.parse_args()
    if a.blob is not None:
        toy.BLOB = a.blob
    changes = {"task": "toy_reach", "env.image_size": 32, "train.warm_windows": False}
    for kv in a.changes:
        k, v = kv.split("=")
        changes[k] = type(make_config("tiny").get(k))(v)
    cfg = make_config("tiny", changes)
    task = make_task(cfg)
    agent = agents.make(cfg, task)
    nets = agent.parts.nets
    n_env, length = 16, 250
    env = BatchedEnv(task, n_env)

    @jax.jit
    def collect(key):
        def body(c, k):
            s, prev = c
            row = replay_buffer.Step(s.obs, jnp.where(s.first[:, None], 0.0, prev), s.reward, s.discount, s.first)
            act = jax.random.uniform(k, (n_env, task.action_size), minval=-1, maxval=1)
            return (env.step(s, act), act), row

        init = (env.reset(key), jnp.zeros((n_env, task.action_size)))
        return jax.lax.scan(body, init, jax.random.split(key, length))[1]  # Step [T, B]

    data = collect(jax.random.PRNGKey(0))
    bs, seq = cfg.train.batch_size, cfg.train.seq_len

    @jax.jit
    def update(state, key):
        k1, k2, k3 = jax.random.split(key, 3)
        t0 = jax.random.randint(k1, (bs,), 0, length - seq)
        e = jax.random.randint(k2, (bs,), 0, n_env)
        batch = jax.tree.map(lambda x: x[t0[:, None] + jnp.arange(seq)[None], e[:, None]], data)
        state, metrics, _ = agent.pretrain(state, batch, k3)
        return state, metrics

    ang = jnp.linspace(0, 2 * jnp.pi, 9)[:-1]
    dirs = jnp.concatenate([jnp.stack([jnp.cos(ang), jnp.sin(ang)], -1), jnp.zeros((1, 2))])
    horizon = cfg.planner.horizon
    seqs = jnp.broadcast_to(dirs[:, None], (9, horizon, 2))
    gamma = agent.parts.ac_cfg.discount
    probe_env = BatchedEnv(task, 20)

    def true_score(pos, target):
        def step(q, act):
            r = 0.0
            for _ in range(task.action_repeat):
                q = jnp.clip(q + act * toy.SPEED * toy.DT, -1, 1)
                r = r + 1 - jnp.linalg.norm(q - target, axis=-1) / (2 * jnp.sqrt(2.0))
            return q, r

        _, rs = jax.lax.scan(step, jnp.broadcast_to(pos, (9, 2)), jnp.swapaxes(seqs, 0, 1))
        return jnp.sum(rs * gamma ** jnp.arange(horizon)[:, None], 0)

    @jax.jit
    def probe(params, norms, key):
        s = probe_env.reset(key)
        b = initial_belief(nets.wm_cfg, (20,))
        prev = jnp.zeros((20, 2))
        for t in range(6):  # a few random steps, so that the belief has settled
            emb = nets.wm.apply(params["wm"], s.obs, method=WorldModel.embed)
            b, _ = nets.wm.apply(params["wm"], b, prev, emb, key, method=WorldModel.obs_step)
            if t < 5:
                prev = jax.random.uniform(jax.random.fold_in(key, t), (20, 2), minval=-1, maxval=1)
                s = probe_env.step(s, prev)
        model = jax.vmap(lambda bi: make_world_model_score(nets, params, norms, bi, key)(seqs))(b)
        return model, jax.vmap(true_score)(s.data.qpos, s.info["target"])

    state = agent.init(jax.random.PRNGKey(1))
    t0 = time.time()
    print(f"toy_reach BLOB {toy.BLOB}, {cfg.train.batch_size} x {cfg.train.seq_len} windows, wm lr {cfg.wm.lr}")
    for i in range(a.updates):
        state, m = update(state, jax.random.PRNGKey(100 + i))
        if (i + 1) % 250 == 0:
            model, true = (np.asarray(x) for x in probe(state.params, state.norms, jax.random.PRNGKey(7)))
            rho = np.nanmean([spearmanr(x, y)[0] for x, y in zip(model, true, strict=True)])
            top = np.mean(model.argmax(1) == true.argmax(1))
            print(
                f"{i + 1:5d} updates ({time.time() - t0:4.0f} s): spearman {rho:+.2f}, same best {top:.2f}, "
                f"spread {model.std(1).mean():.2f} (true {true.std(1).mean():.2f}), "
                f"image loss {float(m['loss/image']):.1f}, KL {float(m['loss/kl_dyn']):.2f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
