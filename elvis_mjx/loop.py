"""The training loop: one jitted `lax.scan` per chunk over agent steps (DESIGN.md, Data flow).

Each scan step, for all B envs at once:
  1. write the current (obs, previous action, reward, cont, is_first) to the on-device replay;
  2. act: random during the seed phase, else posterior belief update + GMM-MPPI (or the actor);
  3. step the batched MJX envs (physics x action_repeat, then render);
  4. every `train_every` steps: `updates_per_train` world-model + actor-critic updates.
Between chunks (Python): logging, evaluation, checkpoints, videos and rollout files (`train.py`).

`make_trainer(cfg)` returns a `Trainer` of pure functions: `init(key)`, `chunk(carry)`,
`evaluate(carry, key)`; all state lives in the `TrainCarry` pytree. `Trainer.run_chunk(carry)` is
what a caller steps: the jitted chunk, plus, with `update_placement` host, the update phases that
fell due during the chunk, run after it as top-level jitted updates (same number, same batches
from the replay, but after the chunk's last env step rather than interleaved). XLA:CPU runs an
update ~3x slower inside a loop body (docs/RESULTS.md), so CPU runs default to host placement.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as PS

import tasks
from elvis_mjx import agents
from elvis_mjx import replay as RB
from elvis_mjx.agents.base import Agent, AgentState
from elvis_mjx.config import Config
from tasks.base import EnvState
from tasks.batched import BatchedEnv


@struct.dataclass
class TrainCarry:
    """Everything a run needs to continue exactly: envs, acting state, replay, learner, key."""

    env: EnvState  # [B]
    act: Any  # [B] the agent's acting state (agent.init_act_state)
    replay: RB.Replay
    agent: AgentState
    key: jax.Array
    env_steps: jax.Array  # int32 [] agent steps summed over envs
    loop_steps: jax.Array  # int32 [] scan steps taken
    pretrained: jax.Array  # bool []: the seed-data pretraining has run


@dataclasses.dataclass(frozen=True)
class Trainer:
    cfg: Config
    task: tasks.Task
    mesh: Mesh
    init: Callable
    chunk: Callable
    evaluate: Callable
    shard: Callable
    replay_bytes: int
    env: BatchedEnv  # the training envs (benchmarks time their step alone)
    agent: Agent  # the learner and how it acts (agents.base.Agent)
    update: Callable  # (agent_state, replay, key) -> (agent_state, replay, metrics): one update on a replay sample
    host_updates: bool  # update phases run after each chunk as top-level calls (not in its scan)
    run_chunk: Callable  # (carry) -> (carry, summary floats); Python, not jittable; donates carry
    note_eval: Callable  # (carry, eval mean return) -> carry: the λ gate's switch to UCB


def _env_sharding(mesh: Mesh, tree, axis: int):
    """NamedSharding per leaf: split the env axis `axis` over the mesh's 'data' axis."""

    def spec(x):
        if not hasattr(x, "ndim") or x.ndim <= axis:
            return NamedSharding(mesh, PS())
        parts = [None] * x.ndim
        parts[axis] = "data"
        return NamedSharding(mesh, PS(*parts))

    return jax.tree.map(spec, tree)


def make_task(cfg: Config) -> tasks.Task:
    """The run's task: the config's action repeat and frame dropout; its episode length if set."""
    overrides = dict(action_repeat=cfg.action_repeat, frame_dropout=cfg.frame_dropout)
    if cfg.episode_length:
        overrides["episode_length"] = cfg.episode_length
    return tasks.make(cfg.task, **overrides)


def make_trainer(cfg: Config, devices=None) -> Trainer:
    devices = devices or jax.local_devices()
    if cfg.num_envs % len(devices):
        raise ValueError(f"num_envs={cfg.num_envs} is not divisible by the {len(devices)} local devices")
    mesh = Mesh(np.asarray(devices), ("data",))
    task = make_task(cfg)
    if task.config.obs_type != "pixels":
        raise ValueError("training needs pixel observations")
    env = BatchedEnv(task, cfg.num_envs)
    eval_env = BatchedEnv(task, cfg.eval_episodes)  # same task object: one model + renderer build
    episode_length = task.episode_length
    agent = agents.make(cfg, task)
    batch_size, seq_len = agent.batch_size, agent.seq_len
    host_updates = cfg.update_placement == "host" or (cfg.update_placement == "auto" and devices[0].platform == "cpu")
    obs_shape = task.observation_shape
    latent = agent.latent
    nbytes = RB.check_fits(cfg.replay_capacity, cfg.num_envs, obs_shape, task.action_size, latent)
    n_pretrain = cfg.pretrain_update_count

    def init(key) -> TrainCarry:
        k_env, k_agent, key = jax.random.split(key, 3)
        return TrainCarry(
            env=env.reset(k_env),
            act=agent.init_act_state(cfg.num_envs),
            replay=RB.create(cfg.replay_capacity, cfg.num_envs, obs_shape, task.action_size, latent),
            agent=agent.init(k_agent),
            key=key,
            env_steps=jnp.int32(0),
            loop_steps=jnp.int32(0),
            pretrained=jnp.bool_(n_pretrain == 0),
        )

    def update_once(agent_state, replay, key, fn=None):
        """One update on a fresh replay sample; with stored latents, the update's posteriors go back
        into the rows it replayed. Returns (agent_state, replay, metrics)."""
        k_s, k_u = jax.random.split(key)
        t, env_idx = RB.sample_index(replay, k_s, batch_size, seq_len)
        agent_state, metrics, posts = (fn or agent.update)(agent_state, RB.gather(replay, t, env_idx), k_u)
        if latent is not None:
            to_batch = lambda x: jnp.swapaxes(x, 0, 1)  # [T, B, ...] -> [B, T, ...]
            stoch_idx = jnp.argmax(posts.stoch, -1)
            replay = RB.write_latents(replay, t, env_idx, to_batch(posts.deter), to_batch(stoch_idx))
        return agent_state, replay, metrics

    def update_phase(agent_state, replay, key, n=None, fn=None):
        """`n` updates in a scan (default updates_per_train); returns (state, replay, last metrics)."""
        n = cfg.updates_per_train if n is None else n
        if n == 0:  # traced (lax.cond traces both branches) but never run
            return agent_state, replay, _zero_metrics()

        def one(carry, k):
            st, rb, m = update_once(*carry, k, fn)
            return (st, rb), m

        (agent_state, replay), metrics = jax.lax.scan(one, (agent_state, replay), jax.random.split(key, n))
        return agent_state, replay, jax.tree.map(lambda x: x[-1], metrics)

    def pretrain_phase(agent_state, replay, key):
        """The reference's seed pretraining: n_pretrain updates (agent.pretrain) on the seed data."""
        st, rb, _ = update_phase(agent_state, replay, key, n_pretrain, agent.pretrain)
        return st, rb

    metric_shapes = {}

    def _zero_metrics():
        return {k: jnp.float32(0.0) for k in metric_shapes["names"]}

    def loop_step(carry: TrainCarry, _):
        key, k_act, k_upd, k_pre = jax.random.split(carry.key, 4)
        e = carry.env
        record = {
            "obs": e.obs,
            "action": jnp.where(e.first[:, None], 0.0, carry.act.prev_action),
            "reward": e.reward,
            "cont": e.discount,
            "is_first": e.first,
        }
        if latent is not None:  # the belief before this obs (reset at an episode start anyway)
            record["belief_deter"] = carry.act.belief.deter
            record["belief_stoch"] = jnp.argmax(carry.act.belief.stoch, -1)
        replay = RB.add(carry.replay, record)
        seed_phase = carry.env_steps < cfg.seed_steps
        # The first step after the seed phase first pretrains on the seed data, then acts.
        pretrain_now = (~seed_phase) & (~carry.pretrained) & (RB.size(replay) >= seq_len)
        agent_state, replay = jax.lax.cond(
            pretrain_now,
            lambda: pretrain_phase(carry.agent, replay, k_pre),
            lambda: (carry.agent, replay),
        )
        carry = carry.replace(agent=agent_state, pretrained=carry.pretrained | pretrain_now)

        def random_act(_):
            a = jax.random.uniform(k_act, (cfg.num_envs, task.action_size), minval=-1.0, maxval=1.0)
            return a, carry.act.replace(prev_action=a)

        def policy_act(_):
            a, st, _ = agent.act(carry.agent, carry.act, e.obs, e.first, k_act, cfg.explore_std, True)
            return a, st

        action, act_state = jax.lax.cond(seed_phase, random_act, policy_act, None)
        new_env = env.step(e, action)
        should_train = (
            (~seed_phase)
            & (carry.loop_steps % cfg.train_every == 0)
            & (RB.size(replay) >= seq_len)
            & (cfg.updates_per_train > 0)
        )
        if host_updates:  # counted here ("trained"), run after the chunk by run_chunk
            agent_state, metrics = carry.agent, _zero_metrics()
        else:
            agent_state, replay, metrics = jax.lax.cond(
                should_train,
                lambda: update_phase(carry.agent, replay, k_upd),
                lambda: (carry.agent, replay, _zero_metrics()),
            )
        finished = new_env.done
        out = {
            "trained": should_train.astype(jnp.float32),
            "ep_return_sum": jnp.sum(jnp.where(finished, new_env.metrics["episode_return"], 0.0)),
            "ep_count": jnp.sum(finished.astype(jnp.float32)),
            "reward_mean": jnp.mean(new_env.reward),
            **metrics,
        }
        new = TrainCarry(
            new_env,
            act_state,
            replay,
            agent_state,
            key,
            carry.env_steps + cfg.num_envs,
            carry.loop_steps + 1,
            carry.pretrained,
        )
        out["pretrained_now"] = pretrain_now.astype(jnp.float32)
        return new, out

    # Discover the metric names once (abstractly, no compute).
    def _probe():
        st = agent.init(jax.random.PRNGKey(0))
        rb = RB.create(cfg.num_envs * (seq_len + 1), cfg.num_envs, obs_shape, task.action_size, latent)
        batch = RB.sample(rb, jax.random.PRNGKey(0), batch_size, seq_len)
        return agent.update(st, batch, jax.random.PRNGKey(1))[1]

    metric_shapes["names"] = sorted(jax.eval_shape(_probe).keys())

    def chunk(carry: TrainCarry):
        carry, outs = jax.lax.scan(loop_step, carry, None, length=cfg.chunk_steps)
        trained = outs["trained"]
        n_train = jnp.sum(trained)
        summary = {
            k: jnp.sum(v * trained) / jnp.maximum(n_train, 1.0) for k, v in outs.items() if k in metric_shapes["names"]
        }
        summary["train/episodes"] = jnp.sum(outs["ep_count"])
        summary["train/episode_return"] = jnp.sum(outs["ep_return_sum"]) / jnp.maximum(jnp.sum(outs["ep_count"]), 1.0)
        summary["train/reward_mean"] = jnp.mean(outs["reward_mean"])
        summary["train/update_phases"] = n_train
        summary["train/pretrain_updates"] = jnp.sum(outs["pretrained_now"]) * n_pretrain
        summary["train/updates_skipped_total"] = carry.agent.skipped.astype(jnp.float32)
        summary["train/nonfinite_env_resets"] = jnp.sum(carry.env.metrics["nonfinite"])
        return carry, summary

    def evaluate(carry: TrainCarry, key):
        """eval_episodes full episodes in parallel, planner in eval mode (no exploration noise)."""
        k_env, key = jax.random.split(key)
        e0 = eval_env.reset(k_env)
        a0 = agent.init_act_state(cfg.eval_episodes)

        def step(c, k):
            e, a_state = c
            k_act, k_img = jax.random.split(k)
            action, a_new, info = agent.act(carry.agent, a_state, e.obs, e.first, k_act, 0.0, False)
            rec = {
                "obs": e.obs[0],
                "recon": agent.recon(carry.agent, a_new),
                "qpos": e.data.qpos[0],
                "qvel": e.data.qvel[0],
                "reward": e.reward[0],
                "action": action[0],
            }
            if hasattr(e.data, "height"):  # sand_spray: the heightmap for the viewer
                rec["height"] = e.data.height[0]
            if agent.plans:
                rec.update({k: v[0] for k, v in info.items()})
                imagined = agent.imagine(carry.agent, a_new, info["mean"][0, info["best_mode"][0]], k_img)
                if imagined is not None:
                    rec["imagined"] = imagined
            e_new = eval_env.step(e, action)
            return (e_new, a_new), rec

        (e_end, _), recs = jax.lax.scan(step, (e0, a0), jax.random.split(key, episode_length))
        # Task-specific episode-end metrics (sand_spray's surface quality) ride along.
        extra = {k: v for k, v in e_end.metrics.items() if k.startswith("r_")}
        return e_end.metrics["episode_return"], recs, extra

    def shard(carry: TrainCarry) -> TrainCarry:
        """Places the carry on the mesh: env axes split over devices, the rest replicated."""
        rep = NamedSharding(mesh, PS())
        shardings = TrainCarry(
            env=_env_sharding(mesh, carry.env, 0),
            act=_env_sharding(mesh, carry.act, 0),
            replay=RB.Replay(data=_env_sharding(mesh, carry.replay.data, 1), pos=rep),
            agent=jax.tree.map(lambda _: rep, carry.agent),
            key=rep,
            env_steps=rep,
            loop_steps=rep,
            pretrained=rep,
        )
        # A jitted identity with out_shardings gives every leaf its own fresh buffer; device_put
        # would keep leaves that alias one buffer (e.g. shared zeros), which donation rejects.
        return jax.jit(lambda c: jax.tree.map(jnp.copy, c), out_shardings=shardings)(carry)

    chunk_jit = jax.jit(chunk, donate_argnums=0)
    update_jit = jax.jit(update_once, donate_argnums=(0, 1))

    def note_eval(carry: TrainCarry, mean_return: float) -> TrainCarry:
        """After an evaluation: the agent takes note of its mean return (ELVIS: the λ gate's switch)."""
        return carry.replace(agent=agent.note_eval(carry.agent, mean_return))

    def run_chunk(carry: TrainCarry):
        carry, summary = chunk_jit(carry)
        if host_updates:
            n = int(summary["train/update_phases"]) * cfg.updates_per_train
            # Keys from the carry's key (already advanced by the chunk): resumes stay exact.
            keys = jax.random.split(jax.random.fold_in(carry.key, 1), max(n, 1))
            agent_state, replay, metrics = carry.agent, carry.replay, []
            for i in range(n):
                agent_state, replay, m = update_jit(agent_state, replay, keys[i])
                metrics.append(m)
            carry = carry.replace(agent=agent_state, replay=replay)
            if metrics:
                summary.update({k: jnp.mean(jnp.stack([m[k] for m in metrics])) for k in metric_shapes["names"]})
            summary["train/updates_skipped_total"] = carry.agent.skipped.astype(jnp.float32)
        return carry, jax.tree.map(float, summary)

    return Trainer(
        cfg,
        task,
        mesh,
        init,
        chunk,
        evaluate,
        shard,
        nbytes,
        env,
        agent,
        update_once,
        host_updates,
        run_chunk,
        note_eval,
    )
