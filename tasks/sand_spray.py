"""Sand spraying: a nozzle deposits granular material on a panel; the goal is an even layer.

The paper's second benchmark (Section V-B) is a hand-designed deposition simulator, not a physics
engine; this is ours, designed from the same domain knowledge, in JAX and under the Task contract
(`reset`, `step`, `EnvState`, uint8 [64, 64, 3] observations), so the same training loop runs it.

Units: metres, seconds, cubic metres. The panel is `panel_size` x `panel_size` (default 1 m), a
`grid` x `grid` heightmap (cell side dx = panel_size / grid); heights are layer thickness in metres.

Per control step (`control_dt`, action_repeat per agent step):
  1. Nozzle: the action in [-1, 1]^2 commands a planar velocity (times `max_speed`) reached through a
     first-order lag; the nozzle stays inside the workspace (the panel plus `workspace_margin`).
     With `flow_control` a third action component sets the flow in [0, 1] of the full rate.
  2. Deposition: volume rate * flow * dt leaves the nozzle with a Gaussian footprint (std `spray_sigma`).
     The share of the footprint over panel cells lands there; the rest misses the panel and is waste.
     Sprayed volume = volume on the panel + volume off it, exactly (float rounding aside).
  3. Relaxation: where the slope between neighbouring cells exceeds tan(angle of repose), material
     flows downhill (symmetric pairwise fluxes, so it conserves volume; the panel edge is closed).
Observation (uint8 [64, 64, 3]; the heightmap is resampled to the image size if they differ):
  ch 0: measured height (true height + Gaussian sensor noise), 0..255 over 0..2 x target thickness,
        0 where unobserved;  ch 1: 255 where the cell is observed, 0 where hidden;
  ch 2: the nozzle's position as a small blob.
  Hidden cells: a dust plume around the nozzle (radius `dust_radius`, each cell in it hidden with
  probability `dust_density`) and independent sensor dropout (`dropout_rate`).
Reward per agent step: 100 x (reduction of the mean |height - target| / target) minus
  100 x `waste_weight` x (volume that missed the panel / desired volume).
Metrics (AREPO's surface-quality definitions, as the paper reports them):
  R_rms [mm]: RMS of height deviations from the mean surface height, over the panel.
  R_t [mm]:  peak-to-valley height difference over the panel.
  r_wv [%]:  wasted volume / desired volume; waste = volume off the panel + volume above the target
             thickness. Desired volume = panel area x target thickness.
Domain randomisation (per episode, on by default): the deposition rate, the spray spread and the
dust density are scaled by factors drawn uniformly from [1 - randomize, 1 + randomize].
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from tasks.base import EnvState, finish_step


@dataclasses.dataclass(frozen=True)
class SandSprayConfig:
    obs_type: str = "pixels"  # only pixels: the heightmap image
    image_size: int = 64
    action_repeat: int = 2
    episode_length: int = 150  # agent steps (30 s at control_dt 0.1 and action_repeat 2)
    frame_dropout: float = 0.0  # probability that a whole frame is blanked (as for the DMC tasks)
    grid: int = 64  # heightmap cells per side
    panel_size: float = 1.0  # m
    workspace_margin: float = 0.1  # m the nozzle may travel beyond the panel edge
    target_thickness: float = 0.02  # m
    control_dt: float = 0.1  # s per control step
    max_speed: float = 0.5  # m/s
    speed_lag: float = 0.5  # fraction of the commanded velocity change reached per control step
    deposition_rate: float = 0.02 / 30.0  # m^3/s: the desired volume in 30 s
    spray_sigma: float = 0.06  # m, std of the Gaussian footprint
    repose_deg: float = 35.0  # angle of repose
    relax_iters: int = 4  # relaxation sweeps per control step
    flow_control: bool = False  # add a flow command as a third action component
    dust_radius: float = 0.15  # m
    dust_density: float = 0.6  # probability that a cell inside the plume is hidden
    dropout_rate: float = 0.05  # probability that any cell is hidden (sensor dropout)
    sensor_noise: float = 0.001  # m, std of the measurement noise
    randomize: float = 0.1  # relative half-width of the per-episode domain randomisation
    waste_weight: float = 1.0

    def __post_init__(self):
        if self.obs_type != "pixels":
            raise ValueError("sand_spray only has pixel (heightmap image) observations")
        for name in ("action_repeat", "episode_length", "grid", "relax_iters", "image_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("frame_dropout", "dust_density", "dropout_rate"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {getattr(self, name)}")
        if not 0.0 <= self.randomize < 1.0:
            raise ValueError(f"randomize must be in [0, 1), got {self.randomize}")


class SprayData(struct.PyTreeNode):
    """Physical state of one env. `qpos`/`qvel` name the nozzle so rollouts record it like DMC."""

    height: jax.Array  # float32 [G, G] layer thickness, m
    qpos: jax.Array  # float32 [2] nozzle position (x, y), m, panel centre at 0
    qvel: jax.Array  # float32 [2] nozzle velocity, m/s
    sprayed: jax.Array  # float32 [] volume sprayed this episode, m^3
    waste_off: jax.Array  # float32 [] volume that missed the panel, m^3


def surface_metrics(height: jax.Array, target: float, waste_off: jax.Array, cell_area: float) -> dict:
    """R_rms [mm], R_t [mm], r_wv [%] of a heightmap [G, G] (metres); see the module docstring."""
    mean = jnp.mean(height)
    desired = target * cell_area * height.size
    over = jnp.sum(jnp.maximum(height - target, 0.0)) * cell_area
    return {
        "r_rms_mm": 1e3 * jnp.sqrt(jnp.mean((height - mean) ** 2)),
        "r_t_mm": 1e3 * (jnp.max(height) - jnp.min(height)),
        "r_wv_pct": 100.0 * (waste_off + over) / desired,
    }


def relax(height: jax.Array, max_step: float, iters: int) -> jax.Array:
    """Moves material downhill where neighbour differences exceed `max_step` (volume-conserving)."""

    def sweep(_, h):
        dx = h[:, 1:] - h[:, :-1]  # > 0: right cell higher
        fx = 0.25 * jnp.sign(dx) * jnp.maximum(jnp.abs(dx) - max_step, 0.0)
        h = h.at[:, :-1].add(fx).at[:, 1:].add(-fx)
        dy = h[1:, :] - h[:-1, :]
        fy = 0.25 * jnp.sign(dy) * jnp.maximum(jnp.abs(dy) - max_step, 0.0)
        return h.at[:-1, :].add(fy).at[1:, :].add(-fy)

    return jax.lax.fori_loop(0, iters, sweep, height)


class SandSpray:
    """The sand-spraying task (see the module docstring). Same contract as `tasks.base.Task`."""

    domain = "sand_spray"
    task_name = "sand_spray"

    @staticmethod
    def default_config() -> SandSprayConfig:
        return SandSprayConfig()

    def __init__(self, config: SandSprayConfig | None = None):
        self.config = c = config or SandSprayConfig()
        self.action_size = 3 if c.flow_control else 2
        self.action_repeat = c.action_repeat
        self.episode_length = c.episode_length
        self.dx = c.panel_size / c.grid
        self.cell_area = self.dx**2
        self.desired_volume = c.target_thickness * c.panel_size**2
        centres = (jnp.arange(c.grid) + 0.5) * self.dx - c.panel_size / 2
        # Cell (row i, col j) is at x = centres[j], y = centres[i].
        self._cx, self._cy = jnp.meshgrid(centres, centres)
        self._half_ws = c.panel_size / 2 + c.workspace_margin
        self._max_step = float(jnp.tan(jnp.deg2rad(c.repose_deg))) * self.dx

    @property
    def observation_shape(self) -> tuple[int, ...]:
        return (self.config.image_size, self.config.image_size, 3)

    @property
    def control_dt(self) -> float:
        return self.config.control_dt

    # ------------------------------------------------------------------ pieces
    def footprint(self, pos: jax.Array, sigma: jax.Array) -> jax.Array:
        """Share of one sprayed unit landing on each panel cell [G, G] (sums to <= 1)."""
        d2 = (self._cx - pos[0]) ** 2 + (self._cy - pos[1]) ** 2
        w = jnp.exp(-d2 / (2 * sigma**2)) * self.cell_area / (2 * jnp.pi * sigma**2)
        return w / jnp.maximum(jnp.sum(w), 1.0)  # a fine grid may sum a hair above 1

    def hidden_mask(self, key: jax.Array, pos: jax.Array, dust_density: jax.Array) -> jax.Array:
        """bool [G, G]: cells the sensor cannot see (dust plume around the nozzle, dropout)."""
        c = self.config
        k_dust, k_drop = jax.random.split(key)
        near = (self._cx - pos[0]) ** 2 + (self._cy - pos[1]) ** 2 < c.dust_radius**2
        dust = near & jax.random.bernoulli(k_dust, dust_density, near.shape)
        drop = jax.random.bernoulli(k_drop, c.dropout_rate, near.shape)
        return dust | drop

    def observe(self, data: SprayData, info: dict, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        c = self.config
        k_mask, k_noise, k_frame = jax.random.split(key, 3)
        hidden = self.hidden_mask(k_mask, data.qpos, info["dust_density"])
        measured = data.height + c.sensor_noise * jax.random.normal(k_noise, data.height.shape)
        h_img = jnp.where(hidden, 0.0, jnp.clip(measured / (2 * c.target_thickness), 0.0, 1.0))
        d2 = (self._cx - data.qpos[0]) ** 2 + (self._cy - data.qpos[1]) ** 2
        nozzle = jnp.exp(-d2 / (2 * (2 * self.dx) ** 2))
        img = jnp.stack([h_img, (~hidden).astype(jnp.float32), nozzle], -1)
        if c.image_size != c.grid:
            img = jax.image.resize(img, (c.image_size, c.image_size, 3), "linear")
        img = jnp.round(img * 255.0).astype(jnp.uint8)
        dropped = jnp.float32(0.0)
        if c.frame_dropout > 0:
            drop = jax.random.bernoulli(k_frame, c.frame_dropout)
            img = jnp.where(drop, jnp.zeros_like(img), img)
            dropped = drop.astype(jnp.float32)
        return img, dropped

    def deviation(self, height: jax.Array) -> jax.Array:
        """Mean |height - target| / target over the panel (1 for a bare panel)."""
        t = self.config.target_thickness
        return jnp.mean(jnp.abs(height - t)) / t

    def metrics_of(self, data: SprayData) -> dict:
        return surface_metrics(data.height, self.config.target_thickness, data.waste_off, self.cell_area)

    def _control_step(self, data: SprayData, action: jax.Array, info: dict) -> SprayData:
        c = self.config
        a = jnp.clip(action, -1.0, 1.0)
        v_cmd = a[:2] * c.max_speed
        vel = data.qvel + c.speed_lag * (v_cmd - data.qvel)
        pos = data.qpos + vel * c.control_dt
        clipped = jnp.clip(pos, -self._half_ws, self._half_ws)
        vel = jnp.where(clipped != pos, 0.0, vel)  # stopped by the workspace wall
        flow = (a[2] + 1.0) / 2.0 if c.flow_control else 1.0
        amount = c.deposition_rate * info["rate_scale"] * flow * c.control_dt
        w = self.footprint(clipped, c.spray_sigma * info["sigma_scale"])
        on_panel = amount * jnp.sum(w)
        height = relax(data.height + amount * w / self.cell_area, self._max_step, c.relax_iters)
        return SprayData(
            height=height,
            qpos=clipped,
            qvel=vel,
            sprayed=data.sprayed + amount,
            waste_off=data.waste_off + (amount - on_panel),
        )

    # ------------------------------------------------------------------ contract
    def reset(self, key: jax.Array) -> EnvState:
        c = self.config
        key, k_pos, k_rand, k_obs = jax.random.split(key, 4)
        lo, hi = 1.0 - c.randomize, 1.0 + c.randomize
        scales = jax.random.uniform(k_rand, (3,), minval=lo, maxval=hi)
        info = {
            "rate_scale": scales[0],
            "sigma_scale": scales[1],
            "dust_density": jnp.clip(c.dust_density * scales[2], 0.0, 1.0),
        }
        data = SprayData(
            height=jnp.zeros((c.grid, c.grid), jnp.float32),
            qpos=jax.random.uniform(k_pos, (2,), minval=-self._half_ws, maxval=self._half_ws),
            qvel=jnp.zeros((2,), jnp.float32),
            sprayed=jnp.float32(0.0),
            waste_off=jnp.float32(0.0),
        )
        obs, dropped = self.observe(data, info, k_obs)
        return EnvState.start(data, obs, dropped, info, key, **self.metrics_of(data))

    def reward_between(self, before: SprayData, after: SprayData) -> jax.Array:
        c = self.config
        gain = self.deviation(before.height) - self.deviation(after.height)
        waste = (after.waste_off - before.waste_off) / self.desired_volume
        return (100.0 * (gain - c.waste_weight * waste)).astype(jnp.float32)

    def reward(self, state: EnvState) -> jax.Array:
        """Reward of the last step can't be recomputed from one state; this is the state's own."""
        return state.reward

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        action = jnp.asarray(action)
        if action.shape != (self.action_size,):
            raise ValueError(f"sand_spray: action must have shape ({self.action_size},), got {tuple(action.shape)}")

        def control(d, _):
            return self._control_step(d, action, state.info), None

        data, _ = jax.lax.scan(control, state.data, None, length=self.action_repeat)
        reward = self.reward_between(state.data, data)
        finite = jnp.all(jnp.isfinite(data.height)) & jnp.all(jnp.isfinite(data.qpos))
        return finish_step(state, data, reward, finite, self.observe, self.episode_length, self.metrics_of)

    def rollout_extras(self, data: SprayData) -> dict[str, jax.Array]:
        """The nozzle's pose and the heightmap, for the viewer."""
        return {"qpos": data.qpos, "qvel": data.qvel, "height": data.height}

    def describe(self) -> dict[str, Any]:
        return {"task": self.task_name, **dataclasses.asdict(self.config)}


def raster_path(task: SandSpray, lines: int = 8) -> jax.Array:
    """Waypoints [2 * lines, 2] of a boustrophedon over the panel, lines along x, spaced evenly in y."""
    c = task.config
    half = c.panel_size / 2
    ys = -half + (jnp.arange(lines) + 0.5) * c.panel_size / lines
    starts = jnp.where(jnp.arange(lines) % 2 == 0, -half, half)
    pts = jnp.stack([jnp.stack([starts, ys], -1), jnp.stack([-starts, ys], -1)], 1)
    return pts.reshape(-1, 2)


class RasterState(struct.PyTreeNode):
    waypoint: jax.Array  # int32 [] index of the waypoint being approached


def raster_controller(task: SandSpray, lines: int = 8):
    """A scripted baseline: follow the boustrophedon at the speed that spans the episode.

    Returns (init() -> RasterState, act(RasterState, EnvState) -> (action [2], RasterState)).
    """
    c = task.config
    path = raster_path(task, lines)
    length = lines * c.panel_size + (lines - 1) * c.panel_size / lines
    duration = task.episode_length * task.action_repeat * c.control_dt
    speed = min(c.max_speed, 1.1 * length / duration)  # 10% slack for the approach
    reach = speed * c.control_dt * task.action_repeat

    def init() -> RasterState:
        return RasterState(jnp.int32(0))

    def act(ctrl: RasterState, state: EnvState):
        pos = state.data.qpos
        idx = jnp.minimum(ctrl.waypoint, path.shape[0] - 1)
        to = path[idx] - pos
        dist = jnp.linalg.norm(to)
        idx = jnp.where((dist < reach) & (ctrl.waypoint < path.shape[0] - 1), idx + 1, idx)
        to = path[idx] - pos
        v = to / jnp.maximum(jnp.linalg.norm(to), 1e-6) * jnp.minimum(speed, jnp.linalg.norm(to) / (c.control_dt))
        action = jnp.clip(v / c.max_speed, -1.0, 1.0)
        if c.flow_control:
            action = jnp.concatenate([action, jnp.ones((1,))])
        return action, RasterState(idx)

    return init, act


def run_controller(task: SandSpray, key: jax.Array, raster: bool, steps: int | None = None) -> EnvState:
    """One episode (or `steps` agent steps) under the raster controller or uniform random actions;
    returns the final EnvState (its metrics hold the surface quality). jit/vmap-able."""
    init, act = raster_controller(task)

    def body(c, k):
        s, r = c
        a, r = act(r, s)
        if not raster:
            a = jax.random.uniform(k, (task.action_size,), minval=-1, maxval=1)
        return (task.step(s, a), r), None

    s = task.reset(key)
    n = task.episode_length if steps is None else steps
    return jax.lax.scan(body, (s, init()), jax.random.split(key, n))[0][0]


TASKS = [SandSpray]
