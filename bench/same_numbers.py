"""Fingerprint of tiny CPU runs, to show that a restructure changes no number.

Runs each agent variant of the tiny preset for a few chunks in-process (cartpole_balance, 4 envs,
seed pretraining and updates included), then one evaluation, and writes every chunk summary, the
eval returns and a digest of the final parameters as JSON. Run it before and after a change and
compare the two files (`--compare A B` exits 1 on the first difference).

    python bench/same_numbers.py --out /tmp/before.json
    python bench/same_numbers.py --out /tmp/after.json --compare /tmp/before.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import pathlib
import sys

import jax
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from elvis_mjx.presets import make_config  # noqa: E402
from elvis_mjx.training.loop import make_trainer  # noqa: E402

VARIANTS = {
    "elvis_host": {"agent": "elvis", "train.update_placement": "host"},
    "elvis_scan": {"agent": "elvis", "train.update_placement": "scan"},
    "elvis_actor": {"agent": "elvis", "planner.enabled": False, "train.update_placement": "host"},
    "dreamerv3": {"agent": "dreamerv3", "train.update_placement": "host"},
    "tdmpc2": {"agent": "tdmpc2", "train.update_placement": "host"},
}


def fingerprint(name: str, chunks: int) -> dict:
    cfg = make_config(
        "tiny",
        {
            "task": "cartpole_balance",
            "num_envs": 4,
            "chunk_steps": 10,
            "eval_episodes": 2,
            "env.episode_length": 20,
            "train.seed_steps": 40,
            "train.pretrain_updates": 2,
            "train.replay_capacity": 400,
            **VARIANTS[name],
        },
    )
    tr = make_trainer(cfg)
    carry = tr.shard(jax.jit(tr.init)(jax.random.PRNGKey(0)))
    summaries = []
    for _ in range(chunks):
        carry, summary = tr.run_chunk(carry)
        summaries.append(summary)
    returns, _, _ = jax.jit(tr.evaluate)(carry.agent, jax.random.PRNGKey(1))
    digest = hashlib.sha256()
    for leaf in jax.tree.leaves(carry.agent.params):
        digest.update(np.asarray(leaf).tobytes())
    return {"summaries": summaries, "eval_returns": np.asarray(returns).tolist(), "params": digest.hexdigest()}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True)
    p.add_argument("--chunks", type=int, default=3)
    p.add_argument("--variants", default=",".join(VARIANTS))
    p.add_argument("--compare", default="", help="an earlier output: exit 1 where any number differs")
    a = p.parse_args(argv)
    result = {}
    for name in a.variants.split(","):
        result[name] = fingerprint(name, a.chunks)
        print(name, result[name]["params"][:16], result[name]["eval_returns"], flush=True)
        pathlib.Path(a.out).write_text(json.dumps(result, indent=1, sort_keys=True))
    if a.compare:
        ref = json.loads(pathlib.Path(a.compare).read_text())
        diff = [k for k in result if json.dumps(result[k], sort_keys=True) != json.dumps(ref.get(k), sort_keys=True)]
        print("identical" if not diff else f"DIFFERENT: {diff}")
        return 1 if diff else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
