"""Named blocks of settings and the run's config made from them.

A preset is a small block of changes by dotted path (elvis_mjx.config's paths); presets stack left to
right (`--preset default,paper`). The agent's own settings (`elvis_mjx.agents`, each agent module's
DEFAULTS) come after them, and the flags a user gives win over both.

    tiny     minutes on 2 CPU cores (CI, the loop tests)
    toy      the README's first run: toy_reach at the learning test's settings, above random in minutes
    default  one GPU: DreamerV3's DMC schedule at half the reference's world-model width
    paper    the paper's and the reference code's schedule
    size12m  DreamerV3's 12M-parameter sizes, the ones its published DMC-vision scores were run at
             (stack it: `--preset default,size12m`)
"""

from __future__ import annotations

from collections.abc import Mapping

from elvis_mjx import agents
from elvis_mjx.config import Config

# Minutes on 2 CPU cores: small nets, short episodes, a small planner.
TINY = {
    "num_envs": 4,
    "steps": 2_000,
    "chunk_steps": 50,
    "eval_every": 1_000,
    "eval_episodes": 2,
    "checkpoint_every": 1_000,
    "env.episode_length": 50,
    "train.replay_capacity": 20_000,
    "train.seed_steps": 200,
    "train.batch_size": 4,
    "train.seq_len": 16,
    "train.train_every": 5,
    "wm.deter": 64,
    "wm.stoch": 8,
    "wm.classes": 8,
    "wm.hidden": 64,
    "wm.depth": 8,
    "wm.num_bins": 63,
    "ac.hidden": 64,
    "ac.horizon": 8,
    "ac.critics": 3,
    "planner.horizon": 8,
    "planner.modes": 3,
    "planner.samples": 16,
    "planner.iterations": 2,
    "planner.elites": 4,
    "planner.policy_samples_min": 2,
    "planner.policy_samples_max": 8,
    "tdmpc2.hidden": 64,
    "tdmpc2.channels": 8,
    "tdmpc2.num_q": 3,
    "tdmpc2.iterations": 2,
    "tdmpc2.num_samples": 48,
    "tdmpc2.num_elites": 6,
    "tdmpc2.num_pi_trajs": 2,
}

PRESETS: dict[str, dict] = {
    "tiny": TINY,
    # The README's first run, above the random policy in minutes on 2 CPU cores: TINY on toy_reach
    # from 16 x 16 pixels at the learning test's settings (tests/test_learning.py): one update of
    # 16 x 16 per loop step of 4 envs, learning rates 1e-3 (world model) and 3e-4 (actor, critics).
    "toy": {
        **TINY,
        "task": "toy_reach",
        "steps": 3_600,
        "eval_every": 1_200,
        "eval_episodes": 20,
        "env.image_size": 16,
        "train.train_every": 1,
        "train.batch_size": 16,
        "wm.lr": 1e-3,
        "ac.lr": 3e-4,
    },
    # One GPU: the reference's learner at half its world-model width, a 4-mode planner, and
    # DreamerV3's schedule for DMC: updates of 16 x 64 at replay ratio 512, 0.5 updates per agent
    # step (8 per loop step of 16 envs; ratio = updates_per_train x batch_size x seq_len /
    # (train_every x num_envs), so with other --num-envs both scale, and the startup line says them).
    # DreamerV3's entropy bonus: at the reference's 0.3 the actor's std sat at its ceiling for a
    # whole 100k-frame run (docs/RESULTS.md, "The entropy question").
    # Its scans 4 steps a loop body: the H100's update 22% faster (docs/BENCHMARKS.md, "Update speed").
    "default": {
        "ac.entropy": 3e-4,
        "wm.unroll": 4,
        "chunk_steps": 100,
        "eval_every": 10_000,
        "train.seed_steps": 2_000,
        "train.replay_capacity": 100_000,
        "train.updates_per_train": 8,
        "wm.deter": 256,
        "wm.hidden": 256,
        "wm.depth": 16,
        "wm.classes": 16,
        "ac.horizon": 15,
        "planner.modes": 4,
        "planner.iterations": 4,
        "planner.horizon": 15,
        "planner.policy_samples_max": 32,
        "tdmpc2.hidden": 256,
        "tdmpc2.channels": 16,
        "tdmpc2.iterations": 4,
    },
    # The paper / public reference code: M=10, K=64 (8 elites, 6..58 actor candidates), L=6, H=16,
    # 5 critics, 1M replay, eval 10 episodes every 50k steps, 2 updates of 16 x 64 per env step.
    "paper": {
        "steps": 500_000,
        "train.updates_per_train": 32,
    },
    # DreamerV3's `size12m` (danijar/dreamerv3 2411f7d, configs.yaml: the dmc_vision block its
    # published scores file came from): deter 2048 in its 8-block GRU, hidden 256, a 2-layer prior,
    # 32 latents of 16 classes, its CNN at depth 16, actor and critic 3 x 256, 255 two-hot bins over
    # symlog [-20, 20] (32 latents and 256-wide actor and critic are the dataclass defaults). What of
    # its networks this pipeline does not have: docs/DESIGN.md, "DreamerV3".
    "size12m": {
        "wm.deter": 2048,
        "wm.blocks": 8,
        "wm.hidden": 256,
        "wm.prior_layers": 2,
        "wm.classes": 16,
        "wm.depth": 16,
        "wm.cnn": "dreamerv3",
        "wm.num_bins": 255,
        "wm.bin_limit": 20.0,
        "ac.layers": 3,
    },
}


def preset_names(preset: str) -> list[str]:
    """'default,paper' -> ['default', 'paper']; ValueError for an unknown name."""
    names = [n.strip() for n in preset.split(",") if n.strip()]
    unknown = [n for n in names if n not in PRESETS]
    if unknown or not names:
        raise ValueError(f"unknown preset {preset!r}; valid: {', '.join(PRESETS)} (comma-separated to stack)")
    return names


def make_config(preset: str = "default", changes: Mapping[str, object] | None = None, **top) -> Config:
    """Dataclass defaults, then the presets in order, then the agent's own settings (its module's
    DEFAULTS), then `changes` (dotted paths) and `top` (top-level fields, as keywords). None values
    are ignored; ValueError names an unknown preset, agent or setting."""
    given = {k: v for k, v in {**(changes or {}), **top}.items() if v is not None}
    values: dict = {}
    for name in preset_names(preset):
        values |= PRESETS[name]
    agent = given.get("agent", values.get("agent", Config.agent))
    values |= agents.defaults(agent)
    values |= given
    return Config().set(values)
