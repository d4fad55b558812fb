"""Our renderer beside MuJoCo's on dm_control states: shared by the tests and bench/render_compare.

`reference_frames(name, n)` drives a dm_control suite env with random actions and returns, for n
states, MuJoCo's own 64x64 RGB and geom segmentation (OSMesa or EGL) together with the same states
as EnvStates (state observations), so that our renderer can be run on identical physics.
"""

from __future__ import annotations

import jax
import mujoco
import numpy as np


def reference_frames(name: str, n: int, seed: int = 0, stride: int = 7, size: int = 64):
    from dm_control import suite

    import tasks

    task = tasks.make(name, obs_type="pixels", image_size=size)
    # The states come from the same task with state observations: the renderer draws from their
    # data, so nothing needs the (compiled) pixel observation of each one.
    states_of = tasks.make(name, obs_type="state")
    cls = type(task)
    env = suite.load(cls.domain, name[len(cls.domain) + 1 :], task_kwargs={"random": seed})
    rng = np.random.default_rng(seed)
    spec = env.action_spec()
    physics = env.physics
    if physics.model.ngeom != task.mj_model.ngeom:
        raise RuntimeError(f"{name}: dm_control model has {physics.model.ngeom} geoms, ours {task.mj_model.ngeom}")
    renderer = mujoco.Renderer(physics.model.ptr, size, size)
    states: list = []
    rgbs: list[np.ndarray] = []
    segs: list[np.ndarray] = []
    env.reset()
    steps = 0
    while len(states) < n:
        ts = env.step(rng.uniform(spec.minimum, spec.maximum))
        steps += 1
        if ts.last():
            env.reset()
        if steps % stride:
            continue
        renderer.update_scene(physics.data.ptr, camera=task.camera)
        rgbs.append(renderer.render().copy())
        renderer.enable_segmentation_rendering()
        renderer.update_scene(physics.data.ptr, camera=task.camera)
        raw = renderer.render().copy()
        renderer.disable_segmentation_rendering()
        segs.append(np.where(raw[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), raw[..., 0], -1))
        states.append(states_of.state_from_physics(physics))
    renderer.close()
    batch = jax.tree.map(lambda *xs: np.stack(xs), *jax.device_get(states))  # on the host: one copy
    return task, batch, np.stack(rgbs), np.stack(segs)


def compare(name: str, n: int = 20, seed: int = 0):
    """Returns dict(iou [n], rgb_diff [n], missing: list of geom ids, ours_rgb, ref_rgb)."""
    task, batch, ref_rgb, ref_seg = reference_frames(name, n, seed)
    r = task.renderer
    # One program for both images (one compile; the ray casts they share are computed once).
    ours_seg, ours_rgb = (np.asarray(x) for x in jax.jit(jax.vmap(lambda d: (r.segmentation(d), r.rgb(d))))(batch.data))
    fa, fb = ours_seg >= 0, ref_seg >= 0
    iou = (fa & fb).sum((1, 2)) / np.maximum((fa | fb).sum((1, 2)), 1)
    missing = []
    for i in range(n):
        ids, counts = np.unique(ref_seg[i][ref_seg[i] >= 0], return_counts=True)
        for g, c in zip(ids, counts, strict=True):
            if c >= 20 and not (ours_seg[i] == g).any():
                missing.append((i, int(g)))
    diff = np.abs(ours_rgb.astype(np.float32) - ref_rgb.astype(np.float32)).mean((1, 2, 3))
    return {
        "iou": iou,
        "rgb_diff": diff,
        "missing": missing,
        "ours_rgb": ours_rgb,
        "ref_rgb": ref_rgb,
    }
