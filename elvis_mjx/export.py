"""Export a trained run's acting function (posterior update + planner + parameters) into one file.

    python -m elvis_mjx.export RUN_DIR OUT.policy [--checkpoint STEP]
    python -m elvis_mjx.runner OUT.policy FRAMES.npz ACTIONS.npz     # needs jax and numpy only

The file is a zip of three members:
  step.jaxexport   `jax.export` of step(leaves, obs, first, key) -> (action, leaves, images) for one
                   env: the acting state as a flat list of arrays, obs uint8 [H, W, 3], first bool [],
                   key a PRNG key [2]; action float32 [A], images {"recon": uint8 [H, W, 3]} (the
                   world model's reconstruction of its belief), or {} for an agent that reports none
                   (TD-MPC2). The parameters are constants inside it, so nothing else is needed to act.
  init_state.npz   the acting state of a fresh episode, leaf_0 .. leaf_N in the flat order.
  meta.json        format, task, agent, checkpoint step, observation shape, action size, the
                   images' names, platforms.
Acting is the run's eval mode: no exploration noise, the planner's (or actor's) deterministic choice
of its sampled candidates. The function is serialised for the platform it was exported on and the
CPU (`--platforms`), so a policy exported on a GPU also runs on a robot's CPU.
"""

from __future__ import annotations

import argparse
import io
import json
import pathlib
import sys
import zipfile

from elvis_mjx.io import xla_cache

EXIT_BAD_INPUT = 2
FORMAT = "elvis-policy-2"  # 1: step returned a recon array (zeros without a decoder), not images


def export_policy(trainer, agent_state, meta: dict[str, object], platforms: tuple[str, ...] = ()) -> bytes:
    """The policy file's bytes for `trainer`'s acting with `agent_state` (parameters baked in)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    agent, task = trainer.agent, trainer.task
    init = agent.init_act_state(1)
    leaves0, treedef = jax.tree.flatten(init)

    def step(leaves, obs, first, key):
        a_state = jax.tree.unflatten(treedef, leaves)
        action, a_new, info = agent.act(agent_state, a_state, obs[None], first[None], key, False)
        images = agent.report(agent_state, a_new, info, key)
        return action[0], jax.tree.leaves(a_new), {k: v for k, v in images.items() if k == "recon"}

    specs = (
        [jax.ShapeDtypeStruct(x.shape, x.dtype) for x in leaves0],
        jax.ShapeDtypeStruct(task.observation_shape, jnp.uint8),
        jax.ShapeDtypeStruct((), jnp.bool_),
        jax.ShapeDtypeStruct((2,), jnp.uint32),
    )
    here = jax.devices()[0].platform
    targets = tuple(dict.fromkeys((here, *platforms)))
    exported = jax.export.export(jax.jit(step), platforms=targets)(*specs)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("step.jaxexport", bytes(exported.serialize()))
        init_buf = io.BytesIO()
        np.savez(init_buf, allow_pickle=False, **{f"leaf_{i}": np.asarray(x) for i, x in enumerate(leaves0)})
        z.writestr("init_state.npz", init_buf.getvalue())
        full = {
            "format": FORMAT,
            **meta,
            "observation_shape": list(task.observation_shape),
            "action_size": int(task.action_size),
            "state_leaves": len(leaves0),
            "images": sorted(jax.tree.unflatten(exported.out_tree, exported.out_avals)[2]),
            "platforms": list(targets),
        }
        z.writestr("meta.json", json.dumps(full, indent=2))
    return buf.getvalue()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m elvis_mjx.export", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("run_dir", type=pathlib.Path, help="a train.py run folder")
    p.add_argument("out", type=pathlib.Path, help="the policy file to write")
    p.add_argument("--checkpoint", type=int, default=None, help="agent step of the checkpoint (default: newest)")
    p.add_argument(
        "--seed-index",
        type=int,
        default=0,
        help="which run of a multi-seed run (--seeds N): 0 to N-1; of a sweep, run r is point r // N, seed r %% N "
        "(default 0)",
    )
    p.add_argument("--platforms", nargs="*", default=["cpu"], help="platforms to serialise for besides this one")
    xla_cache.add_flags(p)
    return p


def main(argv: list[str] | None = None) -> int:
    from elvis_mjx.evaluate import BadInput, load_run

    args = build_parser().parse_args(argv)
    xla_cache.setup(args)  # the programs train.py compiled, from its cache
    try:
        cfg, trainer, step, carry = load_run(args.run_dir, 1, args.checkpoint, args.seed_index)
    except BadInput as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    meta = {"task": cfg.task, "agent": cfg.agent, "checkpoint_step": step, "seed": cfg.seed, "run": str(args.run_dir)}
    data = export_policy(trainer, carry.agent, meta, tuple(args.platforms))
    tmp = args.out.with_name(args.out.name + ".tmp")
    tmp.write_bytes(data)
    tmp.replace(args.out)
    print(f"wrote {args.out} ({len(data) / 2**20:.1f} MiB): {cfg.task} ({cfg.agent}) at {step} agent steps")
    print(f"run it on recorded frames: python -m elvis_mjx.runner {args.out} FRAMES.npz ACTIONS.npz")
    return 0


if __name__ == "__main__":
    sys.exit(main())
