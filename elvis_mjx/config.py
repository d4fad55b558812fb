"""One typed, frozen config for a training run; every field documents itself in `--help`.

Presets replace fields of the dataclass defaults (`tiny` for CPU/CI, `default`, `paper` for the
paper's / reference code's settings). The resolved config is saved as `config.json` in the logdir.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from dataclasses import field


def _f(default, help: str, **kw):
    return field(default=default, metadata={"help": help, **kw})


@dataclasses.dataclass(frozen=True)
class Config:
    # -- run
    task: str = _f("cartpole_balance", "task name (python -c 'import tasks; print(tasks.names())')")
    agent: str = _f(
        "elvis",
        "agent: elvis (planner + actor-critic) | dreamerv3 (actor only, one critic, fixed lambda) | "
        "tdmpc2 (TD-MPC2: 3 stacked frames, SimNorm latent, no decoder, MPPI over H=3)",
    )
    steps: int = _f(100_000, "total agent steps summed over envs")
    num_envs: int = _f(16, "parallel training envs (sharded over local devices)")
    seed: int = _f(0, "PRNG seed")
    logdir: str = _f(
        "",
        "output folder (config, metrics, checkpoints, videos, rollouts); empty = a new one per run, "
        "runs/TASK-AGENT-PRESET-YYYYmmdd-HHMMSS",
    )
    resume: bool = _f(False, "continue the run in --logdir from its newest verified checkpoint")
    chunk_steps: int = _f(500, "loop steps (per env) per jitted training chunk; logging happens between chunks")
    time_limit: float = _f(
        0.0,
        "wall-clock seconds after which the run checkpoints at the next chunk boundary and stops, to go on "
        "later with --resume (0 = no limit); SIGTERM and Ctrl-C stop it the same way",
    )
    # -- env
    action_repeat: int = _f(2, "control steps per agent step")
    episode_length: int = _f(0, "agent steps per episode (0 = the task's own: 500 for DMC, 150 for sand_spray)")
    frame_dropout: float = _f(0.0, "probability that an observation frame is blanked")
    # -- replay and training schedule
    replay_capacity: int = _f(1_000_000, "replay capacity in transitions (all envs together)")
    seed_steps: int = _f(5_000, "agent steps (all envs) of uniform random actions before learning")
    pretrain_updates: int = _f(
        -1,
        "updates on the seed data before the first policy action (world model only for elvis/dreamerv3; "
        "-1 = seed_steps x the run's updates per agent step, the reference's seed pretraining; 0 = none)",
    )
    batch_size: int = _f(16, "sequences per update")
    seq_len: int = _f(64, "sequence length per update")
    train_every: int = _f(1, "loop steps between update phases")
    updates_per_train: int = _f(1, "gradient updates per update phase")
    update_placement: str = _f(
        "auto",
        "where update phases run: scan (inside the chunk's lax.scan, as docs/DESIGN.md, Data flow) | host "
        "(the chunk's due updates as top-level jitted calls right after it; XLA:CPU runs an update ~3x "
        "slower inside lax.scan) | auto (host on CPU, scan on GPU/TPU)",
    )
    warm_windows: bool = _f(
        True,
        "replay stores each step's posterior belief and replayed windows start from it (refreshed by "
        "every update, as the reference's update_latents_inplace); false: windows start from a zero belief",
    )
    # -- world model
    deter: int = _f(512, "GRU memory size")
    stoch: int = _f(32, "categorical latents")
    classes: int = _f(32, "classes per latent")
    hidden: int = _f(512, "world-model MLP width (and TD-MPC2's)")
    head_hidden: int = _f(256, "actor and critic MLP width (the reference's mlp_dim)")
    depth: int = _f(32, "CNN base channels")
    num_bins: int = _f(101, "two-hot bins for reward and value")
    bin_limit: float = _f(10.0, "two-hot bins span [-limit, limit] in symlog space")
    dtype: str = _f("float32", "compute dtype: float32 | bfloat16 (params stay float32)")
    scan_unroll: int = _f(
        1,
        "time steps per loop iteration in the world model's scans (filtering, imagination, the actor's "
        "proposals): the same numbers with fewer, larger loop bodies (a GPU latency lever)",
    )
    wm_lr: float = _f(1e-4, "world model learning rate")
    wm_clip: float = _f(10.0, "global-norm gradient clip of the world model")
    ac_clip: float = _f(10.0, "global-norm gradient clip of the actor and of the critics (each its own)")
    kl_dyn_scale: float = _f(1.0, "weight of the dynamics KL(sg(post) || prior); the representation KL has 0.1")
    ac_lr: float = _f(3e-5, "actor and critic learning rate")
    # -- actor-critic and the shared return
    imag_horizon: int = _f(16, "imagination horizon for actor-critic learning")
    critics: int = _f(5, "critic ensemble size E")
    discount: float = _f(
        0.0,
        "discount gamma (0 = from the episode length T as the reference: clip(1 - 5/T, 0.95, 0.995), "
        "0.99 for 500 agent steps)",
    )
    rho: float = _f(0.99, "per-imagined-step weight rho^t of the actor and critic losses")
    lambda_mode: str = _f("ucb", "ucb (UCB-gated lambda_t) | fixed (ablation)")
    lambda_schedule: str = _f("sigmoid", "linear (paper equation) | sigmoid (reference code)")
    lambda_fixed: float = _f(0.95, "lambda when --lambda-mode fixed")
    lambda_min: float = _f(0.1, "smallest lambda_t")
    lambda_max: float = _f(0.95, "largest lambda_t")
    ucb_beta: float = _f(0.1, "UCB = mean + beta * std over critics")
    ucb_after_return: float = _f(
        10.0,
        "lambda_t is gated by the critics' relative spread until an eval's mean return exceeds this, then by UCB",
    )
    actor_grad: str = _f(
        "reinforce",
        "actor gradient: reinforce (log-prob times normalised advantage, the reference) | dynamics (backprop "
        "through the world model)",
    )
    entropy: float = _f(0.3, "actor entropy bonus (on advantages normalised by the return scale)")
    slow_critic_rate: float = _f(0.01, "EMA rate of the slow critics that regularise the critics")
    # -- planner
    planner: str = _f("gmm", "gmm (GMM-MPPI) | none (act with the actor, Dreamer-style)")
    horizon: int = _f(16, "planning horizon H")
    modes: int = _f(10, "GMM modes M (1 = plain MPPI)")
    samples: int = _f(64, "samples per mode K")
    iterations: int = _f(6, "planner iterations L")
    elites: int = _f(8, "elites per mode used in the weights (0 = all samples)")
    temperature: float = _f(0.5, "planner temperature tau")
    min_std: float = _f(0.1, "planner min std")
    max_std: float = _f(1.0, "planner max std")
    policy_samples_min: int = _f(6, "actor candidates in the first mode (the reference's num_pi_trajs)")
    policy_samples_max: int = _f(58, "actor candidates in the last mode (spread linearly; reference: samples - 6)")
    uncertainty_bonus: float = _f(
        0.01,
        "while training, the planner's score adds this x sum_t 0.97^t of the normalised gate signal "
        "(optimism where the critics disagree; the reference's unc_beta; 0 = off)",
    )
    explore_std: float = _f(
        -1.0,
        "std of the Gaussian noise on the planner's action while training (-1 = the chosen mode's planner "
        "std at its first step, the reference's)",
    )
    tdmpc2_samples: int = _f(512, "tdmpc2: MPPI samples per step (elites = 1/8, policy trajectories = 3/64 of them)")
    # -- evaluation and outputs
    eval_every: int = _f(50_000, "agent steps between evaluations (0 = only at the end)")
    eval_episodes: int = _f(10, "episodes per evaluation (run in parallel)")
    checkpoint_every: int = _f(50_000, "agent steps between checkpoints")
    keep_checkpoints: int = _f(3, "checkpoints kept")
    checkpoint_replay: bool = _f(True, "include the replay buffer in checkpoints (exact resume)")
    video: bool = _f(True, "write an eval video (observation | reconstruction)")
    rollouts: bool = _f(True, "write per-eval rollout files for the viewer")
    tensorboard: bool = _f(True, "write TensorBoard events")
    progress: bool = _f(True, "show a progress bar")

    def __post_init__(self):
        errors = []
        if self.num_envs <= 0:
            errors.append(f"num_envs must be positive, got {self.num_envs}")
        if self.steps < 1:
            errors.append(f"steps must be >= 1, got {self.steps}")
        if self.agent not in ("elvis", "dreamerv3", "tdmpc2"):
            errors.append(f"agent must be elvis, dreamerv3 or tdmpc2, got {self.agent!r}")
        if self.planner not in ("gmm", "none"):
            errors.append(f"planner must be gmm or none, got {self.planner!r}")
        if self.lambda_mode not in ("ucb", "fixed"):
            errors.append(f"lambda_mode must be ucb or fixed, got {self.lambda_mode!r}")
        if self.actor_grad not in ("reinforce", "dynamics"):
            errors.append(f"actor_grad must be reinforce or dynamics, got {self.actor_grad!r}")
        if self.discount < 0 or self.discount >= 1:
            errors.append(f"discount must be in [0, 1) (0 = from the episode length), got {self.discount}")
        if self.pretrain_updates < -1:
            errors.append(f"pretrain_updates must be >= -1 (-1 = automatic), got {self.pretrain_updates}")
        if self.lambda_schedule not in ("linear", "sigmoid"):
            errors.append(f"lambda_schedule must be linear or sigmoid, got {self.lambda_schedule!r}")
        if self.update_placement not in ("auto", "scan", "host"):
            errors.append(f"update_placement must be auto, scan or host, got {self.update_placement!r}")
        if self.dtype not in ("float32", "bfloat16"):
            errors.append(f"dtype must be float32 or bfloat16, got {self.dtype!r}")
        for name in (
            "chunk_steps",
            "batch_size",
            "seq_len",
            "train_every",
            "action_repeat",
            "horizon",
            "modes",
            "samples",
            "iterations",
            "critics",
            "imag_horizon",
            "eval_episodes",
            "tdmpc2_samples",
            "head_hidden",
            "num_bins",
            "scan_unroll",
        ):
            if getattr(self, name) < 1:
                errors.append(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.time_limit < 0:
            errors.append(f"time_limit must be >= 0 seconds (0 = no limit), got {self.time_limit}")
        if self.episode_length < 0:
            errors.append(f"episode_length must be >= 0 (0 = the task's own), got {self.episode_length}")
        if self.updates_per_train < 0 or self.seed_steps < 0:
            errors.append("updates_per_train and seed_steps must be >= 0")
        if self.replay_capacity < self.num_envs * (self.seq_len + 1):
            errors.append(f"replay_capacity {self.replay_capacity} cannot hold one sequence of {self.seq_len} per env")
        if not 0.0 <= self.frame_dropout <= 1.0:
            errors.append("frame_dropout must be in [0, 1]")
        if errors:
            raise ValueError("; ".join(errors))

    # -- derived
    @property
    def replay_ratio(self) -> float:
        """Replayed sequence steps per agent env step."""
        return self.updates_per_train * self.batch_size * self.seq_len / (self.train_every * self.num_envs)

    @property
    def pretrain_update_count(self) -> int:
        """Seed pretraining updates: the explicit count, or seed_steps x updates per agent step."""
        if self.pretrain_updates >= 0 or self.updates_per_train == 0:
            return max(self.pretrain_updates, 0)
        return round(self.seed_steps * self.updates_per_train / (self.train_every * self.num_envs))

    def effective_discount(self, episode_length: int) -> float:
        """`discount`, or when 0 the reference's heuristic from the episode length (`episode_discount`)."""
        return self.discount or episode_discount(episode_length)

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> Config:
        data = json.loads(text)
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})

    @classmethod
    def of_run(cls, run_dir: str | pathlib.Path) -> Config:
        """The config a train.py run saved (RUN_DIR/config.json); ValueError naming what is wrong."""
        saved = pathlib.Path(run_dir) / "config.json"
        if not saved.exists():
            raise ValueError(f"no run in {run_dir} (config.json missing)")
        try:
            return cls.from_json(saved.read_text())
        except (ValueError, TypeError) as err:
            raise ValueError(f"{saved} is unreadable: {err}") from err

    def replace(self, **kw) -> Config:
        return dataclasses.replace(self, **kw)


def episode_discount(episode_length: int) -> float:
    """γ from the episode length T in agent steps, as ELVIS's reference and TD-MPC2 derive it:
    clip(1 - 5/T, 0.95, 0.995) (0.99 for 500 steps)."""
    frac = episode_length / 5
    return float(min(max((frac - 1) / frac, 0.95), 0.995))


# The sections of Config, each named with its first field (the `# --` comments above): --help groups
# the flags by them.
SECTIONS: tuple[tuple[str, str], ...] = (
    ("run", "task"),
    ("env", "action_repeat"),
    ("replay and training schedule", "replay_capacity"),
    ("world model", "deter"),
    ("actor-critic and the shared return", "imag_horizon"),
    ("planner", "planner"),
    ("evaluation and outputs", "eval_every"),
)

# Fields that may differ between a run and its resumption.
RESUMABLE_FIELDS = frozenset(
    {
        "steps",
        "resume",
        "time_limit",
        "progress",
        "eval_every",
        "checkpoint_every",
        "logdir",
        "video",
        "rollouts",
        "tensorboard",
        "keep_checkpoints",
        "update_placement",  # same updates, other placement: results differ only by timing of data
    }
)

PRESETS: dict[str, dict] = {
    # Minutes on 2 CPU cores: small nets, short episodes, a small planner.
    "tiny": dict(
        num_envs=4,
        steps=2_000,
        chunk_steps=50,
        episode_length=50,
        replay_capacity=20_000,
        seed_steps=200,
        batch_size=4,
        seq_len=16,
        train_every=5,
        updates_per_train=1,
        deter=64,
        stoch=8,
        classes=8,
        hidden=64,
        head_hidden=64,
        depth=8,
        num_bins=63,
        imag_horizon=8,
        critics=3,
        horizon=8,
        modes=3,
        samples=16,
        iterations=2,
        elites=4,
        policy_samples_min=2,
        policy_samples_max=8,
        tdmpc2_samples=48,
        eval_every=1_000,
        eval_episodes=2,
        checkpoint_every=1_000,
    ),
    # One GPU, several runs side by side: the reference's learner at half its world-model width and
    # a 4-mode planner, replay ratio 64 (1 update of 16 x 64 per loop step of 16 envs); sizes from the
    # GPU trial of issue 22 (bench/runs_gpu_r1.common), which ran ~30k agent steps in 25 minutes
    # with 5 runs sharing an H100. The reference's 2048 (and DreamerV3's 512) do not fit that yet.
    "default": dict(
        deter=256,
        hidden=256,
        depth=16,
        classes=16,
        modes=4,
        iterations=4,
        horizon=15,
        imag_horizon=15,
        policy_samples_min=6,
        policy_samples_max=32,
        seed_steps=2_000,
        replay_capacity=100_000,
        chunk_steps=100,
        eval_every=10_000,
    ),
    # The paper / public reference code: M=10, K=64 (8 elites, 6..58 actor candidates), L=6, H=16,
    # 5 critics, 1M replay, eval 10 episodes every 50k steps, 2 updates of 16 x 64 per env step.
    "paper": dict(
        num_envs=16,
        steps=500_000,
        updates_per_train=32,
    ),
}

# Settings an agent brings with it, applied over the preset and under explicit flags.
AGENT_PRESETS: dict[str, dict] = {
    "elvis": dict(),
    # DreamerV3's own choices: REINFORCE actor with entropy 3e-4 on returns scaled by max(1, P95 - P5),
    # a slow critic at rate 0.02, its discount 1 - 1/333, KL scales 0.5 / 0.1, no action noise
    # beyond the actor's own sampling (its clipping is adaptive; 1000 / 100 stand in for it).
    "dreamerv3": dict(
        entropy=3e-4,
        slow_critic_rate=0.02,
        discount=0.997,
        actor_grad="reinforce",
        kl_dyn_scale=0.5,
        wm_clip=1000.0,
        ac_clip=100.0,
        explore_std=0.0,
    ),
    "tdmpc2": dict(),
}


def make_config(preset: str = "default", **overrides) -> Config:
    """Dataclass defaults, then the preset, then the agent's block, then the given overrides."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; valid: {', '.join(PRESETS)}")
    base = Config()
    given = {k: v for k, v in overrides.items() if v is not None}
    agent_block = AGENT_PRESETS.get(given.get("agent", PRESETS[preset].get("agent", base.agent)), {})
    values = {**PRESETS[preset], **agent_block, **given}
    names = {f.name for f in dataclasses.fields(Config)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ValueError(f"unknown config fields: {unknown}")
    return dataclasses.replace(base, **values)
