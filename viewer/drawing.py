"""What the viewer draws, computed on the CPU: geom meshes, poses from qpos, replayed planner modes.

Poses and mode replays use MuJoCo's C simulator on the task's own (MJX-edited) MjModel: the same
model and control timing as the MJX env (action_repeat x n_sub_steps physics steps per action), so a
mode's path is what that action sequence does from the rollout's state, without compiling anything.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import trimesh

_VISIBLE_GROUPS = (0, 1, 2)
BAR_FLOOR = 0.05  # the bars' span is at least this fraction of the largest |score| (mode_bars)


def mode_bars(scores: np.ndarray) -> np.ndarray:
    """Bar lengths in [0, 100] of the planner's mode scores [M]: the best mode full, each other mode
    short of full by its shortfall from the best over the span, the modes' range or BAR_FLOOR of the
    largest |score| where the range is narrower. Equal scores give equal (full) bars, and scores
    that differ in float noise (the same score in the labels' 4 digits) nearly equal ones, where a
    span of the range alone would stretch a difference of 1e-6 to full, half and empty bars. A
    non-finite score (the planner's -inf for a non-finite plan) gets an empty bar."""
    scores = np.asarray(scores, np.float64)
    finite = np.isfinite(scores)
    if not finite.any():
        return np.zeros(scores.shape)
    lo, hi = scores[finite].min(), scores[finite].max()
    span = max(hi - lo, BAR_FLOOR * max(abs(lo), abs(hi)))
    if span == 0.0:  # all finite scores equal (zero)
        return np.where(finite, 100.0, 0.0)
    return np.where(finite, 100.0 * (1.0 - (hi - np.where(finite, scores, hi)) / span), 0.0)


@dataclasses.dataclass(frozen=True)
class GeomMesh:
    geom: int
    name: str
    vertices: np.ndarray  # float32 [V, 3] in the geom frame
    faces: np.ndarray  # int32 [F, 3]
    rgb: tuple[int, int, int]
    opacity: float


def _mesh_for(m: mujoco.MjModel, g: int) -> trimesh.Trimesh | None:
    t, size = int(m.geom_type[g]), m.geom_size[g]
    G = mujoco.mjtGeom
    if t == G.mjGEOM_PLANE:
        sx = size[0] if size[0] > 0 else 2.0
        sy = size[1] if size[1] > 0 else 2.0
        return trimesh.creation.box(extents=(2 * sx, 2 * sy, 0.002))
    if t == G.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    if t == G.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=[12, 12])
    if t == G.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=16)
    if t == G.mjGEOM_BOX:
        return trimesh.creation.box(extents=2 * size)
    if t == G.mjGEOM_ELLIPSOID:
        s = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        s.apply_scale(size)
        return s
    return None  # meshes and height fields: not in the DMC task models


def geom_meshes(m: mujoco.MjModel) -> list[GeomMesh]:
    out = []
    for g in range(m.ngeom):
        if int(m.geom_group[g]) not in _VISIBLE_GROUPS:
            continue
        rgba = np.array(m.geom_rgba[g])
        mat = int(m.geom_matid[g])
        if mat >= 0 and np.allclose(rgba, [0.5, 0.5, 0.5, 1.0]):
            rgba = np.array(m.mat_rgba[mat])
        if rgba[3] <= 0:
            continue
        mesh = _mesh_for(m, g)
        if mesh is None:
            continue
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
        rgb = np.clip(rgba[:3] * 255, 0, 255)
        out.append(
            GeomMesh(
                g,
                name,
                np.asarray(mesh.vertices, np.float32),
                np.asarray(mesh.faces, np.int32),
                (int(rgb[0]), int(rgb[1]), int(rgb[2])),
                float(rgba[3]),
            )
        )
    return out


def mat_to_wxyz(mats: np.ndarray) -> np.ndarray:
    """[N, 9] row-major rotation matrices -> [N, 4] quaternions (w, x, y, z)."""
    q = np.zeros((mats.shape[0], 4))
    for i, mat in enumerate(mats):
        mujoco.mju_mat2Quat(q[i], np.asarray(mat, np.float64))
    return q


class Kinematics:
    """Geom poses for a qpos, and simulated paths of action sequences, on one MjModel."""

    def __init__(self, m: mujoco.MjModel, steps_per_action: int):
        self.m = m
        self.d = mujoco.MjData(m)
        self.steps_per_action = steps_per_action
        # Follow the body the cameras track: the first child of the world (torso, cart, ...).
        children = [b for b in range(1, m.nbody) if m.body_parentid[b] == 0]
        self.track_body = children[0] if children else 0

    def poses(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(geom positions [ngeom, 3], quaternions [ngeom, 4]) for a qpos."""
        self.d.qpos[:] = qpos
        mujoco.mj_kinematics(self.m, self.d)
        return self.d.geom_xpos.copy(), mat_to_wxyz(self.d.geom_xmat)

    def replay(self, qpos: np.ndarray, qvel: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Tracked-body positions [H + 1, 3] while executing actions [H, A] from (qpos, qvel)."""
        d = self.d
        mujoco.mj_resetData(self.m, d)
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_forward(self.m, d)
        path = [d.xpos[self.track_body].copy()]
        for a in actions:
            d.ctrl[:] = np.clip(a, -1.0, 1.0)
            for _ in range(self.steps_per_action):
                mujoco.mj_step(self.m, d)
            path.append(d.xpos[self.track_body].copy())
        return np.asarray(path)


def spray_replay(task, qpos: np.ndarray, qvel: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Nozzle positions [H + 1, 2] for sand_spray: the task's velocity-lag model, wall included."""
    c = task.config
    half = c.panel_size / 2 + c.workspace_margin
    pos, vel = np.array(qpos, np.float64), np.array(qvel, np.float64)
    path = [pos.copy()]
    for a in actions:
        v_cmd = np.clip(a[:2], -1, 1) * c.max_speed
        for _ in range(task.action_repeat):
            vel = vel + c.speed_lag * (v_cmd - vel)
            new = np.clip(pos + vel * c.control_dt, -half, half)
            vel = np.where(new != pos + vel * c.control_dt, 0.0, vel)
            pos = new
        path.append(pos.copy())
    return np.asarray(path)


def heightmap_mesh(height: np.ndarray, panel_size: float, z_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """A triangle mesh (vertices [G*G, 3], faces) of a heightmap [G, G] centred on the origin."""
    g = height.shape[0]
    xs = (np.arange(g) + 0.5) / g * panel_size - panel_size / 2
    x, y = np.meshgrid(xs, xs)
    verts = np.stack([x, y, height * z_scale], -1).reshape(-1, 3).astype(np.float32)
    idx = np.arange(g * g).reshape(g, g)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    faces = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    return verts, faces.astype(np.int32)
