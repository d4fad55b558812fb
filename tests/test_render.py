"""Renderer against MuJoCo's own renderer (OSMesa) on identical dm_control states."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import tasks
from tasks.render import Renderer
from tasks.render_check import compare


@pytest.mark.parametrize("name", tasks.DMC_TASKS)
def test_segmentation_matches_mujoco(name):
    res = compare(name, n=20)
    assert res["iou"].mean() >= 0.90, f"mean foreground IoU {res['iou'].mean():.3f}"
    assert not res["missing"], f"geoms MuJoCo shows (>= 20 px) that we miss: {res['missing']}"


def test_unsupported_geom_is_a_clear_error():
    xml = """<mujoco><asset><hfield name="h" nrow="4" ncol="4" size="1 1 1 1"/></asset>
    <worldbody><camera name="c" pos="0 0 3"/><geom name="bumps" type="hfield" hfield="h"/></worldbody></mujoco>"""
    with pytest.raises(ValueError, match="bumps.*HFIELD"):
        Renderer(mujoco.MjModel.from_xml_string(xml))


def test_primitives_from_a_known_camera():
    """One of each primitive straight below a top-down camera lands on the expected pixels."""
    xml = """<mujoco><worldbody>
      <camera name="top" pos="0 0 10" xyaxes="1 0 0 0 1 0" fovy="45"/>
      <geom name="floor" type="plane" size="0 0 1" rgba="0.2 0.2 0.2 1"/>
      <geom name="sphere" type="sphere" pos="-2 2 0.5" size="0.5" rgba="1 0 0 1"/>
      <geom name="box" type="box" pos="2 2 0.5" size="0.5 0.5 0.5" rgba="0 1 0 1"/>
      <geom name="cyl" type="cylinder" pos="-2 -2 0.5" size="0.5 0.5" rgba="0 0 1 1"/>
      <geom name="caps" type="capsule" pos="2 -2 0.5" size="0.3 0.5" rgba="1 1 0 1"/>
      <geom name="ell" type="ellipsoid" pos="0 0 0.5" size="0.6 0.3 0.3" rgba="1 0 1 1"/>
      <geom name="ghost" type="sphere" pos="0 2 0.5" size="0.5" rgba="1 1 1 0"/>
    </worldbody></mujoco>"""
    from mujoco import mjx

    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    r = Renderer(m, 64, 64, camera=0)
    seg = np.asarray(jax.jit(r.segmentation)(mjx.put_data(m, d)))
    # pixel of world point (x, y) at height ~1 seen from z=10: focal = 32 / tan(22.5 deg)
    f = 32 / np.tan(np.deg2rad(22.5))

    def px(x, y, z=1.0):
        return int(32 - y * f / (10 - z)), int(32 + x * f / (10 - z))

    for name, (x, y) in {
        "sphere": (-2, 2),
        "box": (2, 2),
        "cyl": (-2, -2),
        "caps": (2, -2),
        "ell": (0, 0),
    }.items():
        gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
        assert seg[px(x, y)] == gid, name
    assert seg[px(0, 2)] == 0  # the alpha-0 geom is skipped: floor shows through
    assert seg[px(0, 0.6, 0)] == 0  # beside the ellipsoid's short axis: floor
    assert seg[px(0.5, 0, 0.5)] == mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "ell")


def test_rgb_is_uint8_and_vmaps():
    task = tasks.make("cartpole_balance", obs_type="pixels")
    state = jax.jit(jax.vmap(task.reset))(jax.random.split(jax.random.PRNGKey(0), 3))
    assert state.obs.shape == (3, 64, 64, 3) and state.obs.dtype == jnp.uint8
    assert np.asarray(state.obs).std() > 10  # not a blank frame


def test_frame_dropout_and_occluder_statistics():
    task = tasks.make("pendulum_swingup", obs_type="pixels", frame_dropout=0.3, occluder_prob=0.5)
    data = jax.jit(task.reset)(jax.random.PRNGKey(0)).data
    keys = jax.random.split(jax.random.PRNGKey(1), 400)
    obs, dropped = jax.jit(jax.vmap(lambda k: task.observe(data, {}, k)))(keys)
    obs, dropped = np.asarray(obs), np.asarray(dropped)
    assert abs(dropped.mean() - 0.3) < 0.07
    np.testing.assert_array_equal(obs[dropped == 1].max(axis=(1, 2, 3)), 0)
    grey = (obs[dropped == 0] == 128).all(-1).sum((1, 2)) >= 16 * 16
    assert abs(grey.mean() - 0.5) < 0.1


@pytest.mark.parametrize("kind", ["sphere", "capsule", "cylinder", "box", "ellipsoid"])
def test_hit_distance_matches_a_ray_march(kind):
    """Analytic first-hit distances against marching each ray through the primitive's signed field."""
    from tasks import render

    rng = np.random.default_rng(0)
    size = {"sphere": (0.5, 0, 0), "capsule": (0.3, 0.7, 0), "cylinder": (0.4, 0.6, 0)}.get(kind, (0.5, 0.3, 0.4))
    o = rng.normal(size=(3000, 3)) * 1.5
    o = o[np.linalg.norm(o, axis=1) > 1.8]
    d = rng.normal(size=o.shape) * 0.5 - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    prim = render._Prim(kind, 0, False, size, (1, 1, 1, 1), 0.5, 0.5, 0.0, -1, (1.0, 1.0), False)
    t = np.asarray(render._intersect(prim, jnp.asarray(o, jnp.float32), jnp.asarray(d, jnp.float32))[0])
    ts = np.linspace(0.0, 8.0, 8001)
    p = o[:, None, :] + ts[None, :, None] * d[:, None, :]
    s = np.asarray(size)
    if kind == "sphere":
        inside = np.linalg.norm(p, axis=-1) < s[0]
    elif kind == "ellipsoid":
        inside = np.sum((p / s) ** 2, -1) < 1
    elif kind == "box":
        inside = np.all(np.abs(p) < s, -1)
    elif kind == "cylinder":
        inside = (np.linalg.norm(p[..., :2], axis=-1) < s[0]) & (np.abs(p[..., 2]) < s[1])
    else:
        axis = np.stack([0 * p[..., 0], 0 * p[..., 0], np.clip(p[..., 2], -s[1], s[1])], -1)
        inside = np.linalg.norm(p - axis, axis=-1) < s[0]
    t_ref = np.where(inside.any(1), ts[np.argmax(inside, 1)], np.inf)
    hit, hit_ref = t < 1e9, np.isfinite(t_ref)
    assert hit_ref.sum() > 200  # the rays aim near the primitive: many hit
    # Grazing rays can disagree at the march's resolution; anything else is a bug.
    assert (hit != hit_ref).mean() < 0.005
    both = hit & hit_ref
    np.testing.assert_allclose(t[both], t_ref[both], atol=2e-3)
