"""GMM-MPPI acting step on the world model: latency and throughput vs envs and planner size.

    python bench/planner.py                                   # default nets, paper planner (M10 K64 H16 L6)
    python bench/planner.py --preset tiny --envs 4

One "act" = posterior update from a 64x64 frame + actor prior + L planner iterations, each scoring
M*K imagined H-step sequences with the shared UCB-gated lambda return (`policy.act`). Also
reported: XLA's FLOP count per act and the achieved TFLOP/s, against which the planner's share of
the card's FLOP floor is judged (the floor is FLOPs / peak FLOP/s).
"""

from __future__ import annotations

import argparse
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from bench.common import print_table, save, timed  # noqa: E402
from bench.flops import matmul_flops  # noqa: E402
from elvis_mjx.agents.learner import configs, make_learner  # noqa: E402
from elvis_mjx.agents.policy import act, init_act_state  # noqa: E402
from elvis_mjx.presets import make_config  # noqa: E402

# Dense peak FLOP/s by device kind (vendor datasheets; TF32 tensor-core rate for float32 matmuls).
PEAK_TFLOPS = {"H100": 494.7, "H200": 494.7}


def peak_for(kind: str):
    for k, v in PEAK_TFLOPS.items():
        if k in kind:
            return v
    return None


def measure(preset, num_envs, modes, samples, horizon, iterations, steps, action_size=6, **kw):
    given = {"planner.modes": modes, "planner.samples": samples, "planner.horizon": horizon}
    cfg = make_config(preset, {**given, "planner.iterations": iterations, **kw}, num_envs=num_envs)
    wm, ac, plan_cfg = configs(cfg, action_size, 500)
    agent = make_learner(wm, ac)
    st = jax.jit(agent.init)(jax.random.PRNGKey(0))
    a0 = init_act_state(agent.nets, plan_cfg, num_envs)
    obs = jax.random.randint(jax.random.PRNGKey(1), (num_envs, 64, 64, 3), 0, 255).astype(jnp.uint8)
    first = jnp.zeros((num_envs,), bool)

    def one(a_state, k):
        action, a_state, _ = act(agent.nets, plan_cfg, True, st.params, st.norms, a_state, obs, first, k, 0.3, True)
        return a_state, action

    @jax.jit
    def run(a_state, key):
        return jax.lax.scan(one, a_state, jax.random.split(key, steps))[1]

    c, sec, _ = timed(run, a0, jax.random.PRNGKey(2))
    flops = matmul_flops(one, a0, jax.random.PRNGKey(0)).flops
    per_act = sec / steps
    kind = jax.devices()[0].device_kind
    peak = peak_for(kind)
    share = f"{flops / per_act / (peak * 1e12):.1%}" if peak else "n/a"
    return [
        f"M{modes} K{samples} H{horizon} L{iterations}",
        num_envs,
        per_act * 1e3,
        num_envs / per_act,
        flops / 1e9,
        flops / per_act / 1e12,
        share,
        c,
    ]


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="default")
    p.add_argument("--envs", nargs="*", type=int, default=[1, 16, 64])
    p.add_argument("--size", nargs="*", default=["10,64,16,6", "10,64,5,6", "1,640,16,6"], help="M,K,H,L")
    p.add_argument("--steps", type=int, default=10, help="acting steps per timed run")
    a = p.parse_args()
    rows = []
    for size in a.size:
        m, k, h, l = (int(v) for v in size.split(","))
        for n in a.envs:
            rows.append(measure(a.preset, n, m, k, h, l, a.steps))
            print(rows[-1], flush=True)
    header = ["planner", "envs", "ms per act", "env acts/s", "GFLOP/act", "TFLOP/s", "share of peak", "compile s"]
    text = print_table("GMM-MPPI acting step (world-model scoring)", header, rows)
    save("planner", text, rows, header)


if __name__ == "__main__":
    main()
