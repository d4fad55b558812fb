"""The Task contract shared by every batched MJX task (docs/DESIGN.md, Contracts).

A `Task` is one environment: `reset(key)` and `step(state, action)` are pure functions of one env
and are meant to be wrapped in `jax.vmap` / `jax.jit` (see `tasks.batched.BatchedEnv`).

Stepping follows dm_control's `Physics.step` ("legacy step") so that rewards and observations are
read from the same quantities dm_control reads:
  * each physics sub-step is a full `mjx.step` (forward + integrate) with the new control;
  * after the last sub-step of a control step only the position and velocity stages are recomputed
    for the new qpos/qvel (kinematics, com, cameras, position and velocity sensors). Acceleration-
    stage sensors (touch, accelerometer, force, torque) therefore lag one sub-step, exactly as in
    dm_control, and no constraint solve is spent on a state only used for reward and pixels.
"""

from __future__ import annotations

import contextlib
import functools
import io
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

# mujoco.mjx prints "Failed to import warp / mujoco_warp" on stdout when the optional Warp backend is
# absent; the tasks use MJX's JAX backend, so the message is noise in every run's output.
with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx

from tasks import assets
from tasks.config import TaskConfig


class EnvState(struct.PyTreeNode):
    """State of ONE environment (add a leading [B] axis for a batch).

    data:    mjx.Data, forwarded (positions/velocities current) for the latest qpos/qvel.
    obs:     uint8 [H, W, 3] pixels or float32 [obs_dim] state observation of `data`.
    reward:  float32 [] reward received on arriving at `obs` (summed over the action repeat).
    discount: float32 [] 1.0 except at a true terminal (never in DMC: episodes end by time limit).
    done:    bool [] this is the last observation of the episode; the next `step` resets.
    first:   bool [] this is the first observation of an episode.
    step:    int32 [] agent steps taken in this episode.
    info:    dict of per-episode task arrays (randomised targets), fixed within an episode.
    metrics: dict of float32 [] counters: episode_return, episode_length, nonfinite (resets caused
             by a non-finite physics state), dropped (1.0 where this frame was blanked).
    rng:     PRNG key [2] for this env's future resets and observation noise.
    """

    data: mjx.Data
    obs: jax.Array
    reward: jax.Array
    discount: jax.Array
    done: jax.Array
    first: jax.Array
    step: jax.Array
    info: dict
    metrics: dict
    rng: jax.Array

    @classmethod
    def start(cls, data, obs, dropped, info, rng, reward=None, first=True, **metrics) -> EnvState:
        """An episode's first state (zero counters); extra task metrics go in `metrics`."""
        zero = jnp.float32(0.0)
        return cls(
            data=data,
            obs=obs,
            reward=zero if reward is None else reward,
            discount=jnp.float32(1.0),
            done=jnp.bool_(False),
            first=jnp.bool_(first),
            step=jnp.int32(0),
            info=info,
            metrics={"episode_return": zero, "episode_length": zero, "nonfinite": zero, "dropped": dropped, **metrics},
            rng=rng,
        )


def _id(model: mujoco.MjModel, objtype: str, name: str) -> int:
    kind = getattr(mujoco.mjtObj, f"mjOBJ_{objtype.upper()}")
    idx = mujoco.mj_name2id(model, kind, name)
    if idx < 0:
        raise KeyError(f"{objtype} {name!r} not in model")
    return idx


class Task:
    """Base class: subclasses set `domain`, the hooks below, and optionally `control_timestep`."""

    domain: str = ""
    task_name: str = ""
    control_timestep: float | None = None  # None: one physics step per control step
    default_camera: int = 0  # dm_control pixel wrappers render camera 0 (quadruped: 2)
    # (iterations, ls_iterations) of the domain's MJCF in MuJoCo Playground (google-deepmind/
    # mujoco_playground, _src/dm_control_suite/xmls/DOMAIN.xml), used with TaskConfig.solver
    # "playground"; None: the domain has no Playground port and keeps dm_control's.
    playground_solver: tuple[int, int] | None = None
    # (max_contact_points, max_geom_pairs) of the same MJCF, MJX's contact culling: per collision
    # function, only the max_geom_pairs closest geom pairs are tested and the max_contact_points
    # deepest contacts kept (mujoco/mjx/_src/collision_driver.py). Cheetah's 35 candidate contacts
    # become 6, which makes the constraint system ~6x smaller. None: no culling. Only where culled and
    # unculled step alike (tests/test_tasks.py): Playground's walker and hopper values do not.
    playground_contacts: tuple[int, int] | None = None

    def __init__(self, config: TaskConfig | None = None):
        self.config = config or TaskConfig()
        self.mj_model = self._build_model()
        self.mjx_model = mjx.put_model(self.mj_model)
        self.action_size = int(self.mj_model.nu)
        self.action_repeat = self.config.action_repeat
        self.episode_length = self.config.episode_length
        dt = float(self.mj_model.opt.timestep)
        ct = self.control_timestep or dt
        self.n_sub_steps = int(round(ct / dt))
        if abs(self.n_sub_steps * dt - ct) > 1e-8:
            raise ValueError(f"control timestep {ct} is not a multiple of physics timestep {dt}")
        self.camera = self.default_camera if self.config.camera is None else self.config.camera
        self.renderer = None
        if self.config.obs_type == "pixels":
            from tasks.render import Renderer

            self.renderer = Renderer(
                self.mj_model,
                width=self.config.image_size,
                height=self.config.image_size,
                camera=self.camera,
            )
        self._setup()

    # ----------------------------------------------------------------- hooks for subclasses
    def _edit_spec(self, spec: mujoco.MjSpec) -> None:
        """Edits the dm_control MJCF where MJX (or the task variant) needs it."""

    def _setup(self) -> None:
        """Resolves names to ids once (python ints) after the model is built."""

    def _initial_qpos(self, key: jax.Array, data: mjx.Data) -> tuple[mjx.Data, dict]:
        """Samples dm_control's initial-state distribution; returns (data, info)."""
        raise NotImplementedError

    def _reward(self, data: mjx.Data, info: dict) -> jax.Array:
        raise NotImplementedError

    def _observation(self, data: mjx.Data, info: dict) -> dict[str, jax.Array]:
        """dm_control's observation dict, in its key order."""
        raise NotImplementedError

    def _patch(self, data: mjx.Data, info: dict) -> mjx.Data:
        """Writes per-episode targets (kept in `info`, not in the shared model) into `data`."""
        return data

    def _info_from_physics(self, physics) -> dict:
        """Reads the per-episode targets from a dm_control Physics' model."""
        return {}

    def _empty_info(self) -> dict:
        """Info with the right structure (used for shapes; values are overwritten at reset)."""
        return {}

    # ----------------------------------------------------------------- model
    def _build_model(self) -> mujoco.MjModel:
        spec = mujoco.MjSpec.from_file(str(assets.domain_path(self.domain)))
        # The energy flag only feeds data.energy, which no DMC reward reads; MJX lacks it.
        spec.option.enableflags &= ~int(mujoco.mjtEnableBit.mjENBL_ENERGY)
        self._edit_spec(spec)
        if self.config.solver == "playground":
            if self.playground_solver is not None:
                spec.option.iterations, spec.option.ls_iterations = self.playground_solver
            if self.playground_contacts is not None:
                points, pairs = self.playground_contacts
                spec.add_numeric(name="max_contact_points", data=[points])
                spec.add_numeric(name="max_geom_pairs", data=[pairs])
        # MuJoCo deprecates the compiler's settotalmass (cheetah's XML has it: a warning and a
        # MUJOCO_LOG.TXT in the user's folder); the same masses set on the compiled model instead.
        total = spec.compiler.settotalmass
        if total > 0:
            spec.compiler.settotalmass = -1
        model = spec.compile()
        if total > 0:
            mujoco.mj_setTotalmass(model, total)
            mujoco.mj_setConst(model, mujoco.MjData(model))
        return model

    def id(self, objtype: str, name: str) -> int:
        return _id(self.mj_model, objtype, name)

    # ----------------------------------------------------------------- physics
    def _post_step(self, data: mjx.Data) -> mjx.Data:
        """Position and velocity stages for the new state (mj_step1 in dm_control's legacy step)."""
        m = self.mjx_model
        data = mjx.kinematics(m, data)
        data = mjx.com_pos(m, data)
        data = mjx.camlight(m, data)
        data = mjx.sensor_pos(m, data)
        data = mjx.com_vel(m, data)
        data = mjx.sensor_vel(m, data)
        return data

    def _physics_step(self, data: mjx.Data, n: int) -> mjx.Data:
        m = self.mjx_model
        return jax.lax.fori_loop(0, n, lambda _, d: mjx.step(m, d), data)

    def _fresh_data(self) -> mjx.Data:
        return mjx.make_data(self.mjx_model)

    def _finish(self, data: mjx.Data, info: dict) -> mjx.Data:
        return self._patch(mjx.forward(self.mjx_model, data), info)

    # ----------------------------------------------------------------- observations
    def state_observation(self, data: mjx.Data, info: dict) -> jax.Array:
        """dm_control's state observation flattened in its key order, float32 [obs_dim]."""
        parts = self._observation(data, info)
        return jnp.concatenate([jnp.ravel(jnp.asarray(v, jnp.float32)) for v in parts.values()])

    def observe(self, data: mjx.Data, info: dict, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Returns (obs, dropped) where dropped is 1.0 if this pixel frame was blanked."""
        if self.config.obs_type == "state":
            return self.state_observation(data, info), jnp.float32(0.0)
        assert self.renderer is not None  # pixel observations build one
        img = self.renderer.rgb(data)
        cfg = self.config
        k_drop, k_occ, k_pos = jax.random.split(key, 3)
        dropped = jnp.float32(0.0)
        if cfg.occluder_prob > 0:
            s = min(cfg.occluder_size, cfg.image_size)
            xy = jax.random.randint(k_pos, (2,), 0, cfg.image_size - s + 1)
            rows = jnp.arange(cfg.image_size)
            inside_r = (rows >= xy[0]) & (rows < xy[0] + s)
            inside_c = (rows >= xy[1]) & (rows < xy[1] + s)
            patch = inside_r[:, None] & inside_c[None, :]
            show = jax.random.bernoulli(k_occ, cfg.occluder_prob)
            img = jnp.where((patch & show)[..., None], jnp.uint8(128), img)
        if cfg.frame_dropout > 0:
            drop = jax.random.bernoulli(k_drop, cfg.frame_dropout)
            img = jnp.where(drop, jnp.zeros_like(img), img)
            dropped = drop.astype(jnp.float32)
        return img, dropped

    @property
    def observation_shape(self) -> tuple[int, ...]:
        if self.config.obs_type == "pixels":
            return (self.config.image_size, self.config.image_size, 3)
        data = self._finish(self._fresh_data(), self._empty_info())
        return (int(self.state_observation(data, self._empty_info()).shape[0]),)

    # ----------------------------------------------------------------- contract
    def reset(self, key: jax.Array) -> EnvState:
        """Samples an initial state (dm_control's distribution) and its first observation."""
        key, k_init, k_obs = jax.random.split(key, 3)
        data, info = self._initial_qpos(k_init, self._fresh_data())
        data = self._finish(data, info)
        obs, dropped = self.observe(data, info, k_obs)
        return EnvState.start(data, obs, dropped, info, key)

    def reward(self, state: EnvState) -> jax.Array:
        """The dm_control reward of a forwarded state."""
        return jnp.asarray(self._reward(state.data, state.info), jnp.float32)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        """One agent step: `action_repeat` control steps of `n_sub_steps` physics steps each.

        A non-finite physics state keeps the last finite state, ends the episode (so the next step
        resets it) and is counted in metrics["nonfinite"].
        """
        action = jnp.asarray(action)
        if action.shape != (self.action_size,):
            raise ValueError(
                f"{self.task_name}: action must have shape ({self.action_size},), got {tuple(action.shape)}"
            )
        info = state.info

        def control_step(data, _):
            data = self._physics_step(data, self.n_sub_steps)
            data = self._patch(self._post_step(data), info)
            return data, self._reward(data, info)

        data0 = state.data.replace(ctrl=action.astype(state.data.ctrl.dtype))
        data, rewards = jax.lax.scan(control_step, data0, None, length=self.action_repeat)
        reward = jnp.sum(rewards).astype(jnp.float32)
        finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
        finite &= jnp.isfinite(reward)
        return finish_step(state, data, reward, finite, self.observe, self.episode_length)

    def state_from_physics(self, physics, key: jax.Array | None = None) -> EnvState:
        """EnvState of a dm_control suite Physics: its full mjData (so derived quantities are
        exactly dm_control's) and the task's randomised targets read from its model."""
        info = {k: jnp.asarray(v, jnp.float32) for k, v in self._info_from_physics(physics).items()}
        mj_data = mujoco.MjData(self.mj_model)
        src = physics.data.ptr if hasattr(physics.data, "ptr") else physics.data
        for name in ("qpos", "qvel", "act", "ctrl"):
            getattr(mj_data, name)[:] = getattr(src, name)
        mujoco.mj_forward(self.mj_model, mj_data)
        # Keep dm_control's lagging acceleration-stage sensors (see module docstring).
        mj_data.sensordata[:] = src.sensordata
        key = jax.random.PRNGKey(0) if key is None else key
        return self._state_of(mjx.put_data(self.mj_model, mj_data), info, key)

    @functools.cached_property
    def _state_of(self):
        """(data, info, key) -> EnvState of that physics, jitted: one compile per task, where the
        same ops run one by one for every state otherwise (the parity tests convert hundreds)."""

        def state_of(data, info, key):
            data = self._patch(data, info)
            obs, dropped = self.observe(data, info, key)
            return EnvState.start(data, obs, dropped, info, key, reward=self.reward_from(data, info), first=False)

        return jax.jit(state_of)

    def reward_from(self, data: mjx.Data, info: dict) -> jax.Array:
        return jnp.asarray(self._reward(data, info), jnp.float32)

    # ----------------------------------------------------------------- helpers for subclasses
    def randomize_joints(self, key: jax.Array, qpos: jax.Array) -> jax.Array:
        """JAX port of dm_control's randomize_limited_and_rotational_joints (same distributions)."""
        m = self.mj_model
        keys = jax.random.split(key, max(m.njnt, 1))
        for j in range(m.njnt):
            jtype = m.jnt_type[j]
            adr = int(m.jnt_qposadr[j])
            lo, hi = (float(v) for v in m.jnt_range[j])
            k = keys[j]
            if m.jnt_limited[j]:
                if jtype in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
                    qpos = qpos.at[adr].set(jax.random.uniform(k, (), minval=lo, maxval=hi))
                elif jtype == mujoco.mjtJoint.mjJNT_BALL:
                    raise NotImplementedError("limited ball joints are not used by these tasks")
            else:
                if jtype == mujoco.mjtJoint.mjJNT_HINGE:
                    qpos = qpos.at[adr].set(jax.random.uniform(k, (), minval=-np.pi, maxval=np.pi))
                elif jtype == mujoco.mjtJoint.mjJNT_BALL:
                    q = jax.random.normal(k, (4,))
                    qpos = qpos.at[adr : adr + 4].set(q / jnp.linalg.norm(q))
                elif jtype == mujoco.mjtJoint.mjJNT_FREE:
                    # dm_control draws rand(4) (not randn) here; kept for identical statistics.
                    q = jax.random.uniform(k, (4,))
                    qpos = qpos.at[adr + 3 : adr + 7].set(q / jnp.linalg.norm(q))
        return qpos

    def in_contact(self, data: mjx.Data) -> jax.Array:
        """True if any contact is active (MuJoCo's ncon > 0) for a state after collision."""
        contact = data._impl.contact
        if contact.dist.shape[0] == 0:
            return jnp.bool_(False)
        return jnp.any(contact.dist < contact.includemargin)

    def collide(self, data: mjx.Data) -> mjx.Data:
        m = self.mjx_model
        data = mjx.kinematics(m, data)
        return mjx.collision(m, data)

    def rejection_sample(self, key, data, sample_fn, max_attempts: int = 1000) -> mjx.Data:
        """Redraws qpos with sample_fn(key, qpos) until no contact is active, as dm_control does."""

        def cond(carry):
            i, _, _, busy = carry
            return busy & (i < max_attempts)

        def body(carry):
            i, key, data, _ = carry
            key, k = jax.random.split(key)
            data = data.replace(qpos=sample_fn(k, data.qpos))
            return i + 1, key, data, self.in_contact(self.collide(data))

        init = (jnp.int32(0), key, data, jnp.bool_(True))
        _, _, data, _ = jax.lax.while_loop(cond, body, init)
        return data

    @property
    def control_dt(self) -> float:
        """Seconds per control step (physics steps per control step x the physics timestep)."""
        return float(self.mj_model.opt.timestep) * self.n_sub_steps

    def rollout_extras(self, data: mjx.Data) -> dict[str, jax.Array]:
        """What a rollout file keeps of each step's state (the viewer replays the pose from it)."""
        return {"qpos": data.qpos, "qvel": data.qvel}

    def describe(self) -> dict[str, Any]:
        return {
            "task": self.task_name,
            "action_size": self.action_size,
            "action_repeat": self.action_repeat,
            "episode_length": self.episode_length,
            "n_sub_steps": self.n_sub_steps,
            "camera": self.camera,
            "obs_type": self.config.obs_type,
        }


def _finite(x):
    """x with NaN and +-inf replaced by 0 (non-float leaves unchanged)."""
    if jnp.issubdtype(x.dtype, jnp.floating):
        return jnp.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0)
    return x


def finish_step(state: EnvState, data, reward, finite, observe, episode_length: int, metrics_of=None) -> EnvState:
    """The state after one agent step from `state` to `data` with `reward` (finite: bool []).

    A non-finite step falls back to the previous data, with any non-finite number in it zeroed (the
    input itself may be the bad one), earns 0 and ends the episode (BatchedEnv resets it on the
    next step). The new data is observed with `observe(data, info, key) -> (obs, dropped)`; the
    counters advance; `metrics_of(data)` adds a task's own metrics.
    """
    data = keep_finite(finite, data, state.data)
    reward = jnp.where(finite, reward, 0.0)
    rng, k_obs = jax.random.split(state.rng)
    obs, dropped = observe(data, state.info, k_obs)
    step = state.step + 1
    metrics = {
        "episode_return": state.metrics["episode_return"] + reward,
        "episode_length": state.metrics["episode_length"] + 1.0,
        "nonfinite": state.metrics["nonfinite"] + (~finite).astype(jnp.float32),
        "dropped": dropped,
        **(metrics_of(data) if metrics_of else {}),
    }
    return state.replace(
        data=data,
        obs=obs,
        reward=reward,
        discount=jnp.float32(1.0),
        done=(step >= episode_length) | ~finite,
        first=jnp.bool_(False),
        step=step,
        metrics=metrics,
        rng=rng,
    )


def keep_finite(finite: jax.Array, new, old):
    """The non-finite guard of a step: `new` where `finite` (bool []), else `old` with every NaN and
    +-inf zeroed (the previous state may itself be the bad one), leaf by leaf over a pytree."""
    return jax.tree.map(lambda n, o: jnp.where(finite, n, _finite(o)), new, old)


def sensor_slice(model: mujoco.MjModel, name: str) -> slice:
    """The sensordata slice of a named sensor (resolved once, a static python slice)."""
    i = _id(model, "sensor", name)
    adr, dim = int(model.sensor_adr[i]), int(model.sensor_dim[i])
    return slice(adr, adr + dim)


def xmat(data: mjx.Data, body: int) -> jax.Array:
    """Body orientation as a flat row-major [9] array (dm_control's xx, xy, xz, ..., zz)."""
    return data.xmat[body].reshape(9)


XX, XY, XZ, YX, YY, YZ, ZX, ZY, ZZ = range(9)
