"""Seeds as a batch axis (--seeds N): each seed is the lone run it stands for, and a multi-seed run
checkpoints, resumes, logs, evaluates and exports as one."""

from __future__ import annotations

import json
import pathlib
import sys

import jax
import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.conftest import TINY  # noqa: E402
from tests.test_loop import _learning_rows, _main  # noqa: E402

SEEDS = 2
# Chunks of one loop step; random acting for the first 24, then the 25th pretrains and acts through the
# planner: every update up to there sees the same data in a multi-seed run and its lone
# runs (a planner's action taken earlier could split where two samples' scores tie to rounding, and
# the data with it). Windows from zero beliefs: stored beliefs are bfloat16, which turns a rounding
# difference into a whole bf16 step (0.4%) wherever a value sits at a rounding boundary. Both tests
# run these programs, on one worker: the second reuses the first's (make_trainer shares them in a
# process).
LATE = ["--train.seed-steps=96", "--chunk-steps=1", "--train.warm-windows=false"]
LATE_CHUNKS = 25  # 24 of the seed phase (96 agent steps of 4 envs), then the pretraining's
pytestmark = pytest.mark.xdist_group("seeds")


def _cfg(*extra):
    import train

    return train.resolve_config(train.build_parser().parse_args([*TINY, "--logdir=/tmp/unused", *extra]))


def _close(a, b, what, rtol):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol, err_msg=what)


def rtol_of(metric: str) -> float:
    """The world model's terms agree to rounding; the actor's and critics' come from imagined
    rollouts that sample discrete latents (argmax of logits + Gumbel noise), where a draw that ties
    to rounding flips and moves a mean over the batch by ~1/N of a rollout's share."""
    world_model = metric.startswith(("loss/image", "loss/reward", "loss/cont", "loss/kl", "loss/world_model"))
    return 1e-3 if world_model or metric == "train/grad_norm_wm" else 3e-2


def test_each_seed_of_a_multi_seed_chunk_is_its_lone_run():
    """--seeds 2 (seed 0) against lone runs with --seed 0 and 1 of the same config: the same initial
    state to the bit; after the first 25 chunks (random acting, the seed pretraining, an action of the
    planner) and one whole update, the same metrics and parameters to float rounding (rtol
    1e-4: vmapped matmuls and convolutions round differently from unbatched ones; see rtol_of for
    the imagined terms), the same eval
    episodes (starts, first action; some returns to 1e-3).
    Later chunks drift apart: the closed loop amplifies rounding (docs/METRICS.md, --seeds)."""
    from elvis_mjx.training.loop import make_trainer, select_seed

    lone, multi = make_trainer(_cfg(*LATE)), make_trainer(_cfg(*LATE, f"--seeds={SEEDS}"))
    assert multi.runs == SEEDS and lone.runs == 1
    carry = multi.shard(jax.jit(multi.init)(multi.seed_keys(0)))
    for i in range(SEEDS):  # the initial state of each seed is its lone run's, exactly
        mine = select_seed(carry, i, SEEDS)
        theirs = jax.jit(lone.init)(lone.seed_keys(i))
        for a, b in zip(jax.tree.leaves(mine), jax.tree.leaves(theirs), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for _ in range(LATE_CHUNKS):
        carry, summary = multi.run_chunk(carry)
    assert summary["train/pretrain_updates"] > 0 and len(summary["train/episode_return"]) == SEEDS
    # Then one whole update (world model, actor, critics) of every seed at once.
    key = multi.per_seed(lambda k: jax.random.fold_in(k, 7))(carry.key)
    agent, _, metrics = jax.jit(multi.per_seed(multi.update))(carry.agent, carry.replay, key)
    carry = carry.replace(agent=agent)
    keys = multi.per_seed(lambda k: jax.random.fold_in(k, 100))(multi.seed_keys(1))
    returns, recs, _ = jax.jit(multi.evaluate)(carry.agent, keys)
    returns = np.asarray(returns)  # [seeds, episodes]
    same = []
    for i in range(SEEDS):
        c = lone.shard(jax.jit(lone.init)(lone.seed_keys(i)))
        for _ in range(LATE_CHUNKS):
            c, s = lone.run_chunk(c)
        for k, v in s.items():
            _close(summary[k][i] if isinstance(summary[k], list) else summary[k], v, f"seed {i}: {k}", 1e-4)
        agent, _, m = jax.jit(lone.update)(c.agent, c.replay, jax.random.fold_in(c.key, 7))
        c = c.replace(agent=agent)
        for k, v in m.items():
            _close(metrics[k][i], v, f"seed {i}: update's {k}", rtol_of(k))
        mine = select_seed(carry, i, SEEDS)
        for part in mine.agent.params:
            for a, b in zip(
                jax.tree.leaves(mine.agent.params[part]), jax.tree.leaves(c.agent.params[part]), strict=True
            ):
                _close(a, b, f"seed {i}: {part} parameters", 1e-4 if part == "wm" else 1e-3)
        r, rec, _ = jax.jit(lone.evaluate)(c.agent, jax.random.fold_in(jax.random.PRNGKey(i + 1), 100))
        # The same episode starts and first action; the returns of an evaluation's planner episodes
        # can split where two samples' scores tie to rounding and then differ by several percent, so
        # some, not all, agree.
        np.testing.assert_array_equal(np.asarray(recs.obs[i, 0]), np.asarray(rec.obs[0]))
        _close(recs.action[i, 0], rec.action[0], f"seed {i}: first eval action", 1e-3)
        same += list(np.isclose(returns[i], np.asarray(r), rtol=1e-3))
    assert any(same), f"{same}: eval returns of the seeds against their lone runs"
    assert np.ptp(returns.mean(1)) > 0  # the seeds are different runs


def test_a_multi_seed_run_resumes_logs_evaluates_and_exports(tmp_path, capsys):
    """train.py --seeds 2: interrupted and resumed ends as the uninterrupted run, to the bit; its
    rows carry each seed's values; rollouts per seed; evaluate and export pick a seed by index."""
    from elvis_mjx.io.outputs import read_metrics
    from elvis_mjx.training.loop import make_trainer
    from tests.test_runs import assert_same_final_params

    two = [f"--seeds={SEEDS}", "--seed=5", "--eval-every=100", *LATE]  # an eval ends each segment, as in the whole run
    ref, run = tmp_path / "ref", tmp_path / "run"
    rc, out, err = _main([f"--logdir={ref}", "--steps=200", *two], capsys)
    assert rc == 0, err[-2000:]
    assert "2 seeds (5 to 6) x 4 envs" in out
    rc, _, err = _main([f"--logdir={run}", "--steps=100", *two], capsys)
    assert rc == 0, err[-2000:]
    rc, _, err = _main([f"--logdir={run}", "--steps=200", "--resume", *two], capsys)
    assert rc == 0, err[-2000:]
    assert _learning_rows(run) == _learning_rows(ref)
    rows = read_metrics(ref / "metrics.jsonl")
    ev = [r for r in rows if "eval/return_mean" in r]
    assert [r["step"] for r in ev] == [100, 200]
    per_seed = ev[-1]["seeds"]["eval/return_mean"]
    assert len(per_seed) == 2 and ev[-1]["eval/return_mean"] == pytest.approx(np.mean(per_seed))
    assert all(len(v) == 2 for r in rows for v in r.get("seeds", {}).values())
    assert "perf/sps" not in rows[0].get("seeds", {})  # shared values are not repeated per seed
    assert_same_final_params(make_trainer(_cfg(*two)), ref, run)
    for i in range(2):
        assert (ref / "rollouts" / f"seed_{i}" / "eval_000000200.npz").exists()
    from viewer.app import Viewer

    v = Viewer(ref, port=0, seed_index=1)
    assert v.error is None and v.rollout_dir == ref / "rollouts" / "seed_1" and "eval_000000200" in v.episodes
    v.close()

    from elvis_mjx import evaluate, export

    rc = evaluate.main([str(ref), "--episodes=2", "--seed-index=1", f"--out={tmp_path / 'ev'}"])
    assert rc == 0
    result = json.loads((tmp_path / "ev" / "result.json").read_text())
    assert result["seed"] == 6 and result["episodes"] == 2
    capsys.readouterr()
    assert evaluate.main([str(ref), "--seed-index=2"]) == 2
    assert "--seed-index 2: the run has seeds 0 to 1" in capsys.readouterr().err
    assert export.main([str(ref), str(tmp_path / "p.policy"), "--seed-index=1"]) == 0
    assert "--seed-index 1" not in capsys.readouterr().err


def test_a_multi_seed_run_holds_no_grouped_convolution():
    """--seeds 2: the chunk (acting encodes frames) and the update (encoder and decoder, forward and
    backward) hold no grouped convolution: per-seed kernels run as batched matrix products
    (wm.conv auto; tests/test_networks.py shows XLA's form would group them)."""
    from elvis_mjx.training.loop import make_trainer

    multi = make_trainer(_cfg(*LATE, f"--seeds={SEEDS}"))
    assert multi.agent.parts.wm_cfg.conv == "matmul"
    carry = jax.eval_shape(multi.init, multi.seed_keys(0))
    texts = [
        jax.jit(multi.chunk).lower(carry).as_text(),
        jax.jit(multi.per_seed(multi.update)).lower(carry.agent, carry.replay, carry.key).as_text(),
    ]
    groups = [
        int(line.split("feature_group_count = ")[1].split()[0])
        for t in texts
        for line in t.splitlines()
        if "feature_group_count" in line
    ]
    assert all(g == 1 for g in groups), groups
