"""Acting: posterior belief update, then GMM-MPPI over the world model (or the actor alone).

    act_state = init_act_state(nets, plan_cfg, num_envs)
    action, act_state, info = act(nets, plan_cfg, params, norms, act_state, obs, is_first, key, explore)

The planner's score of an action sequence is the shared UCB-gated λ-return G_0 of the world
model's prior rollout along it (`actor_critic.imagined_return`, the same code the critics learn
from); latents are taken at their mode during planning so that all candidates of one call are
compared on the same imagined dynamics (`--planner.sample-latents` samples them, as the reference does).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from elvis_mjx.model import actor_critic, planner
from elvis_mjx.model.rssm import Belief, WorldModel, features, imagine_actions, initial_belief, where_rows


class ActState(struct.PyTreeNode):
    """Per-env acting state [B, ...]: belief, the action that led to the current obs, planner."""

    belief: Belief
    prev_action: jax.Array
    planner: planner.PlannerState


def init_act_state(nets: actor_critic.Nets, plan_cfg: planner.PlannerConfig, num_envs: int) -> ActState:
    a = nets.wm_cfg.action_size
    pstate = planner.PlannerState.create(plan_cfg, a)
    return ActState(
        belief=initial_belief(nets.wm_cfg, (num_envs,)),
        prev_action=jnp.zeros((num_envs, a)),
        planner=jax.tree.map(lambda x: jnp.broadcast_to(x, (num_envs,) + x.shape), pstate),
    )


def make_world_model_score(
    nets: actor_critic.Nets,
    params,
    norms: actor_critic.ACNorms,
    belief: Belief,
    key,
    bonus: float = 0.0,
    depth: float = 0.97,
    mode: bool = True,
):
    """score_fn(actions [N, H, A]) -> G_0 [N] from one env's belief [..], rolled out on the latents'
    mode (`mode`) or on latents sampled with `key` (the same draws at every call of score_fn).

    bonus > 0 (training only, the reference's `unc_beta` with `gamma_depth`) adds
    bonus * Σ_t depth^t norm_t over the states s_0..s_{H-1}: optimism where the critics' gate signal
    is high.
    """

    def score(actions):
        n, h = actions.shape[:2]
        start = jax.tree.map(lambda x: jnp.broadcast_to(x, (n,) + x.shape), belief)
        traj = imagine_actions(nets.wm, params["wm"], start, jnp.swapaxes(actions, 0, 1), key, mode=mode)
        imag = actor_critic.imagined_return(nets, params, features(traj), norms.lam)
        ret, norm = imag.ret, imag.norm
        if bonus:
            ret = ret.at[0].add(bonus * jnp.sum((depth ** jnp.arange(h))[:, None] * norm[:h], 0))
        return ret[0]

    return score


def actor_prior(nets: actor_critic.Nets, params, belief: Belief, horizon: int, key, num: int = 0, mode: bool = True):
    """The actor's H-step proposal from `belief`: its mean sequence [H, A] along the imagined rollout
    and `num` sampled sequences [num, H, A] (policy candidates for the planner), on the latents' mode
    or (`mode` false) on sampled latents."""

    def rollout(b, k, sample):
        def step(carry, kk):
            bb = carry
            mean, std = nets.actor.apply(params["actor"], features(bb))
            a = actor_critic.sample_action(mean, std, kk).action if sample else mean
            return nets.wm.apply(params["wm"], bb, a, kk, mode, method=WorldModel.img_step), a

        _, acts = jax.lax.scan(step, b, jax.random.split(k, horizon), unroll=nets.wm_cfg.unroll)
        return acts

    k_mean, k_samp = jax.random.split(key)
    mean_seq = rollout(belief, k_mean, False)
    if num == 0:
        return mean_seq, None
    samples = jax.vmap(lambda k: rollout(belief, k, True))(jax.random.split(k_samp, num))
    return mean_seq, samples


def plan_one(
    nets: actor_critic.Nets,
    plan_cfg: planner.PlannerConfig,
    params,
    norms: actor_critic.ACNorms,
    belief: Belief,
    pstate,
    key,
    stochastic: bool,
    explore_std: float,
) -> planner.PlanResult:
    """GMM-MPPI for one env from its posterior belief: the actor's prior (its mean sequence and, when
    `policy_samples_max`, its sampled candidates) scored by the world model's λ-return."""
    n_pol = plan_cfg.policy_samples_max
    k_prior, k_score, k_p = jax.random.split(key, 3)
    mode = not plan_cfg.sample_latents
    prior, pol = actor_prior(
        nets, params, belief, plan_cfg.horizon, k_prior, n_pol * plan_cfg.modes if n_pol else 0, mode
    )
    if pol is not None:
        # [M * n_pol, H, A] -> [M, K, H, A]; the planner's mask picks each mode's first few.
        pol = pol.reshape((plan_cfg.modes, n_pol) + pol.shape[1:])
        pad = jnp.zeros((plan_cfg.modes, plan_cfg.samples - n_pol) + pol.shape[2:])
        pol = jnp.concatenate([pol, pad], 1)
    bonus = plan_cfg.uncertainty_bonus if stochastic else 0.0
    score = make_world_model_score(nets, params, norms, belief, k_score, bonus, plan_cfg.bonus_depth, mode)
    return planner.plan(score, pstate, prior, k_p, plan_cfg, policy_samples=pol, explore_std=explore_std)


def act(
    nets: actor_critic.Nets,
    plan_cfg: planner.PlannerConfig,
    use_planner: bool,
    params,
    norms: actor_critic.ACNorms,
    state: ActState,
    obs,
    is_first,
    key,
    explore_std: float,
    stochastic: bool,
):
    """One acting step for all envs. obs [B, H, W, 3] uint8, is_first [B] bool.

    Returns (action [B, A], new ActState, info dict with the PlanResult fields when planning).
    """
    k_obs, k_plan = jax.random.split(key)
    keep = ~is_first
    belief = where_rows(keep, state.belief, initial_belief(nets.wm_cfg, is_first.shape))
    prev_action = jnp.where(keep[:, None], state.prev_action, 0.0)
    embed = nets.wm.apply(params["wm"], obs, method=WorldModel.embed)
    post, _ = nets.wm.apply(params["wm"], belief, prev_action, embed, k_obs, method=WorldModel.obs_step)
    keys = jax.random.split(k_plan, obs.shape[0])
    if not use_planner:
        mean, std = nets.actor.apply(params["actor"], features(post))
        if stochastic:
            action = jax.vmap(lambda m, s, k: actor_critic.sample_action(m, s, k).action)(mean, std, keys)
        else:
            action = mean
        return action, ActState(post, action, state.planner), {}
    pstate = where_rows(keep, state.planner, planner.PlannerState.create(plan_cfg, nets.wm_cfg.action_size))
    one = lambda b, ps, k: plan_one(nets, plan_cfg, params, norms, b, ps, k, stochastic, explore_std)  # noqa: E731
    result = jax.vmap(one)(post, pstate, keys)
    info = {
        "mean": result.mean,
        "std": result.std,
        "mode_scores": result.mode_scores,
        "best_mode": result.best_mode,
        "top_samples": result.top_samples,
        "top_scores": result.top_scores,
    }
    return result.action, ActState(post, result.action, jax.vmap(planner.next_state)(result)), info
