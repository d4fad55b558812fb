"""`python -m elvis_mjx.evaluate` on the tiny run: its returns are the run's own eval's for the same
checkpoint, key and episode count; outputs for the viewer; bad input exits 2 in one line."""

from __future__ import annotations

import difflib
import json
import pathlib
import subprocess
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from elvis_mjx.io.outputs import read_metrics  # noqa: E402


def test_evaluate_matches_the_runs_own_eval_and_writes_viewer_outputs(full_run, tmp_path):
    import jax

    from elvis_mjx import evaluate

    # The run's own eval at step 200: eval_episodes episodes with key fold_in(PRNGKey(seed + 1), 200),
    # from the state the checkpoint at 200 holds, except the λ gate, which that eval's return switched
    # to UCB afterwards (note_eval): set back, the restored run gives the logged returns.
    cfg = json.loads((full_run / "config.json").read_text())
    logged = [r for r in read_metrics(full_run / "metrics.jsonl") if r["step"] == 200 and "eval/return_mean" in r]
    key = jax.random.fold_in(jax.random.PRNGKey(cfg["seed"] + 1), 200)
    _, trainer, step, carry = evaluate.load_run(full_run, cfg["eval_episodes"], 200)
    assert step == 200 and bool(carry.agent.norms.lam.ucb_on) == (
        logged[-1]["eval/return_mean"] > cfg["ac"]["ucb_after_return"]
    )
    lam = carry.agent.norms.lam.replace(ucb_on=jax.numpy.bool_(False))
    carry = carry.replace(agent=carry.agent.replace(norms=carry.agent.norms.replace(lam=lam)))
    returns, recs, _ = jax.jit(trainer.evaluate)(carry.agent, key)
    assert returns.shape == (cfg["eval_episodes"],) and recs.task["qpos"].shape[0] == 25
    np.testing.assert_allclose(float(returns.mean()), logged[-1]["eval/return_mean"], rtol=1e-4)
    np.testing.assert_allclose(float(returns.min()), logged[-1]["eval/return_min"], rtol=1e-4)

    out = tmp_path / "ev"
    assert evaluate.main([str(full_run), "--episodes", "3", "--out", str(out), "--video"]) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["episodes"] == 3 and result["checkpoint_step"] == 200 and len(result["returns"]) == 3
    assert np.isfinite(result["return_mean"])
    assert (out / "config.json").exists() and list((out / "videos").glob("*.mp4"))
    with np.load(next((out / "rollouts").glob("eval_*.npz"))) as r:
        assert r["qpos"].shape[0] == 25 and r["returns"].shape == (3,)


def test_evaluate_bad_input_exits_2_in_one_line(full_run, cache_env, tmp_path):
    def cli(*args):
        return subprocess.run(
            [sys.executable, "-m", "elvis_mjx.evaluate", *map(str, args)],
            env=cache_env,
            capture_output=True,
            text=True,
            timeout=300,
            cwd=ROOT,
        )

    r = cli(tmp_path / "nothing")
    assert r.returncode == 2 and "no run in" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = cli(full_run, "--checkpoint", "150")
    assert r.returncode == 2 and "no checkpoint at step 150" in r.stderr and "have: 100, 200" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_evaluate_at_the_runs_episode_count_is_the_program_train_compiled(full_run):
    """At its default --episodes, evaluate lowers the very evaluation train.py compiled (the same
    HLO, so the compile cache holds it): the program reads the agent state alone, not the replay,
    whose size evaluate shrinks, and takes it replicated however the caller's arrays lie (train's
    come out of the chunk's program). Another episode count is another program."""
    import jax
    from jax.sharding import NamedSharding
    from jax.sharding import PartitionSpec as PS

    from elvis_mjx import evaluate
    from elvis_mjx.config import Config
    from elvis_mjx.training.loop import make_trainer

    run_cfg = Config.of_run(full_run)
    train = make_trainer(run_cfg.replace(resume=False))
    key = jax.random.fold_in(jax.random.PRNGKey(run_cfg.seed + 1), 200)
    cfg, trainer, _, carry = evaluate.load_run(full_run, None, 200)
    assert cfg.eval_episodes == run_cfg.eval_episodes and cfg.train.replay_capacity < run_cfg.train.replay_capacity
    split = NamedSharding(train.mesh, PS("data"))
    placed = jax.tree.map(lambda x: jax.device_put(x, split) if x.ndim else x, carry.agent)
    ours, theirs = trainer.evaluate.lower(carry.agent, key).as_text(), train.evaluate.lower(placed, key).as_text()
    assert ours == theirs, "\n".join(difflib.unified_diff(theirs.splitlines(), ours.splitlines(), lineterm="", n=0))
    _, other, _, _ = evaluate.load_run(full_run, run_cfg.eval_episodes + 1, 200)
    assert other.evaluate.lower(carry.agent, key).as_text() != theirs
