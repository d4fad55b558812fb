"""Renderer against MuJoCo's own renderer (OSMesa) on identical dm_control states."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import tasks
from elvis_mjx.render import Renderer
from elvis_mjx.render_check import compare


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
    state = jax.vmap(task.reset)(jax.random.split(jax.random.PRNGKey(0), 3))
    assert state.obs.shape == (3, 64, 64, 3) and state.obs.dtype == jnp.uint8
    assert np.asarray(state.obs).std() > 10  # not a blank frame


def test_frame_dropout_and_occluder_statistics():
    task = tasks.make("pendulum_swingup", obs_type="pixels", frame_dropout=0.3, occluder_prob=0.5)
    data = task.reset(jax.random.PRNGKey(0)).data
    keys = jax.random.split(jax.random.PRNGKey(1), 400)
    obs, dropped = jax.jit(jax.vmap(lambda k: task.observe(data, {}, k)))(keys)
    obs, dropped = np.asarray(obs), np.asarray(dropped)
    assert abs(dropped.mean() - 0.3) < 0.07
    np.testing.assert_array_equal(obs[dropped == 1].max(axis=(1, 2, 3)), 0)
    grey = (obs[dropped == 0] == 128).all(-1).sum((1, 2)) >= 16 * 16
    assert abs(grey.mean() - 0.5) < 0.1
