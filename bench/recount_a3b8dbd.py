"""True FLOPs of the code of a3b8dbd (before issue 22), for the corrected BENCHMARKS figures.

    git archive a3b8dbd elvis_mjx tasks bench | tar -x -C /tmp/old && cp bench/flops.py /tmp/old/bench/
    cd /tmp/old && python /path/to/this/bench/recount_a3b8dbd.py

Uses that tree's APIs (`model_configs(cfg, action_size)`, 11-argument `policy.act`), so it runs
there and not against today's code; `bench/flops_report.py` is today's equivalent.
"""

import sys

import jax
import jax.numpy as jnp

sys.path.insert(0, ".")
from bench.flops import matmul_flops
from elvis_mjx.agent import make_agent
from elvis_mjx.config import make_config
from elvis_mjx.loop import make_trainer, model_configs
from elvis_mjx.policy import act, init_act_state


def fake_batch(key, b, t, a):
    return {
        "obs": jnp.zeros((b, t, 64, 64, 3), jnp.uint8),
        "action": jnp.zeros((b, t, a)),
        "reward": jnp.zeros((b, t)),
        "cont": jnp.ones((b, t)),
        "is_first": jnp.zeros((b, t), bool),
    }


# model table: default preset (old = dataclass defaults), 16x64, action 6
cfg = make_config("default", batch_size=16, seq_len=64)
wm, ac, plan, opt = model_configs(cfg, 6)
agent = make_agent(wm, ac, opt)
st = jax.eval_shape(agent.init, jax.random.PRNGKey(0))
f = matmul_flops(agent.update, st, fake_batch(None, 16, 64, 6), jax.random.PRNGKey(0))
print("model default 16x64 GFLOP/update", f.flops / 1e9, f.while_loops)
# planner table rows
for m, k, h, l in [(10, 64, 16, 6), (10, 64, 5, 6), (1, 640, 16, 6)]:
    cfg = make_config("default", modes=m, samples=k, horizon=h, iterations=l, num_envs=16)
    wm, ac, plan, opt = model_configs(cfg, 6)
    agent = make_agent(wm, ac, opt)
    st = jax.eval_shape(agent.init, jax.random.PRNGKey(0))
    a0 = init_act_state(agent.nets, plan, 16)
    obs = jnp.zeros((16, 64, 64, 3), jnp.uint8)
    first = jnp.zeros((16,), bool)
    one = lambda s, a_state, k_: act(agent.nets, plan, True, s.params, s.norms, a_state, obs, first, k_, 0.3, True)[0]  # noqa: B023 (used at once)
    f = matmul_flops(one, st, a0, jax.random.PRNGKey(0))
    print(f"planner M{m} K{k} H{h} L{l} 16 envs GFLOP/act", f.flops / 1e9, f.while_loops)
# per agent: tiny cartpole_balance 4 envs, paper cheetah_run 16 envs (ratio 512: 8 x 16x64)
for preset, task, agents, n in [
    ("tiny", "cartpole_balance", ["elvis", "dreamerv3", "tdmpc2"], 4),
    ("paper", "cheetah_run", ["elvis"], 16),
]:
    for ag in agents:
        cfg = make_config(
            preset,
            task=task,
            agent=ag,
            num_envs=n,
            replay_capacity=4096,
            planner="none" if ag == "dreamerv3" else "gmm",
        )
        tr = make_trainer(cfg)
        carry = jax.eval_shape(tr.init, jax.random.PRNGKey(0))
        e = carry.env
        actf = lambda s, a_st, obs, first, k_: tr.acting.act(s, a_st, obs, first, k_, 0.3, True)[0]  # noqa: B023 (used at once)
        fa = matmul_flops(actf, carry.agent, carry.act, e.obs, e.first, jax.random.PRNGKey(0)).flops / n
        fu = matmul_flops(tr.update, carry.agent, carry.replay, jax.random.PRNGKey(0)).flops
        print(f"agent {preset} {ag}: GFLOP/env step acting {fa / 1e9:.4g}, GFLOP/update {fu / 1e9:.4g}")
