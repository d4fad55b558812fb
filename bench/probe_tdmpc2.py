"""Has a TD-MPC2 run's latent collapsed? Statistics of its encoder on its own replay.

    python bench/probe_tdmpc2.py RUN_DIR [--batches 8]

Restores RUN_DIR's latest checkpoint (a `--agent tdmpc2` run saved with its replay buffer), draws
training windows from the replay and prints, for the encoder's SimNorm latents z = enc(o):
- spread: the variance of z over the batch, mean over the latent dims. A collapsed encoder maps
  every observation to (nearly) one point and its spread goes to 0;
- consistency: the squared error of the latent dynamics' one-step prediction d(z_t, a_t) against
  enc(o_{t+1}), mean over dims (the unweighted first term of `loss/consistency`), and its ratio to
  the spread. A tiny consistency loss only means a good model when this ratio is small: the model
  then predicts which latent comes next, not just the batch's common latent;
- the SimNorm groups' mean largest probability (1/simnorm_dim for uniform groups, 1 for one-hot);
- the reward head's R² against the replayed rewards (0 = predicts the mean, 1 = exact).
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
from elvis_mjx import replay_buffer  # noqa: E402
from elvis_mjx.agents import tdmpc2_learner as td  # noqa: E402
from elvis_mjx.config import Config  # noqa: E402
from elvis_mjx.model.networks import TwoHot  # noqa: E402


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", type=pathlib.Path)
    p.add_argument("--batches", type=int, default=8, help="replay batches to average over")
    a = p.parse_args()
    cfg = Config.from_json((a.run_dir / "config.json").read_text())
    if cfg.agent != "tdmpc2":
        sys.exit(f"error: {a.run_dir} is a --agent {cfg.agent} run, not tdmpc2")
    if not cfg.checkpoint_replay:
        sys.exit(f"error: {a.run_dir} saved no replay buffer (--checkpoint-replay false)")
    _, tr, step, carry = restore_run(a.run_dir)  # (the config checks above run before the build)
    tcfg, model = tr.agent.parts.cfg, tr.agent.parts.model
    params = td.full_params(carry.agent.params)
    two_hot = TwoHot(tcfg.num_bins, tcfg.vmax)

    @jax.jit
    def stats(replay, params, key):  # arguments, not closed over: the replay is hundreds of MiB
        batch = replay_buffer.sample(replay, key, tr.agent.batch_size, tr.agent.seq_len)
        w = td.windows(batch, tcfg)
        z = model.apply(params, w.obs, method=td.Model.encode)  # [H+1, B, latent]
        pred = model.apply(params, z[:-1], w.action, method=td.Model.next)  # one step from each real z
        valid = w.valid[0]  # the first transition of each window
        flat = z.reshape(-1, z.shape[-1])
        spread = jnp.mean(jnp.var(flat, 0))
        cons = jnp.sum(valid * jnp.mean((pred[0] - z[1]) ** 2, -1)) / jnp.maximum(valid.sum(), 1)
        groups = flat.reshape(flat.shape[0], -1, tcfg.simnorm_dim)
        r_hat = two_hot.mean(model.apply(params, z[:-1], w.action, method=td.Model.reward))
        r = w.reward
        r2 = 1 - jnp.mean((r_hat - r) ** 2) / jnp.maximum(jnp.var(r), 1e-12)
        return spread, cons, jnp.mean(jnp.max(groups, -1)), r2, jnp.var(r)

    keys = jax.random.split(jax.random.PRNGKey(1), a.batches)
    rows = np.array([jax.device_get(stats(carry.replay, params, k)) for k in keys])
    spread, cons, top, r2, r_var = rows.mean(0)
    print(f"{a.run_dir.name}: checkpoint at {step} agent steps, {a.batches} batches of {tr.agent.batch_size}")
    print(f"  latent spread (mean per-dim variance over the batch): {spread:.3e}")
    print(f"  one-step consistency error: {cons:.3e} = {cons / max(spread, 1e-30):.3f} x spread")
    print(f"  SimNorm groups' mean largest probability: {top:.3f} (uniform {1 / tcfg.simnorm_dim:.3f}, one-hot 1)")
    print(f"  reward head R^2 on the replayed rewards: {r2:.3f} (reward variance {r_var:.3e})")


if __name__ == "__main__":
    main()
