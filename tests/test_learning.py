"""The agents learn: ELVIS and --agent dreamerv3 on toy_reach from 16x16 pixels beat the random
policy (brax's `ppo/train_test.py` asserts a reward threshold on its fast env the same way).

The settings are the `toy` preset's, small but learning-sized: the tiny preset's networks, one
16 x 16 update per loop step of 4 envs (replay ratio 64), learning rates of 1e-3 (world model) and
3e-4 (actor and critics) without warm-up, so that the world model localises the two blobs within ~600
updates (docs/RESULTS.md, "Learning on the toy task"). The margin over the random policy is set
from measured seeds (same place); the actor must also still explore at the end. A run is train.py
in a process of its own, with XLA's optimisations on at their default level (its 900 updates run
longer than they compile): ~3-4 minutes on 2 CPU cores.
"""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.conftest import CODEGEN_XLA_FLAGS  # noqa: E402

# Uniform random actions on toy_reach, 50-step episodes: 66.5 +- 13.7 per episode
# (bench/random_baseline.py --task toy_reach --episode-length 50); doing nothing earns 67.5.
RANDOM_RETURN = 66.5
MARGIN = 10.0  # over the random policy's mean, for the mean of 20 eval episodes (set from seeds)
MIN_STD = 0.5  # the actor's std at the end (it starts at ~0.9)

LEARN = [
    "--preset=toy",  # the README's first run: tiny's networks on toy_reach, 16x16, one 16 x 16 update per loop step
    # The learning rates without warm-up over DreamerV3's own (its DEFAULTS come after the preset).
    "--wm.lr=1e-3",
    "--wm.warmup=0",
    "--ac.lr=3e-4",
    "--ac.warmup=0",
    "--eval-every=0",
    "--eval-episodes=20",
    "--checkpoint-every=100000",
    "--video=false",
    "--rollouts=false",
    "--tensorboard=false",
    "--progress=false",
]


def learn(agent: str, logdir: pathlib.Path, seed: int = 0) -> tuple[float, float]:
    """(final eval return, the actor's std over the last chunk's updates) of a LEARN run of `agent`
    (also what the note's mutation runs measure)."""
    env = dict(os.environ, XLA_FLAGS=CODEGEN_XLA_FLAGS, JAX_DISABLE_MOST_OPTIMIZATIONS="0", PYTHONPATH=str(ROOT))
    r = subprocess.run(
        [sys.executable, str(ROOT / "train.py"), *LEARN, f"--agent={agent}", f"--seed={seed}", f"--logdir={logdir}"],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    rows = [json.loads(line) for line in (logdir / "metrics.jsonl").read_text().splitlines()]
    trained = [r for r in rows if r.get("train/update_phases", 0) > 0]
    return [r["eval/return_mean"] for r in rows if "eval/return_mean" in r][-1], trained[-1]["train/actor_std"]


@pytest.mark.slow
@pytest.mark.parametrize("agent", ["elvis", "dreamerv3"])
def test_agent_learns_toy_reach_from_pixels(agent, tmp_path):
    ret, std = learn(agent, tmp_path / agent)
    assert ret > RANDOM_RETURN + MARGIN, f"{agent} scored {ret:.1f}; random policy {RANDOM_RETURN}, needs > +{MARGIN}"
    # ... and still explores: a biased score collapses the actor's std under the positive mean
    # advantage of critics that lag (0.29 by 3.4k steps for DreamerV3; 0.87-1.0 unbiased).
    assert std > MIN_STD, f"{agent}'s actor std fell to {std:.2f} (at most {MIN_STD} allowed)"


if __name__ == "__main__":  # python tests/test_learning.py AGENT SEED LOGDIR [flags]: one measured seed
    import time

    agent, seed, logdir = sys.argv[1], int(sys.argv[2]), pathlib.Path(sys.argv[3])
    LEARN += sys.argv[4:]
    t = time.time()
    ret, std = learn(agent, logdir, seed)
    print(f"{agent} seed {seed}: final eval return {ret:.1f}, actor std {std:.3f}, in {time.time() - t:.0f} s")
