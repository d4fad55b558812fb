"""The training loop: one jitted `lax.scan` per chunk over agent steps (docs/DESIGN.md, Data flow;
the chunk itself is elvis_mjx/training/chunk.py).

Each scan step, for all B envs at once:
  1. write the current (obs, previous action, reward, cont, is_first) to the on-device replay;
  2. act: random during the seed phase, else the agent's `act` (ELVIS: posterior + GMM-MPPI);
  3. step the batched envs (physics x action_repeat, then render);
  4. every `train_every` steps: `updates_per_train` updates of the agent.
Between chunks (Python): logging, evaluation, checkpoints, videos and rollout files (`train.py`).

`make_trainer(cfg)` returns a `Trainer` of pure functions: `init(key)`, `chunk(carry)`,
`evaluate(carry.agent, key)`; all state lives in the `TrainCarry` pytree. `Trainer.run_chunk(carry)` is
what a caller steps: the jitted chunk, plus, with `update_placement` host, the update phases that
fell due during the chunk, run after it as top-level jitted updates (same number, same batches
from the replay, but after the chunk's last env step rather than interleaved). XLA:CPU runs an
update ~3x slower inside a loop body (docs/RESULTS.md), so CPU runs default to host placement.
The loop knows agents only through their contract (`agents.base.Agent`).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as PS

import tasks
from elvis_mjx import agents, replay_buffer
from elvis_mjx.agents.base import Agent
from elvis_mjx.config import DRIVER_FIELDS, Config
from elvis_mjx.io.rollout import check_seed_index, make_evaluate, make_random_return
from elvis_mjx.training.chunk import TrainCarry, make_chunk, make_init
from elvis_mjx.training.placement import make_mesh, make_shard, seed_axis
from elvis_mjx.training.run_chunk import make_run_chunk
from elvis_mjx.training.updates import make_updates
from tasks.batched import BatchedEnv


@dataclasses.dataclass(frozen=True)
class Trainer:
    cfg: Config
    task: tasks.Task
    mesh: Mesh
    init: Callable  # key (or seed_keys(seed)) -> TrainCarry
    chunk: Callable  # carry -> (carry, chunk.ChunkSummary): chunk_steps loop steps (pure; run_chunk jits it)
    # (carry.agent, key) -> (returns [E], rollout.Rollout of env 0, task end metrics), each per seed;
    # jitted with its inputs replicated on the mesh: of the agent state alone and not of how a caller's
    # arrays happen to be placed, so train.py's compiled program is evaluate's (the compile cache)
    evaluate: Callable
    random_return: Callable  # key -> returns [E] of uniform random actions on the eval envs
    shard: Callable  # carry -> carry placed on the mesh
    replay_bytes: int
    env: BatchedEnv  # the training envs (benchmarks time their step alone)
    agent: Agent  # the learner and how it acts (agents.base.Agent)
    update: Callable  # (agent_state, replay, key) -> (agent_state, replay, metrics): one update on a replay sample
    host_updates: bool  # update phases run after each chunk as top-level calls (not in its scan)
    run_chunk: Callable  # (carry) -> (carry, summary floats); Python, not jittable; donates carry
    note_eval: Callable  # (carry, eval mean return [] or [runs]) -> carry: what the agent learns from an eval
    runs: int  # independent runs in the carry, seeds x sweep points (a leading axis on its per-run leaves when > 1)
    seed_keys: Callable  # seed -> PRNGKey(seed), or [runs, 2] keys: run r's is its lone run's, seed + r % seeds
    per_seed: Callable  # (fn, **vmap kwargs) -> fn over the seed axis (vmap), or fn in a lone run


def make_task(cfg: Config) -> tasks.Task:
    """The run's task with the changes of the config's `env` section."""
    return tasks.make(cfg.task, **cfg.env.overrides())


def seed_keys(seed: int, seeds: int, runs: int | None = None) -> jax.Array:
    """PRNGKey(seed), or the keys [runs, 2] of the lone runs each run stands for: --seed seed + r %
    seeds (a sweep's points repeat the seeds)."""
    runs = seeds if runs is None else runs
    if runs == 1:
        return jax.random.PRNGKey(seed)
    return jnp.stack([jax.random.PRNGKey(seed + r % seeds) for r in range(runs)])


def make_trainer(cfg: Config, devices=None) -> Trainer:
    """The run's Trainer. Runs in one process whose configs differ only in DRIVER_FIELDS share one
    (the last 8 kept): a second run, a resume or an evaluation there reuses the first one's traced
    and compiled programs instead of building them again (~25 s on a 2-core CPU for the tiny preset).
    A jitted function keeps the programs it compiled whatever XLA's settings are later, so the
    setting that changes them here (`jax_disable_most_optimizations`) is part of the key."""
    programs = cfg.replace(**{f: getattr(Config, f) for f in DRIVER_FIELDS})
    devices = tuple(devices or jax.local_devices())
    shared = _make_trainer(programs, devices, jax.config.read("jax_disable_most_optimizations"))
    return dataclasses.replace(shared, cfg=cfg)


@functools.lru_cache(maxsize=8)
def _make_trainer(cfg: Config, devices: tuple, _xla_setting: bool) -> Trainer:
    task = make_task(cfg)
    if task.config.obs_type != "pixels":
        raise ValueError("training needs pixel observations")
    mesh = make_mesh(list(devices), cfg.num_envs)
    per_seed, shard = seed_axis(cfg.runs), make_shard(mesh, cfg.runs)
    env = BatchedEnv(task, cfg.num_envs)
    eval_env = BatchedEnv(task, cfg.eval_episodes)  # same task object: one model + renderer build
    agent = agents.make(cfg, task)
    placement = cfg.train.update_placement
    host_updates = placement == "host" or (placement == "auto" and devices[0].platform == "cpu")
    layout = (cfg.num_envs, task.observation_shape, task.action_size, agent.latent)  # of the replay
    new_replay = lambda capacity: replay_buffer.create(capacity, *layout)
    nbytes = replay_buffer.check_fits(cfg.train.replay_capacity, *layout, seeds=cfg.runs)
    replay_like = jax.eval_shape(lambda: new_replay(cfg.train.replay_capacity))
    updates = make_updates(cfg.train, agent, replay_like, mesh)

    init = make_init(cfg, env, agent, new_replay, per_seed)
    chunk = make_chunk(cfg, agent, env, updates, host_updates, per_seed)
    run_chunk = make_run_chunk(cfg, agent, chunk, updates, host_updates, per_seed)
    evaluate = make_evaluate(agent, eval_env, task, task.episode_length, cfg.eval_episodes)
    return Trainer(
        cfg=cfg,
        task=task,
        mesh=mesh,
        init=init,
        chunk=chunk,
        evaluate=jax.jit(per_seed(evaluate), in_shardings=NamedSharding(mesh, PS())),
        random_return=make_random_return(eval_env, task.episode_length, cfg.eval_episodes),
        shard=shard,
        replay_bytes=nbytes,
        env=env,
        agent=agent,
        update=updates.once,
        host_updates=host_updates,
        run_chunk=run_chunk,
        note_eval=lambda carry, mean_return: carry.replace(agent=per_seed(agent.note_eval)(carry.agent, mean_return)),
        runs=cfg.runs,
        seed_keys=lambda seed: seed_keys(seed, cfg.seeds, cfg.runs),
        per_seed=per_seed,
    )


def select_seed(carry: TrainCarry, index: int, runs: int) -> TrainCarry:
    """The lone-run carry of run `index` of a multi-run carry (the carry itself when runs is 1)."""
    check_seed_index(index, runs)
    if runs == 1:
        return carry
    pick = lambda tree: jax.tree.map(lambda x: x[index], tree)
    return carry.replace(
        env=pick(carry.env),
        act=pick(carry.act),
        replay=pick(carry.replay),
        agent=pick(carry.agent),
        key=carry.key[index],
    )
