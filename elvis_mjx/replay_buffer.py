"""On-device ring buffer of per-env sequences, uniform sampling of fixed-length windows.

Storage is time-major per env: field [C, B, ...] with C = capacity // num_envs slots per env. Every
loop step writes one row for all B envs at slot `pos % C`. A sampled window of length L never
crosses the write pointer, so it is always a contiguous piece of one env's history (it may cross
episode boundaries; `is_first` marks them and the world model resets there, as in DreamerV3).

Rows, the storage and sampled batches are all a `Step` (its docstring has the fields), with
leading axes [B] (one row of B envs), [C, B] (the storage) or [batch, length] (a sample). With
`latent=(deter, stoch)` a row also holds the posterior belief *before* obs: the acting loop writes
it, and each update overwrites the rows it replayed with its own fresher posteriors
(`write_latents`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct


class Step(struct.PyTreeNode):
    """One step of one env (add the leading axes of a row, the storage or a batch).

    obs uint8 [H, W, 3]; action [A]: the action that led to obs (0 at an episode's first step);
    reward []: received on arriving at obs; cont []: 1 - terminal; is_first [] bool;
    belief_deter bfloat16 [deter] and belief_stoch uint8 [stoch] (class indices of the one-hot
    sample): the posterior belief before obs, or None where the agent stores none (Agent.latent).
    """

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    cont: jax.Array
    is_first: jax.Array
    belief_deter: jax.Array | None = None
    belief_stoch: jax.Array | None = None


class Replay(struct.PyTreeNode):
    data: Step  # [C, B, ...]
    pos: jax.Array  # int32 [] rows written so far (slot = pos % C)


def record_spec(obs_shape, action_size, latent: tuple[int, int] | None = None) -> dict[str, tuple]:
    """Step field -> (shape, dtype) of one env's step."""
    spec = {
        "obs": (tuple(obs_shape), jnp.uint8),
        "action": ((action_size,), jnp.float32),
        "reward": ((), jnp.float32),
        "cont": ((), jnp.float32),
        "is_first": ((), jnp.bool_),
    }
    if latent is not None:
        deter, stoch = latent
        spec["belief_deter"] = ((deter,), jnp.bfloat16)
        spec["belief_stoch"] = ((stoch,), jnp.uint8)
    return spec


def replay_bytes(capacity: int, num_envs: int, obs_shape, action_size, latent=None) -> int:
    slots = capacity // num_envs
    total = 0
    for shape, dtype in record_spec(obs_shape, action_size, latent).values():
        total += slots * num_envs * int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
    return total


def host_available_bytes() -> int | None:
    """MemAvailable of this machine (Linux /proc/meminfo), else None."""
    try:
        for line in open("/proc/meminfo"):
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def device_free_bytes(device=None) -> int | None:
    """Free memory of the device: what the backend reports (GPU/TPU), host RAM on the CPU."""
    device = device or jax.devices()[0]
    if device.platform == "cpu":
        return host_available_bytes()
    try:
        stats = device.memory_stats()
    except Exception:  # noqa: BLE001 - backends without stats
        return None
    if not stats or "bytes_limit" not in stats:
        return None
    return int(stats["bytes_limit"] - stats.get("bytes_in_use", 0))


def check_fits(
    capacity: int, num_envs: int, obs_shape, action_size, latent=None, headroom: float = 0.6, seeds: int = 1
) -> int:
    """Returns the size in bytes of the replays of `seeds` runs; raises MemoryError (before any
    allocation) if they cannot fit."""
    need = seeds * replay_bytes(capacity, num_envs, obs_shape, action_size, latent)
    free = device_free_bytes()
    if free is not None and need > headroom * free:
        of = (
            f"{seeds} replays (--seeds) of {capacity} transitions need"
            if seeds > 1
            else f"replay of {capacity} transitions needs"
        )
        raise MemoryError(
            f"{of} {need / 2**30:.1f} GiB but the device (host RAM on the CPU) has "
            f"{free / 2**30:.1f} GiB free (at most {headroom:.0%} of it may go to replay); "
            "lower --train.replay-capacity"
        )
    return need


def create(capacity: int, num_envs: int, obs_shape, action_size, latent=None) -> Replay:
    slots = capacity // num_envs
    spec = record_spec(obs_shape, action_size, latent)
    data = Step(**{k: jnp.zeros((slots, num_envs) + shape, dtype) for k, (shape, dtype) in spec.items()})
    return Replay(data=data, pos=jnp.int32(0))


def add(replay: Replay, row: Step) -> Replay:
    """Writes one row: every field [B, ...]; `row` holds the same fields as the storage."""
    slot = replay.pos % replay.data.obs.shape[0]
    write = lambda v, r: jax.lax.dynamic_update_index_in_dim(v, r.astype(v.dtype), slot, 0)
    return Replay(data=jax.tree.map(write, replay.data, row), pos=replay.pos + 1)


def size(replay: Replay) -> jax.Array:
    """Rows currently held per env."""
    return jnp.minimum(replay.pos, replay.data.obs.shape[0])


def sample_index(replay: Replay, key, batch: int, length: int) -> tuple[jax.Array, jax.Array]:
    """Uniform windows as indices: slots t [batch, length] and envs [batch] (needs size >= length)."""
    slots, num_envs = replay.data.obs.shape[:2]
    k_env, k_start = jax.random.split(key)
    env = jax.random.randint(k_env, (batch,), 0, num_envs)
    n = size(replay)
    # Oldest row held is at slot (pos - n) % slots; valid window starts are the n - length + 1 after it.
    offset = jax.random.randint(k_start, (batch,), 0, jnp.maximum(n - length + 1, 1))
    start = (replay.pos - n + offset) % slots
    t = (start[:, None] + jnp.arange(length)[None, :]) % slots  # [batch, length]
    return t, env


def gather(replay: Replay, t, env) -> Step:
    """The rows of `sample_index`: Step [batch, length, ...]."""
    return jax.tree.map(lambda v: v[t, env[:, None]], replay.data)


def sample(replay: Replay, key, batch: int, length: int) -> Step:
    """Uniform windows: Step [batch, length, ...] (needs size(replay) >= length)."""
    return gather(replay, *sample_index(replay, key, batch, length))


def write_latents(replay: Replay, t, env, deter, stoch_idx) -> Replay:
    """Stores an update's posteriors back where they belong: the posterior after row t of a window
    is the belief *before* row t + 1. t [batch, length], env [batch]; deter [batch, length, D],
    stoch_idx [batch, length, S]. The window's first row keeps what it had; rows no longer in the
    buffer cannot occur (windows never cross the write pointer)."""
    rows, cols = t[:, 1:], jnp.broadcast_to(env[:, None], t[:, 1:].shape)
    d = replay.data
    assert d.belief_deter is not None and d.belief_stoch is not None, "this replay stores no beliefs"
    return replay.replace(
        data=d.replace(
            belief_deter=d.belief_deter.at[rows, cols].set(deter[:, :-1].astype(jnp.bfloat16)),
            belief_stoch=d.belief_stoch.at[rows, cols].set(stoch_idx[:, :-1].astype(jnp.uint8)),
        )
    )
