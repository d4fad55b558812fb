"""The sand-spraying task: analytic metrics, volume conservation, occlusion statistics, batching."""

from __future__ import annotations

import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tasks
from tasks.batched import BatchedEnv
from tasks.sand_spray import relax, run_controller, surface_metrics

T = 0.02  # target thickness, m
AREA = (1.0 / 64) ** 2


def test_flat_surface_has_zero_roughness():
    m = surface_metrics(jnp.full((64, 64), T), T, jnp.float32(0.0), AREA)
    assert float(m["r_rms_mm"]) == pytest.approx(0.0, abs=1e-6)
    assert float(m["r_t_mm"]) == pytest.approx(0.0, abs=1e-6)
    assert float(m["r_wv_pct"]) == pytest.approx(0.0, abs=1e-4)


def test_sinusoid_has_known_rms_and_peak_to_valley():
    amp = 0.004  # 4 mm; four full periods along each row, sampled at both extremes
    j = jnp.arange(64)
    h = T + amp * jnp.cos(2 * jnp.pi * 4 * j / 64)[None, :] * jnp.ones((64, 1))
    m = surface_metrics(h, T, jnp.float32(0.0), AREA)
    assert float(m["r_rms_mm"]) == pytest.approx(4.0 / np.sqrt(2), rel=1e-4)
    assert float(m["r_t_mm"]) == pytest.approx(8.0, rel=1e-4)


def test_overspray_has_known_waste_ratio():
    desired = T * AREA * 64 * 64
    # 50% too thick everywhere, and 10% of the desired volume sprayed off the panel.
    m = surface_metrics(jnp.full((64, 64), 1.5 * T), T, jnp.float32(0.1 * desired), AREA)
    assert float(m["r_wv_pct"]) == pytest.approx(60.0, rel=1e-4)
    # Below the target nothing is waste.
    m = surface_metrics(jnp.full((64, 64), 0.5 * T), T, jnp.float32(0.0), AREA)
    assert float(m["r_wv_pct"]) == pytest.approx(0.0, abs=1e-4)


def test_relaxation_conserves_volume_and_flattens_steep_piles():
    h = jnp.zeros((32, 32)).at[16, 16].set(0.05)
    max_step = 0.01
    out = relax(h, max_step, 200)
    assert float(out.sum()) == pytest.approx(0.05, rel=1e-5)
    assert float(jnp.max(jnp.abs(jnp.diff(out, axis=0)))) < 1.05 * max_step
    assert float(jnp.max(jnp.abs(jnp.diff(out, axis=1)))) < 1.05 * max_step
    assert float(out.min()) >= 0.0


def test_sprayed_volume_equals_panel_plus_waste():
    task = tasks.make("sand_spray")
    s = jax.jit(lambda k: run_controller(task, k, False, steps=150))(jax.random.PRNGKey(3))
    on_panel = float(jnp.sum(s.data.height)) * task.cell_area
    sprayed, waste = float(s.data.sprayed), float(s.data.waste_off)
    assert sprayed > 0.01 and waste > 0
    assert on_panel + waste == pytest.approx(sprayed, rel=1e-5)


def test_occlusion_masks_have_configured_statistics():
    keys = jax.random.split(jax.random.PRNGKey(0), 64)
    # A plume covering the whole panel: the hidden fraction is the dust density.
    task = tasks.make("sand_spray", dust_radius=5.0, dust_density=0.3, dropout_rate=0.0)
    masks = jax.vmap(lambda k: task.hidden_mask(k, jnp.zeros(2), jnp.float32(0.3)))(keys)
    assert float(masks.mean()) == pytest.approx(0.3, abs=0.01)
    # Dropout alone.
    task = tasks.make("sand_spray", dust_density=0.0, dropout_rate=0.1)
    masks = jax.vmap(lambda k: task.hidden_mask(k, jnp.zeros(2), jnp.float32(0.0)))(keys)
    assert float(masks.mean()) == pytest.approx(0.1, abs=0.01)
    # A small plume: dense near the nozzle, nothing outside its radius.
    task = tasks.make("sand_spray", dust_radius=0.15, dust_density=1.0, dropout_rate=0.0)
    pos = jnp.array([0.2, -0.1])
    mask = task.hidden_mask(jax.random.PRNGKey(1), pos, jnp.float32(1.0))
    d = jnp.sqrt((task._cx - pos[0]) ** 2 + (task._cy - pos[1]) ** 2)
    assert bool(jnp.all(mask == (d < 0.15)))
    # The observation marks exactly the hidden cells as unobserved (channel 1) with zero height.
    s = task.reset(jax.random.PRNGKey(2))
    obs = np.asarray(s.obs)
    assert set(np.unique(obs[..., 1])) <= {0, 255}
    assert np.all(obs[..., 0][obs[..., 1] == 0] == 0)


def test_determinism_for_a_key():
    task = tasks.make("sand_spray")
    f = jax.jit(lambda k: run_controller(task, k, False, steps=20))
    a, b = f(jax.random.PRNGKey(5)), f(jax.random.PRNGKey(5))
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    c = f(jax.random.PRNGKey(6))
    assert not np.array_equal(np.asarray(a.obs), np.asarray(c.obs))


def test_batched_reset_step_and_autoreset():
    env = BatchedEnv(tasks.make("sand_spray", episode_length=5), 4)

    @jax.jit
    def run(key):
        s = env.reset(key)

        def body(s, k):
            s = env.step(s, jax.random.uniform(k, (4, 2), minval=-1, maxval=1))
            return s, (s.first, s.done, s.reward, s.step)

        return jax.lax.scan(body, s, jax.random.split(key, 12))[1]

    first, done, reward, step = (np.asarray(x) for x in run(jax.random.PRNGKey(0)))
    assert first.shape == (12, 4)
    # Steps 1..5, done at 5, reset (first, step 0) on the next call, then 1..5 again.
    np.testing.assert_array_equal(step[:, 0], [1, 2, 3, 4, 5, 0, 1, 2, 3, 4, 5, 0])
    np.testing.assert_array_equal(done[:, 0], step[:, 0] == 5)
    np.testing.assert_array_equal(first[:, 0], step[:, 0] == 0)
    assert np.all(np.isfinite(reward))


def test_raster_beats_random_on_all_three_metrics():
    task = tasks.make("sand_spray")
    keys = jax.random.split(jax.random.PRNGKey(1), 8)
    res = {}
    for raster in (True, False):
        s = jax.jit(jax.vmap(lambda k, r=raster: run_controller(task, k, r)))(keys)
        res[raster] = {k: float(np.mean(s.metrics[k])) for k in ("r_rms_mm", "r_t_mm", "r_wv_pct")}
    for k in res[True]:
        assert res[True][k] < res[False][k], (k, res)


def test_train_cli_runs_on_sand_spray(tmp_path):
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
    import train

    rc = train.main(
        [
            "--task=sand_spray",
            "--preset=tiny",
            "--num-envs=2",
            "--steps=100",
            "--chunk-steps=25",
            "--env.episode-length=25",
            "--train.seed-steps=40",
            # The task through the loop, acting and eval (its own metrics, its rollout extras), not
            # learning: no update is compiled (the updates are task-agnostic, tested in test_loop).
            "--train.updates-per-train=0",
            "--eval-episodes=1",
            "--video=false",
            "--progress=false",
            f"--logdir={tmp_path / 'run'}",
        ]
    )
    assert rc == 0
    from elvis_mjx.io.outputs import read_metrics

    rows = read_metrics(tmp_path / "run" / "metrics.jsonl")
    last = rows[-1]
    assert np.isfinite(last["eval/r_rms_mm"]) and np.isfinite(last["eval/r_wv_pct"])
    from elvis_mjx.io.rollout import read

    ro = read(sorted((tmp_path / "run" / "rollouts").glob("eval_*.npz"))[-1])
    assert ro["height"].shape[0] == ro["qpos"].shape[0] == 25  # the task's own rollout extras, per step
