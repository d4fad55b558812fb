"""The exported policy acts as the in-process one does, and the standalone runner drives it on a
recorded sand_spray episode with frames missing."""

from __future__ import annotations

import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from elvis_mjx.export import export_policy  # noqa: E402
from elvis_mjx.presets import make_config  # noqa: E402
from elvis_mjx.runner import Policy, run  # noqa: E402
from elvis_mjx.training.loop import make_trainer  # noqa: E402
from tests.conftest import IMAGE, TASK  # noqa: E402


@pytest.fixture(scope="module")
def sand(tmp_path_factory):
    """A tiny ELVIS on sand_spray with random parameters whose heads are not zero.

    Freshly initialised, the reward and critic heads are zero (DreamerV3's init), so the planner
    scores every mode and sample exactly 0 and its choices are ties that float rounding breaks,
    differently in two compilations of the same function. Perturbed, the scores differ by margins
    far above rounding, so the two policies must choose alike."""
    cfg = make_config(
        "tiny", {"train.replay_capacity": 200, "train.seq_len": 8}, task="sand_spray", num_envs=2, eval_episodes=1
    )
    tr = make_trainer(cfg)
    carry = jax.jit(tr.init)(jax.random.PRNGKey(0))
    carry = carry.replace(agent=carry.agent.replace(params=_perturbed(carry.agent.params, jax.random.PRNGKey(9))))
    path = tmp_path_factory.mktemp("policy") / "sand.policy"
    path.write_bytes(export_policy(tr, carry.agent, {"task": cfg.task, "agent": cfg.agent, "checkpoint_step": 0}))
    return tr, carry, path


def _perturbed(params, key, scale: float = 0.3):
    """Every parameter moved by noise of `scale` times its own spread (0.03 where it is all zero)."""
    leaves, treedef = jax.tree.flatten(params)
    keys = jax.random.split(key, len(leaves))
    noise = [jax.random.normal(k, x.shape, x.dtype) for k, x in zip(keys, leaves, strict=True)]
    moved = [x + scale * jnp.where(jnp.std(x) > 0, jnp.std(x), 0.1) * n for x, n in zip(leaves, noise, strict=True)]
    return jax.tree.unflatten(treedef, moved)


def _episode(task, steps: int, seed: int = 0) -> np.ndarray:
    """Frames of one recorded episode under random actions: uint8 [T, H, W, 3]."""
    s = task.reset(jax.random.PRNGKey(seed))
    step = jax.jit(task.step)
    frames = [np.asarray(s.obs)]
    for a in jax.random.uniform(jax.random.PRNGKey(seed + 1), (steps - 1, task.action_size), minval=-1, maxval=1):
        s = step(s, a)
        frames.append(np.asarray(s.obs))
    return np.stack(frames)


def test_exported_policy_acts_as_the_in_process_one(sand):
    tr, carry, path = sand
    policy = Policy(path, seed=5)
    frames = _episode(tr.task, 6)
    a_state = tr.agent.init_act_state(1)
    key = jax.random.PRNGKey(5)
    act = jax.jit(lambda st, obs, first, k: tr.agent.act(carry.agent, st, obs, first, k, False))
    for t, frame in enumerate(frames):
        key, k = jax.random.split(key)
        want, a_state, info = act(a_state, jnp.asarray(frame)[None], jnp.asarray([t == 0]), k)
        got, images = policy.act(frame, first=t == 0)
        assert np.ptp(np.asarray(info["mode_scores"][0])) > 1e-3  # no ties to break by rounding
        np.testing.assert_allclose(got, np.asarray(want[0]), rtol=1e-4, atol=1e-4)
        # uint8 images: a rounding boundary may be crossed by float noise.
        want_recon = np.asarray(tr.agent.report(carry.agent, a_state, info, k)["recon"]).astype(int)
        assert np.abs(images["recon"].astype(int) - want_recon).max() <= 1
    assert policy.meta["task"] == "sand_spray" and policy.meta["action_size"] == 2
    assert policy.meta["format"] == "elvis-policy-2" and policy.meta["images"] == ["recon"]


def test_runner_on_a_recorded_episode_with_frames_missing(sand, tmp_path):
    tr, _, path = sand
    frames = _episode(tr.task, 12, seed=3)
    missing = np.zeros(len(frames), bool)
    missing[[3, 4, 8]] = True
    src = tmp_path / "episode.npz"
    np.savez(src, frames=frames, missing=missing)
    out = tmp_path / "actions.npz"
    # The runner imports none of the training code: it runs in a fresh interpreter.
    code = (
        "import sys; import elvis_mjx.runner as r; rc = r.main(sys.argv[1:]); "
        "bad = [m for m in sys.modules if m.startswith(('elvis_mjx.', 'tasks', 'flax', 'optax', 'mujoco'))]; "
        "assert bad == ['elvis_mjx.runner'], bad; sys.exit(rc)"
    )
    r = subprocess.run(
        [sys.executable, "-c", code, str(path), str(src), str(out)], capture_output=True, text=True, cwd=ROOT
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "12 steps (3 frames missing)" in r.stdout
    with np.load(out) as f:
        actions, recon = f["actions"], f["recon"]
    assert actions.shape == (12, 2) and np.all(np.isfinite(actions)) and np.all(np.abs(actions) <= 1)
    assert recon.shape == (12, 64, 64, 3) and recon.dtype == np.uint8
    # A missing frame is fed as a blank one: the same as the episode with those frames zeroed.
    blanked = frames.copy()
    blanked[missing] = 0
    p = Policy(path)
    a2, _ = run(p, blanked, np.zeros(len(frames), bool), np.eye(1, len(frames), dtype=bool)[0])
    np.testing.assert_allclose(a2, actions, rtol=1e-5, atol=1e-5)
    # Bad input: one line, exit 2.
    np.savez(tmp_path / "bad.npz", images=frames)
    r = subprocess.run(
        [sys.executable, "-m", "elvis_mjx.runner", str(path), str(tmp_path / "bad.npz"), str(out)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 2 and "no 'frames' array" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_export_cli_on_a_run(full_run, tmp_path):
    from elvis_mjx import export

    out = tmp_path / "run.policy"
    assert export.main([str(full_run), str(out), "--platforms"]) == 0
    policy = Policy(out)
    assert policy.meta["checkpoint_step"] == 200 and policy.meta["task"] == TASK
    a, images = policy.act(np.zeros(policy.observation_shape, np.uint8), first=True)
    assert a.shape == (2,) and images["recon"].shape == (IMAGE, IMAGE, 3)
    assert export.main([str(tmp_path / "nothing"), str(out)]) == 2
