"""The RSSM world model (DreamerV3-style) as pure functions of parameters.

Belief s_t = (h_t, z_t): h_t a LayerNorm-GRU memory [D], z_t S categorical variables of C classes
(one-hot, straight-through gradients, 1% uniform mix). Time loops are `lax.scan`s *outside* the
flax module (`observe`, `imagine`), so every function here is a plain jittable function of params.

Shapes: B batch, T time, D deter, S x C stoch, E embed, A action, F = D + S*C features.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from flax import linen as nn
from flax import struct

from elvis_mjx.config.sections import WorldModelConfig
from elvis_mjx.model.networks import (
    MLP,
    BlockGRU,
    Decoder,
    DreamerV3Decoder,
    Encoder,
    LayerNormGRU,
    TwoHot,
)
from elvis_mjx.shapes import expect


class Belief(struct.PyTreeNode):
    """deter [..., D], stoch [..., S, C] (one-hot sample), logits [..., S, C] (of its dist)."""

    deter: jax.Array
    stoch: jax.Array
    logits: jax.Array


def initial_belief(cfg: WorldModelConfig, batch_shape=()) -> Belief:
    z = jnp.zeros(tuple(batch_shape) + (cfg.stoch, cfg.classes), jnp.float32)
    return Belief(jnp.zeros(tuple(batch_shape) + (cfg.deter,), jnp.float32), z, z)


def features(b: Belief) -> jax.Array:
    """[..., F] = concat(h, flat z)."""
    return jnp.concatenate([b.deter, b.stoch.reshape(b.stoch.shape[:-2] + (-1,))], -1)


def _mix(cfg: WorldModelConfig, logits):
    probs = jax.nn.softmax(logits.astype(jnp.float32), -1)
    probs = (1 - cfg.unimix) * probs + cfg.unimix / cfg.classes
    return probs


def sample_stoch(cfg: WorldModelConfig, logits, key, mode: bool = False):
    """One-hot sample with straight-through gradients from the unimix categorical."""
    probs = _mix(cfg, logits)
    if mode:
        idx = jnp.argmax(probs, -1)
    else:
        idx = jax.random.categorical(key, jnp.log(probs), -1)
    onehot = jax.nn.one_hot(idx, cfg.classes, dtype=jnp.float32)
    return onehot + probs - jax.lax.stop_gradient(probs)


def kl_categorical(cfg: WorldModelConfig, lhs_logits, rhs_logits):
    """KL(lhs || rhs) summed over latents and classes: [...]."""
    p = _mix(cfg, lhs_logits)
    q = _mix(cfg, rhs_logits)
    return jnp.sum(p * (jnp.log(p) - jnp.log(q)), axis=(-2, -1))


class WorldModel(nn.Module):
    cfg: WorldModelConfig

    def setup(self):
        c, dt = self.cfg, jnp.dtype(self.cfg.dtype)
        self.encoder = Encoder(c.depth, dt, c.conv, c.cnn, c.norm)
        if c.cnn == "dreamerv3":
            self.decoder = DreamerV3Decoder(c.depth, c.image_size, c.deter, c.hidden, c.blocks, dt, c.conv, c.norm)
        else:
            self.decoder = Decoder(c.depth, c.image_size, dt, c.conv, c.norm)
        if c.blocks > 1:
            self.core = BlockGRU(c.deter, c.hidden, c.blocks, dt, c.norm)
        else:  # the reference's GRU keeps its LayerNorm
            self.img_in = MLP(c.hidden, 1, dtype=dt, norm=c.norm)
            self.gru = LayerNormGRU(c.deter, dt)
        self.prior_net = MLP(c.hidden, c.prior_layers, c.stoch * c.classes, dtype=dt, norm=c.norm)
        self.post_net = MLP(c.hidden, 1, c.stoch * c.classes, dtype=dt, norm=c.norm)
        self.reward_net = MLP(c.hidden, 1, c.num_bins, dtype=dt, out_scale=0.0, norm=c.norm)
        self.cont_net = MLP(c.hidden, 1, 1, dtype=dt, norm=c.norm)

    def embed(self, obs):
        return self.encoder(obs)

    def img_step(self, belief: Belief, action, key, mode: bool = False) -> Belief:
        c = self.cfg
        stoch = belief.stoch.reshape(belief.stoch.shape[:-2] + (-1,))
        action = action.astype(jnp.float32)
        if c.blocks > 1:
            h = self.core(belief.deter, stoch, action)
        else:
            h = self.gru(self.img_in(jnp.concatenate([stoch, action], -1)), belief.deter)
        logits = self.prior_net(h).reshape(h.shape[:-1] + (c.stoch, c.classes))
        return Belief(h, sample_stoch(c, logits, key, mode), logits)

    def obs_step(self, belief: Belief, action, embed, key) -> tuple[Belief, Belief]:
        """(posterior, prior) after `action` with the observation embedding `embed`."""
        c = self.cfg
        k_prior, k_post = jax.random.split(key)
        prior = self.img_step(belief, action, k_prior)
        logits = self.post_net(jnp.concatenate([prior.deter, embed], -1))
        logits = logits.reshape(prior.deter.shape[:-1] + (c.stoch, c.classes))
        return Belief(prior.deter, sample_stoch(c, logits, k_post), logits), prior

    def decode(self, feat):
        return self.decoder(feat)

    def reward_logits(self, feat):
        return self.reward_net(feat)

    def cont_logit(self, feat):
        return self.cont_net(feat)[..., 0]

    def init_all(self, obs, action, key):
        """Touches every submodule once (for `init`)."""
        b = initial_belief(self.cfg, obs.shape[:-3])
        post, _ = self.obs_step(b, action, self.embed(obs), key)
        f = features(post)
        return self.decode(f), self.reward_logits(f), self.cont_logit(f)


def init_world_model(cfg: WorldModelConfig, key):
    model = WorldModel(cfg)
    obs = jnp.zeros((1, cfg.image_size, cfg.image_size, 3), jnp.uint8)
    act = jnp.zeros((1, cfg.action_size))
    params = model.init(key, obs, act, key, method=WorldModel.init_all)
    return model, params


def observe(model: WorldModel, params, embeds, actions, is_first, belief0: Belief, key):
    """Posterior filtering over a sequence (time-major).

    embeds [T, B, E]; actions [T, B, A] where actions[t] is the action taken *before* obs t;
    is_first [T, B] resets belief and action to zero at episode starts.
    Returns (posteriors Belief [T, B], priors Belief [T, B]).
    """
    cfg = model.cfg

    def step(belief, x):
        emb, act, first, k = x
        keep = ~first
        belief = where_rows(keep, belief, initial_belief(cfg, first.shape))
        act = jnp.where(keep[:, None], act, 0.0)
        post, prior = model.apply(params, belief, act, emb, k, method=WorldModel.obs_step)
        return post, (post, prior)

    keys = jax.random.split(key, embeds.shape[0])
    _, (posts, priors) = jax.lax.scan(step, belief0, (embeds, actions, is_first, keys), unroll=cfg.unroll)
    return posts, priors


def imagine_actions(model: WorldModel, params, belief0: Belief, actions, key, mode=False):
    """Prior rollout along given actions [H, N, A] from belief0 [N]; returns Belief [H+1, N]."""

    def step(b, x):
        a, k = x
        nb = model.apply(params, b, a, k, mode, method=WorldModel.img_step)
        return nb, nb

    keys = jax.random.split(key, actions.shape[0])
    _, traj = jax.lax.scan(step, belief0, (actions, keys), unroll=model.cfg.unroll)
    return jax.tree.map(lambda a, b: jnp.concatenate([a[None], b], 0), belief0, traj)


def stored_belief(cfg: WorldModelConfig, deter, stoch_idx) -> Belief:
    """A Belief from its replay form: deter [..., D] (any float dtype), stoch_idx [..., S] class
    indices (the one-hot sample). Its logits are not stored: only deter and stoch enter a step."""
    stoch = jax.nn.one_hot(stoch_idx.astype(jnp.int32), cfg.classes, dtype=jnp.float32)
    return Belief(deter.astype(jnp.float32), stoch, jnp.zeros_like(stoch))


def where_rows(mask, a, b):
    """Leaf by leaf over two pytrees with a leading [B] axis: row i of `a` where mask[i] (bool [B]),
    else row i of `b`."""
    return jax.tree.map(lambda x, y: jnp.where(mask.reshape(mask.shape + (1,) * (x.ndim - 1)), x, y), a, b)


def check_batch(cfg: WorldModelConfig, batch) -> dict[str, int]:
    """ValueError at trace time unless the batch's arrays are [B, T, ...] of one B and T with this
    world model's image and action sizes (and its belief sizes when it carries beliefs)."""
    s = cfg.image_size
    dims = expect("batch.obs", batch.obs, ("B", "T", s, s, 3))
    expect("batch.action", batch.action, ("B", "T", cfg.action_size), dims)
    for name in ("reward", "cont", "is_first"):
        expect(f"batch.{name}", getattr(batch, name), ("B", "T"), dims)
    if batch.belief_deter is not None:
        expect("batch.belief_deter", batch.belief_deter, ("B", "T", cfg.deter), dims)
        expect("batch.belief_stoch", batch.belief_stoch, ("B", "T", cfg.stoch), dims)
    return dims


def world_model_loss(model: WorldModel, params, batch, key):
    """ELBO terms on a batch of sequences (batch-major in, time-major inside).

    batch: replay.Step [B, T, ...] (obs, the action taken before obs t, the reward received on
    arriving at it, cont, is_first). With its stored beliefs (belief_deter [B, T, D], belief_stoch
    [B, T, S]: the posterior before obs t) the window starts from its first row's stored belief
    instead of a zero belief (the reference's warm windows; a window starting an episode is reset
    either way).
    Returns (scalar loss, (metrics dict, posteriors Belief [T, B])).
    """
    cfg = model.cfg
    check_batch(cfg, batch)
    two_hot = TwoHot(cfg.num_bins, cfg.bin_limit, cfg.two_hot)
    tm = lambda x: jnp.swapaxes(x, 0, 1)
    obs = tm(batch.obs)
    with jax.named_scope("encoder"):  # named scopes label the ops in profiles (bench/profile_update.py)
        embeds = model.apply(params, obs, method=WorldModel.embed)
    (b,) = obs.shape[1:2]
    if batch.belief_deter is not None:
        belief0 = stored_belief(cfg, batch.belief_deter[:, 0], batch.belief_stoch[:, 0])
    else:
        belief0 = initial_belief(cfg, (b,))
    with jax.named_scope("observe"):
        posts, priors = observe(model, params, embeds, tm(batch.action), tm(batch.is_first), belief0, key)
    feat = features(posts)
    with jax.named_scope("decoder"):
        recon = model.apply(params, feat, method=WorldModel.decode)
    target = obs.astype(jnp.float32) / 255.0 - 0.5
    recon_loss = jnp.sum((recon - target) ** 2, axis=(-3, -2, -1))
    reward_loss = two_hot.loss(model.apply(params, feat, method=WorldModel.reward_logits), tm(batch.reward))
    cont_logit = model.apply(params, feat, method=WorldModel.cont_logit)
    cont = tm(batch.cont)
    cont_loss = optax.sigmoid_binary_cross_entropy(cont_logit, cont)
    sg = jax.lax.stop_gradient
    kl_dyn = kl_categorical(cfg, sg(posts.logits), priors.logits)
    kl_rep = kl_categorical(cfg, posts.logits, sg(priors.logits))
    # Free bits: below the floor a KL term is constant, so it passes no gradient.
    dyn_loss = jnp.maximum(kl_dyn, cfg.kl_free)
    rep_loss = jnp.maximum(kl_rep, cfg.kl_free)
    loss = recon_loss + reward_loss + cont_loss + cfg.dyn_scale * dyn_loss + cfg.rep_scale * rep_loss
    metrics = {
        "loss/image": recon_loss.mean(),
        "loss/reward": reward_loss.mean(),
        "loss/cont": cont_loss.mean(),
        "loss/kl_dyn": kl_dyn.mean(),
        "loss/kl_rep": kl_rep.mean(),
        "loss/world_model": loss.mean(),
    }
    return loss.mean(), (metrics, posts)
