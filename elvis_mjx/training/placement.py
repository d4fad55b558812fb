"""Where a run's state lives: the envs split over the local devices, everything else replicated,
and the seed axis of a multi-seed run in front of every per-seed leaf.

The mesh has one axis, "data", over the local devices; every env-major array of the TrainCarry
(env states, acting states, the replay's env axis) is split along it, so each device steps, acts
for and stores its own share of the envs. Parameters, optimiser states and keys are replicated.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as PS

from elvis_mjx import replay_buffer


def seed_axis(seeds: int) -> Callable:
    """per_seed(fn, **vmap_kwargs): fn over a leading seed axis (jax.vmap) in a multi-seed run,
    fn itself in a lone run (whose carry has no seed axis)."""
    return (lambda fn, **kw: jax.vmap(fn, **kw)) if seeds > 1 else (lambda fn, **kw: fn)


def make_mesh(devices, num_envs: int) -> Mesh:
    if num_envs % len(devices):
        raise ValueError(f"num_envs={num_envs} is not divisible by the {len(devices)} local devices")
    return Mesh(np.asarray(devices), ("data",))


def abstract_on(mesh: Mesh, tree):
    """The shapes of `tree` (arrays or jax.ShapeDtypeStruct) as abstract values on `mesh`, replicated.
    A run's arrays live on the mesh, and an abstract value on a mesh has a type of its own (how the
    env axis is split does not enter it), so a probe traced with these shares the run's trace."""
    rep = NamedSharding(mesh, PS())
    return jax.tree.map(lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=rep), tree)


def _env_sharding(mesh: Mesh, tree, axis: int):
    """NamedSharding per leaf: split the env axis `axis` over the mesh's 'data' axis."""

    def spec(x):
        if not hasattr(x, "ndim") or x.ndim <= axis:
            return NamedSharding(mesh, PS())
        parts = [None] * x.ndim
        parts[axis] = "data"
        return NamedSharding(mesh, PS(*parts))

    return jax.tree.map(spec, tree)


def make_shard(mesh: Mesh, seeds: int = 1) -> Callable:
    """shard(carry) -> the loop.TrainCarry placed on `mesh` (env axes split, the rest replicated);
    with `seeds` > 1 every per-seed leaf has a leading seed axis, so the env axis comes one later."""
    s = int(seeds > 1)

    def shard(carry):
        rep = NamedSharding(mesh, PS())
        shardings = type(carry)(
            env=_env_sharding(mesh, carry.env, s),
            act=_env_sharding(mesh, carry.act, s),
            replay=replay_buffer.Replay(data=_env_sharding(mesh, carry.replay.data, 1 + s), pos=rep),
            agent=jax.tree.map(lambda _: rep, carry.agent),
            key=rep,
            env_steps=rep,
            loop_steps=rep,
            pretrained=rep,
        )
        # A jitted identity with out_shardings gives every leaf its own fresh buffer; device_put
        # would keep leaves that alias one buffer (e.g. shared zeros), which donation rejects.
        return jax.jit(lambda c: jax.tree.map(jnp.copy, c), out_shardings=shardings)(carry)

    return shard
