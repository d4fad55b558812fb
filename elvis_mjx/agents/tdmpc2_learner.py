"""TD-MPC2's learner and planner (Hansen et al., 2024) in JAX: the implementation of the `tdmpc2` agent.

    agent = build(cfg, task)              # the loop's contract (agents.base), from the run's config
    agent = make_tdmpc2(cfg)              # TDMPC2Config: the agent's own parts
    state = agent.init(key)               # agent.AgentState (params {"model", "target_q"})
    state, metrics, _ = agent.update(state, batch, key)   # batch: a replay sequence, see `windows`
    action, act_state, info = agent.act(state, act_state, obs, is_first, key, explore)

Model: a conv encoder of the last `frames` 64x64 frames (stacked on channels) into a SimNorm
latent z; latent dynamics d(z, a) (SimNorm), reward R(z, a) and `num_q` action-value heads Q(z, a)
(two-hot over symlog bins), and a squashed-Gaussian policy prior π(z). No decoder, no recurrent
memory. Losses (per TD-MPC2, weights ρ^t over the model horizon): latent consistency
||d(z_t, a_t) - sg(enc(o_{t+1}))||², reward CE, value CE towards r_t + γ min of two random target
Q heads at (z_{t+1}, π(z_{t+1})); the policy maximises the average of two random Q heads, divided
by a running 5..95-percentile scale, plus an entropy bonus.

Planning (`plan`): MPPI over `horizon` steps with `num_samples` candidates of which `num_pi_trajs`
come from the policy prior, `num_elites` elites, `iterations` iterations, softmax weights
exp(temperature (G - max G)), std clamped to [min_std, max_std], warm start from the shifted
previous mean; the executed action is an elite drawn with those weights (Gumbel-max), plus its
first-step std as noise while training. G = Σ_t γ^t R(z_t, a_t) + γ^H Q_avg(z_H, π(z_H)).

Differences from the published agent are listed in docs/RESULTS.md ("Baselines").

Shapes: B batch (envs), H horizon, A action, L latent, N samples, Q heads, F frames.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import optax
from flax import linen as nn
from flax import struct

from elvis_mjx.agents.base import Agent, AgentState, guarded_step, nonfinite_parts
from elvis_mjx.config.sections import TDMPC2Config, episode_discount
from elvis_mjx.model import returns
from elvis_mjx.model.networks import TwoHot, ensemble
from elvis_mjx.replay_buffer import Step

if TYPE_CHECKING:  # the run's config nests this module's TDMPC2Config
    from elvis_mjx.config import Config


def simnorm(x, dim: int):
    """Softmax over consecutive groups of `dim` features (TD-MPC2's simplicial normalisation)."""
    shape = x.shape
    return jax.nn.softmax(x.reshape(shape[:-1] + (-1, dim)), -1).reshape(shape)


class _MLP(nn.Module):
    """TD-MPC2's mlp: (Dense -> LayerNorm -> Mish) x 2 hidden layers, then Dense, or with SimNorm as
    its output activation Dense -> LayerNorm -> SimNorm (TD-MPC2's NormedLinear(act=SimNorm)): without
    that LayerNorm the small initial logits make every SimNorm group nearly uniform."""

    hidden: int
    out: int
    simnorm_dim: int = 0  # > 0: SimNorm the output (latent dynamics)
    zero_out: bool = False

    @nn.compact
    def __call__(self, x):
        for _ in range(2):
            x = jax.nn.mish(nn.LayerNorm()(nn.Dense(self.hidden)(x)))
        init = nn.initializers.zeros if self.zero_out else nn.initializers.lecun_normal()
        x = nn.Dense(self.out, kernel_init=init)(x)
        return simnorm(nn.LayerNorm()(x), self.simnorm_dim) if self.simnorm_dim else x


class Encoder(nn.Module):
    """uint8 [..., 64, 64, 3F] -> SimNorm latent [..., 512] (TD-MPC2's 4-layer ReLU conv stack)."""

    channels: int
    simnorm_dim: int

    @nn.compact
    def __call__(self, obs):
        lead = obs.shape[:-3]
        x = obs.reshape((-1,) + obs.shape[-3:]).astype(jnp.float32) / 255.0 - 0.5
        for k, s in ((7, 2), (5, 2), (3, 2), (3, 1)):
            x = nn.Conv(self.channels, (k, k), strides=s, padding="VALID")(x)
            if (k, s) != (3, 1):
                x = nn.relu(x)
        return simnorm(x.reshape(lead + (-1,)), self.simnorm_dim)


class Model(nn.Module):
    cfg: TDMPC2Config

    def setup(self):
        c = self.cfg
        self.encoder = Encoder(c.channels, c.simnorm_dim)
        self.dynamics = _MLP(c.hidden, c.latent, simnorm_dim=c.simnorm_dim)
        self.reward_net = _MLP(c.hidden, c.num_bins, zero_out=True)
        self.policy = _MLP(c.hidden, 2 * c.action_size)
        self.qs = ensemble(_MLP, c.num_q)(c.hidden, c.num_bins, zero_out=True)

    def encode(self, obs):
        return self.encoder(obs)

    def next(self, z, a):
        return self.dynamics(jnp.concatenate([z, a], -1))

    def reward(self, z, a):
        return self.reward_net(jnp.concatenate([z, a], -1))

    def q(self, z, a):
        """Two-hot logits of every head [Q, ..., bins]."""
        return self.qs(jnp.concatenate([z, a], -1))

    def pi(self, z, key):
        """(action [..., A] sampled, scaled entropy [...]) of the squashed Gaussian."""
        c = self.cfg
        mu, log_std = jnp.split(self.policy(z), 2, -1)
        log_std = c.log_std_min + 0.5 * (c.log_std_max - c.log_std_min) * (jnp.tanh(log_std) + 1)
        eps = jax.random.normal(key, mu.shape)
        pre = mu + eps * jnp.exp(log_std)
        # log-prob of the pre-squash Gaussian, then the tanh change of variables.
        log_prob = jnp.sum(-0.5 * eps**2 - log_std - 0.5 * jnp.log(2 * jnp.pi), -1)
        a = jnp.tanh(pre)
        log_prob = log_prob - jnp.sum(jnp.log(jax.nn.relu(1 - a**2) + 1e-6), -1)
        entropy = -log_prob * c.action_size  # TD-MPC2 scales the entropy by the action dims
        return a, entropy

    def init_all(self, obs, a, key):
        z = self.encode(obs)
        return self.next(z, a), self.reward(z, a), self.q(z, a), self.pi(z, key)


def random_shift(obs, key, pad: int):
    """DrQ's random shift: replicate-pad by `pad`, crop back at a random offset. obs [B, H, W, C]."""
    b, h, w, _ = obs.shape
    padded = jnp.pad(obs, ((0, 0), (pad, pad), (pad, pad), (0, 0)), mode="edge")
    offs = jax.random.randint(key, (b, 2), 0, 2 * pad + 1)
    crop = lambda img, o: jax.lax.dynamic_slice(img, (o[0], o[1], 0), (h, w, img.shape[-1]))
    return jax.vmap(crop)(padded, offs)


def stack_frames(obs, is_first, frames: int):
    """Frame stacks along a sequence: obs uint8 [B, T, H, W, 3], is_first [B, T] ->
    [B, T - frames + 1, H, W, 3 * frames], stack i ending at frame i + frames - 1, oldest first.
    Frames from before an episode start are replaced by that episode's first frame, as `act` does."""
    out = []
    for end in range(frames - 1, obs.shape[1]):
        cur, crossed, stack = obs[:, end], jnp.zeros(obs.shape[:1], bool), [obs[:, end]]
        for j in range(end - 1, end - frames, -1):
            crossed = crossed | is_first[:, j + 1]  # frame j belongs to an earlier episode
            cur = jnp.where(crossed[:, None, None, None], cur, obs[:, j])
            stack.insert(0, cur)
        out.append(jnp.concatenate(stack, -1))
    return jnp.stack(out, 1)


class Window(struct.PyTreeNode):
    """TD-MPC2's time-major training window of H transitions: obs [H+1, B, S, S, 3F] (F stacked
    frames), action [H, B, A], reward [H, B], cont [H, B], valid [H, B] (0 from the first transition
    that crosses an episode start)."""

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    cont: jax.Array
    valid: jax.Array


def windows(batch, cfg: TDMPC2Config) -> Window:
    """A replay batch (replay.Step [B, cfg.seq_len, ...]) -> its training Window."""
    f = cfg.frames
    obs = stack_frames(batch.obs, batch.is_first, f)  # [B, H+1, ...]
    first = batch.is_first[:, f:]  # transition t lands on frame f - 1 + t + 1
    valid = jnp.cumprod(1.0 - first.astype(jnp.float32), axis=1)
    tm = lambda x: jnp.swapaxes(x, 0, 1)
    return Window(
        obs=tm(obs),
        action=tm(batch.action[:, f:]),
        reward=tm(batch.reward[:, f:]),
        cont=tm(batch.cont[:, f:]),
        valid=tm(valid),
    )


def _two_random_heads(q_logits, two_hot: TwoHot, key):
    """Values of two distinct random heads [2, ...] from all heads' logits [Q, ..., bins]."""
    idx = jax.random.choice(key, q_logits.shape[0], (2,), replace=False)
    return two_hot.mean(q_logits[idx])


def model_loss(model: Model, params, target_q, batch: Window, key, cfg: TDMPC2Config):
    """TD-MPC2's world-model + value loss on a window from `windows`. Returns (loss, (metrics, zs))."""
    two_hot = TwoHot(cfg.num_bins, cfg.vmax)
    h = cfg.horizon
    k_aug, k_pi, k_q = jax.random.split(key, 3)
    obs = batch.obs
    t1, b = obs.shape[:2]
    flat = obs.reshape((t1 * b,) + obs.shape[2:])
    if cfg.shift_pad:
        flat = random_shift(flat, k_aug, cfg.shift_pad)
    z_all = model.apply(params, flat, method=Model.encode).reshape(t1, b, -1)
    next_z = jax.lax.stop_gradient(z_all[1:])
    # TD targets: r + γ min of two random target heads at (z', π(z')) (no gradient).
    pi_next, _ = model.apply(params, next_z, k_pi, method=Model.pi)
    q_next = model.apply({"params": {**params["params"], "qs": target_q}}, next_z, pi_next, method=Model.q)
    v_next = jnp.min(_two_random_heads(q_next, two_hot, k_q), 0)
    td = jax.lax.stop_gradient(batch.reward + cfg.discount * batch.cont * v_next)

    def roll(z, x):
        a, target = x
        z_next = model.apply(params, z, a, method=Model.next)
        return z_next, (z, jnp.mean((z_next - target) ** 2, -1))

    _, (zs, cons) = jax.lax.scan(roll, z_all[0], (batch.action, next_z))
    w = (cfg.rho ** jnp.arange(h))[:, None] * batch.valid  # [H, B]
    r_logits = model.apply(params, zs, batch.action, method=Model.reward)
    q_logits = model.apply(params, zs, batch.action, method=Model.q)
    consistency = jnp.sum(w * cons, 0).mean() / h
    reward_loss = jnp.sum(w * two_hot.loss(r_logits, batch.reward), 0).mean() / h
    value_loss = jnp.sum(w[None] * two_hot.loss(q_logits, td[None]), (0, 1)).mean() / (h * cfg.num_q)
    loss = cfg.consistency_coef * consistency + cfg.reward_coef * reward_loss + cfg.value_coef * value_loss
    metrics = {
        "loss/consistency": consistency,
        "loss/reward": reward_loss,
        "loss/value": value_loss,
        "loss/world_model": loss,
        # Collapse watch: a consistency loss near 0 means little unless this spread is far above it.
        "train/latent_spread": jnp.mean(jnp.var(next_z.reshape(-1, next_z.shape[-1]), 0)),
    }
    return loss, (metrics, jax.lax.stop_gradient(zs))


def policy_loss(model: Model, policy_params, params, zs, valid, scale: returns.NormState, key, cfg: TDMPC2Config):
    """-(Q_avg / scale + entropy_coef * entropy), ρ^t-weighted; zs [H, B, L]. Returns (loss, (metrics, scale))."""
    two_hot = TwoHot(cfg.num_bins, cfg.vmax)
    k_pi, k_q = jax.random.split(key)
    p = {"params": {**params["params"], "policy": policy_params}}
    a, entropy = model.apply(p, zs, k_pi, method=Model.pi)
    q = jnp.mean(_two_random_heads(model.apply(jax.lax.stop_gradient(params), zs, a, method=Model.q), two_hot, k_q), 0)
    scale = returns.update_norm(scale, q[0])
    s = jax.lax.stop_gradient(jnp.maximum(scale.high - scale.low, 1.0))
    w = (cfg.rho ** jnp.arange(zs.shape[0]))[:, None] * valid
    loss = -jnp.mean(jnp.sum(w * (cfg.entropy_coef * entropy + q / s), 0)) / zs.shape[0]
    metrics = {"loss/actor": loss, "train/actor_entropy": jnp.mean(entropy), "train/return_scale": s}
    return loss, (metrics, scale)


class TDMPC2ActState(struct.PyTreeNode):
    """Per-env acting state: the frame stack [B, 64, 64, 3F], the previous plan's mean [B, H, A]
    (zeros until the first plan, so the warm start needs no flag), the last action [B, A]."""

    frames: jax.Array
    mean: jax.Array
    prev_action: jax.Array


def mppi(value_fn: Callable, pi_actions, mean0, initialised, key, cfg: TDMPC2Config, explore: bool):
    """TD-MPC2's MPPI for ONE env on any `value_fn(actions [N, H, A], key) -> G [N]`.

    pi_actions [num_pi_trajs, H, A]: policy-prior candidates kept in every iteration; mean0 [H, A]:
    the previous step's mean (shifted here when `initialised`). Returns (action [A], mean [H, A],
    std [H, A])."""
    h, a_dim = mean0.shape
    n_noise = cfg.num_samples - pi_actions.shape[0]
    k_loop, k_sel, k_noise = jax.random.split(key, 3)
    warm = jnp.concatenate([mean0[1:], jnp.zeros((1, a_dim))], 0)
    mean = jnp.where(initialised, warm, 0.0)
    std = jnp.full((h, a_dim), cfg.max_std)

    def iteration(carry, k):
        mean, std, _, _ = carry
        k_s, k_v = jax.random.split(k)
        noise = jax.random.normal(k_s, (n_noise, h, a_dim))
        actions = jnp.concatenate([pi_actions, jnp.clip(mean + std * noise, -1, 1)], 0)
        g = value_fn(actions, k_v)  # the key re-draws the two Q heads, as TD-MPC2 does per call
        g = jnp.where(jnp.isfinite(g), g, -jnp.inf)
        elite_g, idx = jax.lax.top_k(g, cfg.num_elites)
        elites = actions[idx]
        score = jax.nn.softmax(cfg.temperature * (elite_g - elite_g[0]))
        mean = jnp.einsum("e,eha->ha", score, elites)
        std = jnp.sqrt(jnp.einsum("e,eha->ha", score, (elites - mean) ** 2))
        return (mean, jnp.clip(std, cfg.min_std, cfg.max_std), elites, score), None

    init = (mean, std, jnp.zeros((cfg.num_elites, h, a_dim)), jnp.zeros(cfg.num_elites))
    (mean, std, elites, score), _ = jax.lax.scan(iteration, init, jax.random.split(k_loop, cfg.iterations))
    # Execute an elite's first action, drawn with the final weights (Gumbel-max).
    pick = jnp.argmax(jnp.log(score + 1e-20) + jax.random.gumbel(k_sel, score.shape))
    action = elites[pick, 0]
    if explore:
        action = action + std[0] * jax.random.normal(k_noise, action.shape)
    return jnp.clip(action, -1.0, 1.0), mean, std


def plan(model: Model, params, z, mean0, initialised, key, cfg: TDMPC2Config, explore: bool):
    """`mppi` on the model from latent z [L] of one env. Returns (action [A], mean [H, A], info)."""
    two_hot = TwoHot(cfg.num_bins, cfg.vmax)
    k_pi, k_mppi, k_info = jax.random.split(key, 3)

    def value(actions, k):
        """G = sum_t γ^t R(z_t, a_t) + γ^H Q_avg(z_H, π(z_H)) of action sequences [N, H, A]."""

        def step(carry, a):
            zz, disc, g = carry
            r = two_hot.mean(model.apply(params, zz, a, method=Model.reward))
            return (model.apply(params, zz, a, method=Model.next), disc * cfg.discount, g + disc * r), None

        zn = jnp.broadcast_to(z, (actions.shape[0], z.shape[-1]))
        carry0 = (zn, jnp.ones(()), jnp.zeros(actions.shape[0]))
        (zh, disc, g), _ = jax.lax.scan(step, carry0, jnp.swapaxes(actions, 0, 1))
        k1, k2 = jax.random.split(k)
        a_h, _ = model.apply(params, zh, k1, method=Model.pi)
        q = jnp.mean(_two_random_heads(model.apply(params, zh, a_h, method=Model.q), two_hot, k2), 0)
        return g + disc * q

    def pi_step(zz, k):
        a, _ = model.apply(params, zz, k, method=Model.pi)
        return model.apply(params, zz, a, method=Model.next), a

    z_pi = jnp.broadcast_to(z, (cfg.num_pi_trajs, z.shape[-1]))
    _, pi_actions = jax.lax.scan(pi_step, z_pi, jax.random.split(k_pi, cfg.horizon))
    action, mean, std = mppi(value, jnp.swapaxes(pi_actions, 0, 1), mean0, initialised, k_mppi, cfg, explore)
    info = {"mean": mean[None], "std": std[None], "mode_scores": value(mean[None], k_info), "best_mode": jnp.int32(0)}
    return action, mean, info


@dataclasses.dataclass(frozen=True)
class TDMPC2Agent:
    cfg: TDMPC2Config
    model: Model
    optim: optax.GradientTransformation
    pi_optim: optax.GradientTransformation
    init: Callable
    update: Callable  # (state, batch, key) -> (state, metrics, None)
    pretrain: Callable  # the seed-data pretraining update (TD-MPC2: the same as update)
    init_act_state: Callable
    act: Callable


def full_params(params: dict[str, Any]) -> dict[str, Any]:
    """An AgentState's params {model, policy, target_q} -> the flax variables every Model method takes."""
    return {"params": {**params["model"]["params"], "policy": params["policy"]}}


def make_optims(cfg: TDMPC2Config) -> tuple[optax.GradientTransformation, optax.GradientTransformation]:
    """(model optimiser, policy optimiser): Adam with the encoder's learning rate scaled down
    (TD-MPC2's enc_lr_scale) and a global-norm clip; the policy's Adam with eps 1e-5."""
    labels = lambda p: jax.tree_util.tree_map_with_path(
        lambda path, _: "enc" if any(getattr(k, "key", None) == "encoder" for k in path) else "rest", p
    )
    optim = optax.chain(
        optax.clip_by_global_norm(cfg.grad_clip),
        optax.multi_transform(
            {"enc": optax.adam(cfg.lr * cfg.enc_lr_scale), "rest": optax.adam(cfg.lr)},
            labels,
        ),
    )
    pi_optim = optax.chain(optax.clip_by_global_norm(cfg.grad_clip), optax.adam(cfg.lr, eps=1e-5))
    return optim, pi_optim


def make_update(model: Model, optim, pi_optim, cfg: TDMPC2Config) -> Callable:
    """update(state, batch replay.Step [B, cfg.seq_len], key) -> (state, metrics, None): the model
    (encoder, dynamics, reward, Q heads) on its loss, then the policy on the model's latents, the
    target Q heads' EMA; no latents to store."""

    def update(
        state: AgentState[returns.NormState], batch: Step, key
    ) -> tuple[AgentState[returns.NormState], dict, None]:
        k_m, k_p = jax.random.split(key)
        w = windows(batch, cfg)
        params = state.params

        def m_loss(mp):
            return model_loss(model, full_params({**params, "model": mp}), params["target_q"], w, k_m, cfg)

        (loss, (metrics, zs)), grads = jax.value_and_grad(m_loss, has_aux=True)(params["model"])
        (p_loss, (p_metrics, scale)), p_grads = jax.value_and_grad(
            lambda pp: policy_loss(model, pp, full_params(params), zs, w.valid, state.norms, k_p, cfg), has_aux=True
        )(params["policy"])
        upd, new_m_opt = optim.update(grads, state.opt["model"], params["model"])
        new_model = optax.apply_updates(params["model"], upd)
        p_upd, new_p_opt = pi_optim.update(p_grads, state.opt["policy"], params["policy"])
        new_policy = optax.apply_updates(params["policy"], p_upd)
        new_target = jax.tree.map(
            lambda t, q: (1 - cfg.tau) * t + cfg.tau * q, params["target_q"], new_model["params"]["qs"]
        )
        new_params = {"model": new_model, "policy": new_policy, "target_q": new_target}
        new_opt = {"model": new_m_opt, "policy": new_p_opt}
        new_state, finite = guarded_step(state, (grads, p_grads), loss + p_loss, new_params, new_opt, scale)
        metrics = {**metrics, **p_metrics, "train/update_skipped": (~finite).astype(jnp.float32)}
        # Which part went non-finite: the model (encoder, dynamics, reward and Q heads: "wm") or the
        # policy ("actor").
        metrics.update(nonfinite_parts({"wm": grads, "actor": p_grads}, {"wm": loss, "actor": p_loss}, ("wm", "actor")))
        metrics["train/grad_norm_wm"] = optax.tree.norm(grads)
        return new_state, metrics, None

    return update


def make_tdmpc2(cfg: TDMPC2Config) -> TDMPC2Agent:
    model = Model(cfg)
    optim, pi_optim = make_optims(cfg)

    def init(key) -> AgentState[returns.NormState]:
        k_p, k_pi = jax.random.split(key)
        obs = jnp.zeros((1, 64, 64, 3 * cfg.frames), jnp.uint8)
        params = model.init(k_p, obs, jnp.zeros((1, cfg.action_size)), k_pi, method=Model.init_all)
        model_params = {"params": {k: v for k, v in params["params"].items() if k != "policy"}}
        all_params = {
            "model": model_params,
            "policy": params["params"]["policy"],
            "target_q": jax.tree.map(jnp.copy, params["params"]["qs"]),
        }
        opt = {"model": optim.init(model_params), "policy": pi_optim.init(all_params["policy"])}
        return AgentState(all_params, opt, returns.NormState.create(), jnp.int32(0), jnp.int32(0))

    def init_act_state(num_envs: int) -> TDMPC2ActState:
        return TDMPC2ActState(
            frames=jnp.zeros((num_envs, 64, 64, 3 * cfg.frames), jnp.uint8),
            mean=jnp.zeros((num_envs, cfg.horizon, cfg.action_size)),
            prev_action=jnp.zeros((num_envs, cfg.action_size)),
        )

    def act(state: AgentState, a_state: TDMPC2ActState, obs, is_first, key, explore: bool):
        """One planning step for all envs. obs [B, 64, 64, 3] uint8, is_first [B]."""
        first = is_first[:, None, None, None]
        rolled = jnp.concatenate([a_state.frames[..., 3:], obs], -1)
        frames = jnp.where(first, jnp.tile(obs, (1, 1, 1, cfg.frames)), rolled)
        params = full_params(state.params)
        z = model.apply(params, frames, method=Model.encode)
        keys = jax.random.split(key, obs.shape[0])
        # A new episode plans from scratch; otherwise warm-start from the last plan (zeros at first).
        action, mean, info = jax.vmap(lambda zi, m, i, k: plan(model, params, zi, m, i, k, cfg, explore))(
            z, a_state.mean, ~is_first, keys
        )
        return action, TDMPC2ActState(frames, mean, action), info

    update = make_update(model, optim, pi_optim, cfg)
    # TD-MPC2 pretrains on its seed data with ordinary updates.
    return TDMPC2Agent(cfg, model, optim, pi_optim, init, update, update, init_act_state, act)


def build(cfg: Config, task) -> Agent:
    """TD-MPC2 on the run's task. Its updates take windows of horizon + 1 steps, so it samples as
    many of them as cover the replayed steps of ELVIS's batch_size x seq_len."""
    own = cfg.tdmpc2
    shape = tuple(task.observation_shape)
    if shape != (64, 64, 3):
        # Its conv stack (unpadded 7/5/3/3 kernels) is sized for 64 x 64 frames, as TD-MPC2's own.
        raise ValueError(f"tdmpc2 needs 64x64 pixel frames, got {shape} (leave env.image_size at 0)")
    td = make_tdmpc2(
        dataclasses.replace(
            own, action_size=task.action_size, discount=own.discount or episode_discount(task.episode_length)
        )
    )
    c = td.cfg
    return Agent(
        init=td.init,
        update=td.update,
        pretrain=td.pretrain,
        init_act_state=td.init_act_state,
        act=td.act,
        report=lambda st, a_st, info, key: {},  # no decoder: nothing to show but the observations
        note_eval=lambda st, mean_return: st,
        batch_size=max(1, cfg.train.batch_size * cfg.train.seq_len // (c.horizon + 1)),
        seq_len=c.seq_len,
        latent=None,
        plans=True,
        parts=td,
    )
