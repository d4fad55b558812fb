"""What a trained run's world model has learned, checked against the real env.

    python bench/probe_model.py RUN_DIR [--action 1.0] [--steps 60]

Restores RUN_DIR's latest checkpoint, drives the task's real env with a constant action from a
fresh reset, filters the posterior along that trajectory and prints, per step, the real reward
beside the reward head's prediction from the posterior features and from the prior. Then, from the
belief after the first 10 steps, the imagined reward sum of constant action sequences next to the
real env's. A reward head that predicts one number everywhere means the representation has not
yet picked up what the reward depends on (docs/RESULTS.md, issue 6).
"""

from __future__ import annotations

import argparse
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from bench.common import restore_run  # noqa: E402
from elvis_mjx.agents.policy import make_world_model_score  # noqa: E402
from elvis_mjx.model.rssm import WorldModel, features, imagine_actions, initial_belief  # noqa: E402


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", type=pathlib.Path)
    p.add_argument("--action", type=float, default=1.0, help="constant action of the probed trajectory")
    p.add_argument("--steps", type=int, default=60)
    p.add_argument("--constants", type=int, default=9, help="constant actions, evenly spaced in [-1, 1]")
    a = p.parse_args()
    cfg, tr, step, carry = restore_run(a.run_dir)
    nets, params, env, n = tr.agent.parts.nets, carry.agent.params, tr.env, cfg.num_envs
    wm = params["wm"]
    reward_of = lambda f: nets.two_hot.mean(nets.wm.apply(wm, f, method=WorldModel.reward_logits))

    @jax.jit
    def filtered(c):
        def body(carry, k):
            s, b, a_prev = carry
            emb = nets.wm.apply(wm, s.obs, method=WorldModel.embed)
            b, prior = nets.wm.apply(wm, b, a_prev, emb, k, method=WorldModel.obs_step)
            act = jnp.full((n, tr.task.action_size), c)
            return (env.step(s, act), b, act), (s.reward, reward_of(features(b)), reward_of(features(prior)), b)

        s = env.reset(jax.random.PRNGKey(5))
        init = (s, initial_belief(nets.wm_cfg, (n,)), jnp.zeros((n, tr.task.action_size)))
        return jax.lax.scan(body, init, jax.random.split(jax.random.PRNGKey(9), a.steps))[1]

    real, post, prior, beliefs = filtered(jnp.float32(a.action))
    print(f"checkpoint at {step} agent steps; env 0, constant action {a.action:+g}")
    for name, x in (("real reward", real), ("head(posterior)", post), ("head(prior)", prior)):
        print(f"{name:>16}: " + " ".join(f"{v:.2f}" for v in np.asarray(x[:, 0])))
    corr = np.corrcoef(np.asarray(real[1:, 0]), np.asarray(post[1:, 0]))[0, 1]
    print(f"correlation real vs head(posterior) over the trajectory: {corr:.2f}")

    # Imagined vs real reward of constant actions, both from step 10 of the probed trajectory: the
    # belief that has seen that observation, and the env state that produced it (stepping is
    # deterministic, so replaying the same 10 actions from the same reset reaches it again).
    b10 = jax.tree.map(lambda x: x[10, :1], beliefs)
    horizon = 30

    @jax.jit
    def imagined(c):
        acts = jnp.full((horizon, 1, tr.task.action_size), c)
        traj = imagine_actions(nets.wm, wm, b10, acts, jax.random.PRNGKey(1), mode=True)
        return reward_of(features(traj))[1:, 0].sum()

    print(f"imagined vs real reward summed over the next {horizon} steps, from step 10 of that trajectory:")

    @jax.jit
    def real_sum(c):
        def run(s, action, length):
            def one(s, _):
                s = env.step(s, jnp.full((n, tr.task.action_size), action))
                return s, s.reward

            return jax.lax.scan(one, s, None, length=length)

        s10, _ = run(env.reset(jax.random.PRNGKey(5)), jnp.float32(a.action), 10)
        return run(s10, c, horizon)[1][:, 0].sum()

    # What the planner sees: its score (the shared λ-return G_0 over the planning horizon, with the
    # critics' bootstrap) of the same constant sequences, from the same belief.
    consts = jnp.linspace(-1.0, 1.0, a.constants)
    b10_one = jax.tree.map(lambda x: x[0], b10)
    score = make_world_model_score(nets, params, carry.agent.norms, b10_one, jax.random.PRNGKey(2))
    seqs = jnp.broadcast_to(consts[:, None, None], (a.constants, cfg.planner.horizon, tr.task.action_size))
    g0 = np.asarray(jax.jit(score)(seqs))
    imgs, reals = [], []
    for c, g in zip(consts.tolist(), g0, strict=True):
        img, real = float(imagined(jnp.float32(c))), float(real_sum(jnp.float32(c)))
        imgs.append(img)
        reals.append(real)
        print(
            f"  action {c:+.2f}: imagined {img:7.2f}   real {real:7.2f}   "
            f"planner G_0 (H={cfg.planner.horizon}) {g:7.3f}"
        )
    print(
        f"Spearman rank correlation with the real sums over {a.constants} constant actions: "
        f"planner G_0 {spearman(g0, reals):+.2f}, imagined reward sum {spearman(imgs, reals):+.2f}"
    )


def spearman(x, y) -> float:
    """Spearman's rank correlation (average ranks for ties)."""

    def ranks(v):
        v = np.asarray(v, np.float64)
        order = np.argsort(v, kind="stable")
        r = np.empty(len(v))
        r[order] = np.arange(len(v), dtype=np.float64)
        for val in np.unique(v):  # ties share their mean rank
            r[v == val] = r[v == val].mean()
        return r

    rx, ry = ranks(x), ranks(y)
    if rx.std() == 0 or ry.std() == 0:
        return float("nan")
    return float(np.corrcoef(rx, ry)[0, 1])


if __name__ == "__main__":
    main()
