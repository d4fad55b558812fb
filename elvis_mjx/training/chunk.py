"""The chunk: one jitted `lax.scan` of `chunk_steps` loop steps over all envs (and all seeds of a
multi-seed run) (docs/DESIGN.md, Data flow). `run_chunk.py` runs it with the seed pretraining
before it and the host updates after it; `loop.make_trainer` assembles them into a Trainer.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from elvis_mjx import replay_buffer
from elvis_mjx.agents.base import Agent, AgentState
from elvis_mjx.config import Config
from elvis_mjx.training.updates import Updates
from tasks.base import EnvState
from tasks.batched import BatchedEnv


class TrainCarry(struct.PyTreeNode):
    """Everything a run needs to continue exactly: envs, acting state, replay, learner, key."""

    env: EnvState  # [B]
    act: Any  # [B] the agent's acting state (agent.init_act_state)
    replay: replay_buffer.Replay
    agent: AgentState
    key: jax.Array
    env_steps: jax.Array  # int32 [] agent steps summed over envs
    loop_steps: jax.Array  # int32 [] scan steps taken
    pretrained: jax.Array  # bool []: the seed-data pretraining has run


def make_init(cfg: Config, env: BatchedEnv, agent: Agent, new_replay: Callable, per_seed: Callable) -> Callable:
    """init(key [2], or keys [runs, 2]) -> TrainCarry: each run's state as its lone run's (a sweep's
    runs with their own settings), the counters (agent steps, loop steps, pretrained) once for all."""
    n_pretrain = cfg.pretrain_update_count

    def init_one(key) -> TrainCarry:
        k_env, k_agent, key = jax.random.split(key, 3)
        return TrainCarry(
            env=env.reset(k_env),
            act=agent.init_act_state(cfg.num_envs),
            replay=new_replay(cfg.train.replay_capacity),
            agent=agent.init(k_agent),
            key=key,
            env_steps=jnp.int32(0),
            loop_steps=jnp.int32(0),
            pretrained=jnp.bool_(n_pretrain == 0),
        )

    def init(key) -> TrainCarry:
        carry = per_seed(init_one)(key)
        if cfg.runs > 1:
            carry = carry.replace(env_steps=jnp.int32(0), loop_steps=jnp.int32(0), pretrained=carry.pretrained[0])
        if cfg.sweep:  # each run's own values of the swept settings, which its agent reads
            settings = {p: jnp.asarray(v, jnp.float32) for p, v in cfg.run_values().items()}
            carry = carry.replace(agent=carry.agent.replace(settings=settings))
        return carry

    return init


class Schedule(struct.PyTreeNode):
    """What a loop step does, decided once for all seeds from the shared counters (bool [] each)."""

    seed_phase: jax.Array  # act uniformly at random (before cfg.train.seed_steps agent steps and the pretraining)
    should_train: jax.Array  # an update phase falls due


class SeedStep(struct.PyTreeNode):
    """One seed's part of a loop step: its envs [N], acting state, replay, learner and key."""

    env: EnvState
    act: Any
    replay: replay_buffer.Replay
    agent: AgentState
    key: jax.Array


class StepOutput(struct.PyTreeNode):
    """One seed's per-loop-step outputs (f32 [] each; [chunk_steps] once the scan stacks them)."""

    ep_return_sum: jax.Array  # returns of the episodes that ended, summed
    ep_count: jax.Array  # episodes that ended
    reward_mean: jax.Array  # mean reward over the envs
    acted: jax.Array  # 1 where the agent chose the actions (0 in the seed phase's random acting)
    action_at_bound: jax.Array  # fraction of envs whose executed action is ±1 in some dimension
    action_abs: jax.Array  # mean |a| of the executed actions over envs and dimensions
    metrics: dict[str, jax.Array]  # the update phase's metrics (zeros when none ran or host updates)


class ChunkSummary(struct.PyTreeNode):
    """A chunk's summary: metrics {name: f32 [] or [seeds]} for the log, and the count of update
    phases that fell due (int [] shared by all seeds), which the host-update path runs."""

    metrics: dict[str, jax.Array]
    update_phases: jax.Array


def make_add_row(agent: Agent) -> Callable:
    """add_row(env_state, act_state, replay) -> replay with the loop step's row for every env."""
    stored = agent.latent is not None  # the replay keeps the belief before each obs

    def add_row(e: EnvState, act, replay: replay_buffer.Replay) -> replay_buffer.Replay:
        row = replay_buffer.Step(
            obs=e.obs,
            action=jnp.where(e.first[:, None], 0.0, act.prev_action),
            reward=e.reward,
            cont=e.discount,
            is_first=e.first,
            belief_deter=act.belief.deter if stored else None,
            belief_stoch=jnp.argmax(act.belief.stoch, -1) if stored else None,
        )
        return replay_buffer.add(replay, row)

    return add_row


def make_seed_step(cfg: Config, agent: Agent, env: BatchedEnv, updates: Updates, host_updates: bool) -> Callable:
    """seed_step(SeedStep, Schedule) -> (SeedStep, StepOutput): one seed's loop step after its replay
    write: acting (random in the seed phase), the env step, an update phase."""
    action_size = env.action_size

    def seed_step(s: SeedStep, plan: Schedule) -> tuple[SeedStep, StepOutput]:
        e, act, replay, agent_state = s.env, s.act, s.replay, s.agent
        key, k_act, k_upd = jax.random.split(s.key, 3)

        def random_act(_):
            a = jax.random.uniform(k_act, (cfg.num_envs, action_size), minval=-1.0, maxval=1.0)
            return a, act.replace(prev_action=a)

        def policy_act(_):
            a, st, _ = agent.act(agent_state, act, e.obs, e.first, k_act, True)
            return a, st

        action, act_state = jax.lax.cond(plan.seed_phase, random_act, policy_act, None)
        new_env = env.step(e, action)
        if host_updates:  # counted here ("trained"), run after the chunk by run_chunk
            metrics = updates.zeros()
        else:
            agent_state, replay, metrics = jax.lax.cond(
                plan.should_train,
                lambda: updates.phase(agent_state, replay, k_upd),
                lambda: (agent_state, replay, updates.zeros()),
            )
        finished = new_env.done
        out = StepOutput(
            ep_return_sum=jnp.sum(jnp.where(finished, new_env.metrics["episode_return"], 0.0)),
            ep_count=jnp.sum(finished.astype(jnp.float32)),
            reward_mean=jnp.mean(new_env.reward),
            acted=1.0 - plan.seed_phase.astype(jnp.float32),
            action_at_bound=jnp.mean(jnp.any(jnp.abs(action) >= 1.0 - 1e-6, -1).astype(jnp.float32)),
            action_abs=jnp.mean(jnp.abs(action)),
            metrics=metrics,
        )
        return SeedStep(new_env, act_state, replay, agent_state, key), out

    return seed_step


def make_summarize(updates: Updates) -> Callable:
    """summarize(outs StepOutput [chunk_steps], trained f32 [chunk_steps], agent_state, env_state) ->
    one seed's chunk metrics: update metrics averaged over the steps that trained, episodes, health."""

    def summarize(outs: StepOutput, trained, agent_state: AgentState, env_state: EnvState) -> dict[str, jax.Array]:
        n_train, episodes = jnp.sum(trained), jnp.sum(outs.ep_count)
        summary = {k: jnp.sum(outs.metrics[k] * trained) / jnp.maximum(n_train, 1.0) for k in updates.names}
        summary["train/episodes"] = episodes
        summary["train/episode_return"] = jnp.sum(outs.ep_return_sum) / jnp.maximum(episodes, 1.0)
        summary["train/reward_mean"] = jnp.mean(outs.reward_mean)
        # What the agent itself did to the envs (a planner that keeps choosing bang-bang sequences shows here).
        acted = jnp.maximum(jnp.sum(outs.acted), 1.0)
        summary["train/action_at_bound"] = jnp.sum(outs.action_at_bound * outs.acted) / acted
        summary["train/action_abs"] = jnp.sum(outs.action_abs * outs.acted) / acted
        summary["train/updates_skipped_total"] = agent_state.skipped.astype(jnp.float32)
        summary["train/nonfinite_env_resets"] = jnp.sum(env_state.metrics["nonfinite"])
        return summary

    return summarize


def make_chunk(
    cfg: Config, agent: Agent, env: BatchedEnv, updates: Updates, host_updates: bool, per_seed: Callable
) -> Callable:
    """chunk(carry) -> (carry, ChunkSummary): `cfg.chunk_steps` loop steps in one `lax.scan`; with
    host updates the update phases due are only counted (run_chunk runs them after the scan).

    With `cfg.runs` > 1 (seeds, sweep points) the per-seed work (envs, acting, replay, updates) is vmapped over the seed
    axis, while the schedule (seed phase, update phases) is decided once for all seeds
    from the shared counters: every seed's replay fills in step with the others, so the decisions
    stay `lax.cond`s (vmapping a cond on a per-seed predicate would run both branches)."""
    seq_len = agent.seq_len
    add_row, summarize = make_add_row(agent), make_summarize(updates)
    seed_step = make_seed_step(cfg, agent, env, updates, host_updates)

    def schedule(carry: TrainCarry, replay: replay_buffer.Replay) -> Schedule:
        size = per_seed(replay_buffer.size)(replay)
        size = size[0] if cfg.runs > 1 else size  # the same for every seed
        # Random acting goes on until the pretraining has run (between chunks: make_run_chunk).
        seed_phase = (carry.env_steps < cfg.train.seed_steps) | ~carry.pretrained
        should_train = (
            (~seed_phase)
            & (carry.loop_steps % cfg.train.train_every == 0)
            & (size >= seq_len)
            & (cfg.train.updates_per_train > 0)
        )
        return Schedule(seed_phase, should_train)

    def loop_step(carry: TrainCarry, _):
        replay = per_seed(add_row)(carry.env, carry.act, carry.replay)
        plan = schedule(carry, replay)
        s, out = per_seed(seed_step, in_axes=(0, None))(
            SeedStep(carry.env, carry.act, replay, carry.agent, carry.key), plan
        )
        new = TrainCarry(
            env=s.env,
            act=s.act,
            replay=s.replay,
            agent=s.agent,
            key=s.key,
            env_steps=carry.env_steps + cfg.num_envs,
            loop_steps=carry.loop_steps + 1,
            pretrained=carry.pretrained,
        )
        return new, (plan.should_train.astype(jnp.float32), out)

    def chunk(carry: TrainCarry) -> tuple[TrainCarry, ChunkSummary]:
        carry, (trained, outs) = jax.lax.scan(loop_step, carry, None, length=cfg.chunk_steps)
        # outs: [chunk_steps] leaves, [chunk_steps, seeds] in a multi-seed run.
        metrics = per_seed(summarize, in_axes=(1, None, 0, 0))(outs, trained, carry.agent, carry.env)
        metrics["train/update_phases"] = jnp.sum(trained)
        return carry, ChunkSummary(metrics, metrics["train/update_phases"])

    return chunk
