"""The sections of a run's config (`elvis_mjx.config.Config`), one dataclass a part: plain Python,
so that a command line is read and checked before JAX loads. Each part's module imports its own.

    train    TrainConfig        replay and the update schedule (elvis_mjx.training.updates)
    wm       WorldModelConfig   world model and its optimiser (elvis_mjx.model.rssm)
    ac       ActorCriticConfig  imagination, λ-return, actor, critics (elvis_mjx.model.actor_critic)
    planner  PlannerConfig      GMM-MPPI (elvis_mjx.model.planner)
    tdmpc2   TDMPC2Config       the TD-MPC2 baseline (elvis_mjx.agents.tdmpc2_learner)

The `env` section is tasks.config.EnvConfig.
"""

from __future__ import annotations

import contextlib
import dataclasses
from typing import ClassVar

OPTIMIZERS = ("adam", "laprop")  # elvis_mjx.model.optim's
CONV_FORMS = ("auto", "xla", "matmul")  # elvis_mjx.model.networks.conv2d's, and auto
TWO_HOT_SPACES = ("symlog", "raw")  # elvis_mjx.model.networks.TwoHot's
CNN_FORMS = ("strided", "dreamerv3")  # elvis_mjx.model.rssm.WorldModel's image encoder and decoder
NORMS = ("layer", "rms")  # elvis_mjx.model.networks.make_norm's


_CHECKS = [True]


@contextlib.contextmanager
def unchecked():
    """Configs made inside skip their checks: a swept run's agent is built at traced values
    (elvis_mjx.agents.swept), each of which was checked as a number when the sweep was read."""
    _CHECKS.append(False)
    try:
        yield
    finally:
        _CHECKS.pop()


def checking() -> bool:
    """Whether a config made now checks its values (not inside `unchecked`)."""
    return _CHECKS[-1]


def _check_norm(section) -> None:
    if section.norm not in NORMS:
        raise ValueError(f"norm must be one of {', '.join(NORMS)}, got {section.norm!r}")


def _check_optimiser(section) -> None:
    """The optimiser settings the world model's and the actor-critic's sections share."""
    if section.optimizer not in OPTIMIZERS:
        raise ValueError(f"optimizer must be one of {', '.join(OPTIMIZERS)}, got {section.optimizer!r}")
    if section.warmup < 0:
        raise ValueError(f"warmup must be >= 0 updates, got {section.warmup}")


def episode_discount(episode_length: int) -> float:
    """γ from the episode length T in agent steps, as ELVIS's reference and TD-MPC2 derive it:
    clip(1 - 5/T, 0.95, 0.995) (0.99 for 500 steps)."""
    frac = episode_length / 5
    return float(min(max((frac - 1) / frac, 0.95), 0.995))


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """The replay and the schedule of updates on it (the `train` section of a run's config)."""

    replay_capacity: int = 1_000_000  # replay capacity in transitions (all envs together)
    batch_size: int = 16  # sequences per update
    seq_len: int = 64  # sequence length per update
    seed_steps: int = 5_000
    """agent steps (all envs) of uniform random actions before learning; with seed pretraining, up to
    the end of the chunk they end in (and until the replay holds a seq_len window), since the
    pretraining runs between chunks"""
    pretrain_updates: int = -1
    """updates on the seed data before the first policy action, right before the chunk after the seed
    phase (world model only for elvis/dreamerv3; -1 = seed_steps x the run's updates per agent step,
    the reference's seed pretraining; 0 = none)"""
    train_every: int = 1  # loop steps between update phases
    updates_per_train: int = 1  # gradient updates per update phase
    update_placement: str = "auto"
    """where update phases run: scan (inside the chunk's lax.scan, as docs/DESIGN.md, Data flow) | host
    (the chunk's due updates as top-level jitted calls right after it; XLA:CPU runs an update ~3x
    slower inside lax.scan) | auto (host on CPU, scan on GPU/TPU)"""
    warm_windows: bool = True
    """replay stores each step's posterior belief and replayed windows start from it (refreshed by
    every update, as the reference's update_latents_inplace); false: windows start from a zero belief"""

    def __post_init__(self):
        if not checking():
            return
        for name in ("batch_size", "seq_len", "train_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.updates_per_train < 0 or self.seed_steps < 0:
            raise ValueError("updates_per_train and seed_steps must be >= 0")
        if self.pretrain_updates < -1:
            raise ValueError(f"pretrain_updates must be >= -1 (-1 = automatic), got {self.pretrain_updates}")
        if self.update_placement not in ("auto", "scan", "host"):
            raise ValueError(f"update_placement must be auto, scan or host, got {self.update_placement!r}")

    def replay_ratio(self, num_envs: int) -> float:
        """Replayed sequence steps per agent env step."""
        return self.updates_per_train * self.batch_size * self.seq_len / (self.train_every * num_envs)

    def updates_per_step(self, num_envs: int) -> float:
        """Gradient updates per agent env step."""
        return self.updates_per_train / (self.train_every * num_envs)

    def pretrain_update_count(self, num_envs: int) -> int:
        """Seed pretraining updates: the explicit count, or seed_steps x updates per agent step."""
        if self.pretrain_updates >= 0 or self.updates_per_train == 0:
            return max(self.pretrain_updates, 0)
        return round(self.seed_steps * self.updates_per_train / (self.train_every * num_envs))


@dataclasses.dataclass(frozen=True)
class WorldModelConfig:
    """Sizes, loss weights and optimiser of the world model (the `wm` section of a run's config;
    the reference code's settings, DreamerV3 'S'-like sizes)."""

    FROM_TASK: ClassVar[frozenset] = frozenset({"action_size", "image_size"})  # set by the agent's build

    action_size: int = 1
    image_size: int = 64
    deter: int = 512  # GRU memory size D
    blocks: int = 1
    """the recurrent core: 1 = the reference's GRU (one input layer over [latent, action], one dense
    LayerNorm GRU); > 1 = DreamerV3's blockgru, its memory in this many blocks (input layers for the
    memory, the latent and the action, then a hidden and a gate layer with block-diagonal weights)"""
    stoch: int = 32  # categorical latents S
    classes: int = 32  # classes per latent C
    hidden: int = 512  # MLP width
    prior_layers: int = 1  # hidden layers of the prior's MLP (the reference 1; DreamerV3 2)
    depth: int = 32  # CNN base channels
    cnn: str = "strided"
    """the image encoder and decoder: strided (4 stride-2 4 x 4 convolutions to depth x 1, 2, 4, 8
    channels, transposed ones back) | dreamerv3 (DreamerV3's at its published DMC runs: 5 x 5
    convolutions to depth x 1, 2, 3, 4, 4, the first at stride 1; back from a first layer fed by the
    memory's blocks and the latent through 4 transposed ones and a stride-1 one, a sigmoid output)"""
    unimix: float = 0.01  # uniform mixture in the latent categoricals
    num_bins: int = 101  # two-hot bins for reward and value (symlog space)
    bin_limit: float = 10.0  # two-hot bins span [-limit, limit] in symlog space
    two_hot: str = "symlog"
    """where a reward or value sits between its two bins and its mean is taken: symlog (the
    reference's, TD-MPC2's) | raw (DreamerV3's symexp_twohot: a spread prediction is not biased low)"""
    kl_free: float = 1.0  # free nats per time step (summed over latents)
    dyn_scale: float = 1.0  # weight of the dynamics KL(sg(post) || prior) (reference 1.0; DreamerV3 0.5)
    rep_scale: float = 0.1  # weight of the representation KL(post || sg(prior))
    dtype: str = "float32"  # compute dtype: float32 | bfloat16 (params stay float32)
    norm: str = "layer"
    """the world model's layer norms: layer (LayerNorm) | rms (DreamerV3's RMSNorm, eps 1e-4); the
    reference's GRU (blocks 1) keeps its LayerNorm"""
    conv: str = "auto"
    """how the encoder's and decoder's convolutions run: xla (XLA's convolution) | matmul (one matrix
    product over gathered patches: per-seed weights stay dense kernels where XLA's convolution becomes
    a grouped one) | auto (matmul where runs are vmapped: --seeds, --sweep; xla in a lone one)"""
    unroll: int = 1
    """time steps per loop iteration in the world model's scans (filtering, imagination, the actor's
    proposals): the same numbers with fewer, larger loop bodies (a GPU latency lever)"""
    optimizer: str = "adam"  # adam (the reference's) | laprop (DreamerV3's: LaProp with adaptive gradient clipping)
    lr: float = 1e-4  # learning rate
    eps: float = 1e-8  # the optimiser's epsilon
    clip: float = 10.0  # adam: global-norm gradient clip; laprop: the AGC ratio (DreamerV3 0.3)
    warmup: int = 0  # updates over which the learning rate ramps up from 0 (0 = none; DreamerV3 1000)

    def __post_init__(self):
        if not checking():
            return
        _check_optimiser(self)
        if self.dtype not in ("float32", "bfloat16"):
            raise ValueError(f"dtype must be float32 or bfloat16, got {self.dtype!r}")
        for name in ("num_bins", "unroll", "blocks", "prior_layers"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.deter % self.blocks:
            raise ValueError(f"deter ({self.deter}) must be a multiple of blocks ({self.blocks})")
        if self.two_hot not in TWO_HOT_SPACES:
            raise ValueError(f"two_hot must be one of {', '.join(TWO_HOT_SPACES)}, got {self.two_hot!r}")
        _check_norm(self)
        if self.cnn not in CNN_FORMS:
            raise ValueError(f"cnn must be one of {', '.join(CNN_FORMS)}, got {self.cnn!r}")
        if self.cnn == "dreamerv3" and (4 * self.depth) % self.blocks:
            raise ValueError(
                f"cnn dreamerv3 splits its 4 x depth = {4 * self.depth} channels over blocks ({self.blocks})"
            )
        if self.conv not in CONV_FORMS:
            raise ValueError(f"conv must be one of {', '.join(CONV_FORMS)}, got {self.conv!r}")
        if self.image_size < 16 or self.image_size % 16:
            # The encoder halves the image 4 times and the decoder grows it back from image_size / 16.
            raise ValueError(f"the world model needs an image size that is a multiple of 16, got {self.image_size}")

    @property
    def feat_size(self) -> int:
        return self.deter + self.stoch * self.classes


@dataclasses.dataclass(frozen=True)
class ActorCriticConfig:
    """Imagination, the shared return, the actor and the critics (the `ac` section of a run's config;
    the reference code's settings, `elvis/d_config.yaml`)."""

    horizon: int = 16  # imagination horizon for actor-critic learning (the reference's imag_horizon)
    critics: int = 5  # critic ensemble size E (num_q)
    hidden: int = 256  # actor and critic MLP width (the reference's mlp_dim)
    layers: int = 2  # actor and critic MLP depth
    norm: str = "layer"  # the actor's and critics' layer norms: layer (LayerNorm) | rms (DreamerV3's RMSNorm)
    discount: float = 0.0
    """discount gamma (0 = from the episode length T as the reference: clip(1 - 5/T, 0.95, 0.995),
    0.99 for 500 agent steps)"""
    rho: float = 0.99  # per-imagined-step weight rho^t of the actor and critic losses
    lambda_mode: str = "ucb"  # ucb (UCB-gated lambda_t) | fixed (ablation and DreamerV3)
    lambda_fixed: float = 0.95  # lambda when lambda_mode is fixed
    lambda_schedule: str = "sigmoid"  # linear (paper equation) | sigmoid (reference code)
    lambda_min: float = 0.1  # smallest lambda_t (lam_min)
    lambda_max: float = 0.95  # largest lambda_t (gae_lambda)
    ucb_beta: float = 0.1  # UCB = mean + beta * std over critics (unc_sigma)
    ucb_after_return: float = 10.0
    """lambda_t is gated by the critics' relative spread until an eval's mean return exceeds this, then
    by UCB (the reference's ucb_auto_ep_return)"""
    norm_rate: float = 0.01  # EMA rate of the lambda gate's running scales (tau)
    actor_grad: str = "reinforce"
    """actor gradient: reinforce (log-prob times normalised advantage, the reference) | dynamics
    (backprop through the world model)"""
    entropy: float = 0.3  # actor entropy bonus (on advantages normalised by the return scale)
    min_std: float = 0.1  # the actor's smallest std
    max_std: float = 1.0  # the actor's largest std
    slow_critic_rate: float = 0.01  # EMA rate of the slow critics that regularise the critics
    slowreg: float = 1.0  # weight of the critics' regression towards the slow critics
    return_norm_rate: float = 0.01  # EMA rate of the return scale S (of G_0's P95 - P5, at least 1)
    repval: float = 0.0
    """weight of the critics' extra loss on replayed states: their λ-return along the replayed window
    from real rewards, bootstrapped with the imagined returns (DreamerV3's repval, 0.3; 0 = off, the
    reference's)"""
    repval_grad: bool = False
    """the replayed-state loss (repval) also trains the world model through the replayed posteriors
    (DreamerV3's replay_critic_grad; false = the critics alone)"""
    optimizer: str = "adam"  # adam (the reference's) | laprop (DreamerV3's), for the actor and the critics
    lr: float = 3e-5  # actor and critic learning rate
    eps: float = 1e-8  # the critics' optimiser epsilon
    actor_eps: float = 1e-5  # the actor's optimiser epsilon (the reference's)
    clip: float = 10.0
    """gradient clip of the actor and of the critics, each its own (adam: global norm; laprop: the AGC
    ratio)"""
    warmup: int = 0  # updates over which the learning rates ramp up from 0 (0 = none; DreamerV3 1000)

    def __post_init__(self):
        if not checking():
            return
        _check_optimiser(self)
        _check_norm(self)
        if self.lambda_mode not in ("ucb", "fixed"):
            raise ValueError(f"lambda_mode must be 'ucb' or 'fixed', got {self.lambda_mode!r}")
        if self.lambda_schedule not in ("linear", "sigmoid"):
            raise ValueError(f"lambda_schedule must be 'linear' or 'sigmoid', got {self.lambda_schedule!r}")
        if self.actor_grad not in ("reinforce", "dynamics"):
            raise ValueError(f"actor_grad must be 'reinforce' or 'dynamics', got {self.actor_grad!r}")
        if self.discount < 0 or self.discount >= 1:
            raise ValueError(f"discount must be in [0, 1) (0 = from the episode length), got {self.discount}")
        for name in ("horizon", "hidden"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.critics < 1:
            raise ValueError("critics must be >= 1")
        if not 0.0 <= self.lambda_min <= self.lambda_max <= 1.0:
            raise ValueError(f"need 0 <= lambda_min <= lambda_max <= 1, got {self.lambda_min}, {self.lambda_max}")

    def for_episodes(self, episode_length: int) -> ActorCriticConfig:
        """This config with a discount of 0 replaced by the episode-length heuristic."""
        return dataclasses.replace(self, discount=self.discount or episode_discount(episode_length))


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """GMM-MPPI over the world model (the `planner` section of a run's config; the paper's and the
    reference code's settings)."""

    enabled: bool = True  # act by planning; false: act with the actor alone, Dreamer-style
    horizon: int = 16  # planning horizon H
    modes: int = 10  # GMM modes M (1 = plain MPPI, the no-GMM ablation)
    samples: int = 64  # samples per mode K
    iterations: int = 6  # planner iterations L
    elites: int = 8  # elites per mode used in the weights (the reference code's; 0 = all K, the paper's)
    temperature: float = 0.5  # planner temperature tau
    delta: float = 1e-6  # delta in the weights' G / (G* + delta)
    eps: float = 1e-6  # added to each mode's variance
    min_std: float = 0.1  # smallest planner std
    max_std: float = 1.0  # largest planner std
    policy_samples_min: int = 6  # actor candidates in the first mode (the reference's num_pi_trajs)
    policy_samples_max: int = 58  # actor candidates in the last mode (spread linearly; reference: samples - 6)
    select: str = "mean"
    """action: mean (first action of the best mode's mean, the paper's) | gumbel (the reference code's: a
    Gumbel-max draw among every mode's elites, p ∝ exp(G - max G), and its first action)"""
    weights: str = "paper"
    """each mode's weights over its elites: paper (softmax((1/τ) G/(G* + δ)), G* the best of all modes) |
    reference (the reference code's softmax(τ G), τ = `temperature` as a multiplier)"""
    init: str = "blend"
    """each mode's starting mean: blend (the paper's α_m-blend of the actor's prior with the shifted warm
    start, uniform random at an episode's first plan) | shift (the reference code's: the shifted warm start
    with its last step 0, all zeros at an episode's first plan; the actor enters as candidates only)"""
    sample_latents: bool = False
    """roll candidates out on sampled latents (the reference code's) instead of the latents' mode, with
    which every candidate of a call sees the same imagined dynamics; one key per call either way"""
    top_k: int = 8  # best samples kept per step for the viewer
    uncertainty_bonus: float = 0.01
    """while training, the planner's score adds this x sum_t bonus_depth^t of the normalised gate signal
    (optimism where the critics disagree; the reference's unc_beta; 0 = off)"""
    bonus_depth: float = 0.97  # the bonus's per-step decay (the reference's gamma_depth)
    explore_std: float = -1.0
    """std of the Gaussian noise on the executed action while training (-1 = the chosen mode's planner
    std at its first step, the reference's; 0 = none)"""

    def __post_init__(self):
        if not checking():
            return
        for name in ("horizon", "modes", "samples", "iterations"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.temperature <= 0:
            raise ValueError("planner temperature must be > 0")
        if not 0 < self.min_std <= self.max_std:
            raise ValueError("need 0 < min_std <= max_std")
        for name, allowed in (
            ("select", ("mean", "gumbel")),
            ("weights", ("paper", "reference")),
            ("init", ("blend", "shift")),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {', '.join(allowed)}, got {getattr(self, name)!r}")
        if self.policy_samples_max > self.samples or self.policy_samples_min > self.policy_samples_max:
            raise ValueError(
                f"need policy_samples_min ({self.policy_samples_min}) <= policy_samples_max "
                f"({self.policy_samples_max}) <= samples ({self.samples})"
            )


@dataclasses.dataclass(frozen=True)
class TDMPC2Config:
    """TD-MPC2's published defaults (its `config.yaml`) where they apply to 64x64 pixels (the
    `tdmpc2` section of a run's config)."""

    FROM_TASK: ClassVar[frozenset] = frozenset({"action_size"})  # set by `make`

    action_size: int = 1
    frames: int = 3  # stacked frames per observation
    channels: int = 32  # encoder conv channels (latent = 4 * 4 * channels = 512)
    simnorm_dim: int = 8  # SimNorm group size
    hidden: int = 512  # MLP width
    num_q: int = 5  # Q heads
    num_bins: int = 101  # two-hot bins for reward and value
    vmax: float = 10.0  # bins span [-vmax, vmax] in symlog space
    horizon: int = 3  # model and planning horizon
    rho: float = 0.5  # temporal loss weight
    consistency_coef: float = 20.0  # weight of the latent consistency loss
    reward_coef: float = 0.1  # weight of the reward loss
    value_coef: float = 0.1  # weight of the value loss
    entropy_coef: float = 1e-4  # policy entropy bonus
    discount: float = 0.0  # discount (0 = TD-MPC2's heuristic from the episode length: 0.99 for 500 steps)
    tau: float = 0.01  # target-Q EMA rate
    lr: float = 3e-4  # Adam learning rate
    enc_lr_scale: float = 0.3  # the encoder's learning-rate factor
    grad_clip: float = 20.0  # global-norm gradient clip
    log_std_min: float = -10.0  # the policy's smallest log-std
    log_std_max: float = 2.0  # the policy's largest log-std
    shift_pad: int = 3  # random-shift augmentation while training (TD-MPC2: 64 // 21)
    num_samples: int = 512  # MPPI samples per step
    num_elites: int = 64  # MPPI elites
    num_pi_trajs: int = 24  # policy-prior trajectories among the samples
    iterations: int = 6  # MPPI iterations
    temperature: float = 0.5  # MPPI temperature
    min_std: float = 0.05  # smallest MPPI std
    max_std: float = 2.0  # largest MPPI std

    def __post_init__(self):
        if not checking():
            return
        if not 0 < self.num_elites <= self.num_samples or self.num_pi_trajs >= self.num_samples:
            raise ValueError("need 0 < num_elites <= num_samples and num_pi_trajs < num_samples")
        if self.horizon < 1 or self.frames < 1 or self.num_q < 2:
            raise ValueError("need horizon >= 1, frames >= 1, num_q >= 2")
        if self.discount < 0 or self.discount >= 1:
            raise ValueError(f"discount must be in [0, 1) (0 = from the episode length), got {self.discount}")

    @property
    def latent(self) -> int:
        return 4 * 4 * self.channels

    @property
    def seq_len(self) -> int:
        """Replay sequence length one training window needs: frames - 1 history + horizon + 1."""
        return self.frames + self.horizon
