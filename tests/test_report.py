"""python -m elvis_mjx.report: the aggregates against numpy and scipy references, on synthetic run
folders with known curves and on a real tiny run."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest
from scipy import stats

from elvis_mjx import anchors, report
from elvis_mjx.io.outputs import MetricsLogger


def _run(
    folder: pathlib.Path, agent: str, task: str, seed: int, curve: list[tuple[int, float]], env: dict | None = None
) -> pathlib.Path:
    folder.mkdir(parents=True)
    env = {"action_repeat": 2} if env is None else env
    (folder / "config.json").write_text(json.dumps({"agent": agent, "task": task, "seed": seed, "env": env}))
    log = MetricsLogger(folder, tensorboard=False)
    for step, value in curve:
        log.log(step, {"train/episode_return": 0.0})
        log.log(step, {"eval/return_mean": value, "eval/return_std": 1.0})
    log.close()
    return folder


def test_iqm_and_optimality_gap_are_rliables_formulas():
    rng = np.random.default_rng(0)
    s = rng.uniform(0, 1.2, (7, 5))
    assert report.iqm(s) == pytest.approx(stats.trim_mean(s, 0.25, axis=None), rel=1e-12)
    assert report.optimality_gap(s) == pytest.approx(1 - np.mean(np.minimum(s, 1)), rel=1e-12)
    np.testing.assert_allclose(report.profile(s, np.array([0.0, 0.5, 1.0])), [np.mean(s > t) for t in (0.0, 0.5, 1.0)])


def test_stratified_bootstrap_resamples_runs_within_each_task():
    rng = np.random.default_rng(1)
    s = rng.normal(size=(6, 3))
    point, ci = report.stratified_bootstrap(s, report.iqm, reps=300, seed=5)
    # The reference: the same draws, written as a loop over tasks.
    r = np.random.default_rng(5)
    draws = []
    for _ in range(300):
        idx = r.integers(0, 6, (6, 3))
        draws.append(report.iqm(np.stack([s[idx[:, j], j] for j in range(3)], 1)))
    assert point == pytest.approx(report.iqm(s))
    np.testing.assert_allclose(ci, np.percentile(draws, [2.5, 97.5]), rtol=1e-12)
    assert ci[0] <= point <= ci[1]
    # Identical runs: no spread to resample, the interval is the point.
    flat = np.tile(s[:1], (6, 1))
    p2, ci2 = report.stratified_bootstrap(flat, report.iqm, reps=50)
    np.testing.assert_allclose(ci2, [p2, p2])


def test_report_on_synthetic_runs_gives_the_known_numbers(tmp_path):
    finals = {"a": [100.0, 300.0, 500.0], "b": [900.0, 700.0, 800.0]}
    runs = []
    for agent, values in finals.items():
        for task, scale in (("cartpole_swingup", 1.0), ("walker_stand", 0.5)):
            for seed, v in enumerate(values):
                curve = [(5_000, v / 2 * scale), (10_000, v * scale)]
                runs.append(_run(tmp_path / f"{agent}_{task}_{seed}", agent, task, seed, curve))
    out = tmp_path / "out"
    assert report.main([*map(str, runs), "--out", str(out), "--reps", "200"]) == 0
    text = (out / "report.md").read_text()
    # Agent a on cartpole: mean 300 of (100, 300, 500) at 20,000 frames; DreamerV3 published there.
    row = next(line for line in text.splitlines() if line.startswith("| cartpole_swingup | a |"))
    assert "| 3 | 20,000 | 300.0 [" in row
    assert f"| {anchors.at('dreamerv3_dmc_vision', 'cartpole_swingup', 20_000):.1f} |" in row
    # Across tasks, agent b's normalised scores are (.9, .7, .8) and half of them: IQM of those six.
    s_b = np.array([[0.9, 0.45], [0.7, 0.35], [0.8, 0.4]])
    agg = next(line for line in text.splitlines() if line.startswith("| b |"))
    assert f"| {stats.trim_mean(s_b, 0.25, axis=None):.3f} [" in agg
    assert f"| {1 - np.mean(np.minimum(s_b, 1)):.3f} [" in agg
    assert (out / "curves.png").stat().st_size > 10_000 and (out / "aggregates.png").stat().st_size > 5_000


def test_each_run_is_normalised_by_its_episodes_maximum_return(tmp_path):
    # Rewards are at most 1 per control step, summed over the action repeat (sand_spray: 100 an
    # episode); the env section as train.py writes it, episode_length 0 being the task's own.
    cases = [  # (task, env, last eval return, the episode's maximum)
        ("toy_reach", {"action_repeat": 1, "episode_length": 50}, 25.0, 50.0),
        ("toy_reach", {"action_repeat": 2, "episode_length": 0}, 50.0, 100.0),  # toy_reach's own 50 steps
        ("cartpole_swingup", {"action_repeat": 2, "episode_length": 0}, 500.0, 1000.0),  # DMC's own 500
        ("cartpole_swingup", {"action_repeat": 2, "episode_length": 50}, 50.0, 100.0),  # the tiny preset's
        ("sand_spray", {"action_repeat": 2, "episode_length": 0}, 50.0, 100.0),
    ]
    folders = [
        _run(tmp_path / f"run{i}", "elvis", task, i, [(1_000, ret / 2), (2_000, ret)], env)
        for i, (task, env, ret, _) in enumerate(cases)
    ]
    out = tmp_path / "out"
    assert report.main([*map(str, folders), "--out", str(out), "--reps", "50"]) == 0
    text = (out / "report.md").read_text()
    # Every run earned half its maximum: IQM 0.5 and optimality gap 0.5, with no spread.
    agg = next(line for line in text.splitlines() if line.startswith("| elvis |"))
    assert agg == "| elvis | 2 x 3 | 0.500 [0.500, 0.500] | 0.500 [0.500, 0.500] |"
    runs = [r for f in folders for r in report.load(f)]
    assert [r.max_return for r in runs] == [top for *_, top in cases]
    s = report.score_matrix(runs, ["cartpole_swingup", "sand_spray", "toy_reach"])
    np.testing.assert_allclose(s, np.full((2, 3), 0.5))
    assert "normalised by the episode's maximum return" in text
    assert "cartpole_swingup 1,000 (500 agent steps x action repeat 2" in text
    assert "toy_reach 50 (50 agent steps x action repeat 1" in text
    row = next(line for line in text.splitlines() if line.startswith("| cartpole_swingup | elvis |"))
    assert "| 100 / 1,000 |" in row  # the per-task table's episode max: both runs' normalisers


def test_report_on_a_real_tiny_run_and_bad_input(full_run, tmp_path, capsys):
    out = tmp_path / "out"
    assert report.main([str(full_run), "--out", str(out), "--reps", "50"]) == 0
    assert "| toy_reach | elvis | 1 |" in (out / "report.md").read_text()
    assert report.main([str(tmp_path / "nothing"), "--out", str(out)]) == 2
    assert "not a run folder" in capsys.readouterr().err
