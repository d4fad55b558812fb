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
    folder: pathlib.Path,
    agent: str,
    task: str,
    seed: int,
    curve: list[tuple[int, float]],
    env: dict | None = None,
    **sections: dict,
) -> pathlib.Path:
    folder.mkdir(parents=True)
    env = {"action_repeat": 2} if env is None else env
    cfg = {"agent": agent, "task": task, "seed": seed, "env": env, **sections}
    (folder / "config.json").write_text(json.dumps(cfg))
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
    # Evals at the same frames (2,000 and 4,000) whatever the action repeat: a task's runs meet there.
    folders = [
        _run(
            tmp_path / f"run{i}",
            "elvis",
            task,
            i,
            [(2_000 // env["action_repeat"], ret / 2), (4_000 // env["action_repeat"], ret)],
            env,
        )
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


def _rows(text: str, start: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith(start)]


def test_runs_whose_settings_differ_are_groups_each_at_its_own_frames(tmp_path):
    """The issue's two runs: ELVIS at entropy 0.3 to 100,800 frames (256.9) and at 3e-4 to 30,400
    (185.1) are two groups, each beside DreamerV3 at its own frames, not one mean of 221.0 at 30,400.
    Runs of one group but different lengths meet at the last eval frame both reached; a seed or a
    run's length does not split a group."""
    short = [(4_800 * i, 150.0 + i) for i in range(1, 4)] + [(15_200, 185.1)]
    long = [(4_800 * i, 160.0 + i) for i in range(1, 4)] + [(15_200, 170.0), (50_400, 256.9)]
    folders = [
        _run(tmp_path / "ent0.3", "elvis", "cartpole_swingup", 0, long, ac={"entropy": 0.3}, steps=50_000),
        _run(tmp_path / "ent3e-4", "elvis", "cartpole_swingup", 0, short, ac={"entropy": 3e-4}, steps=15_000),
        _run(tmp_path / "dv3_s0", "dreamerv3", "cartpole_swingup", 0, long),
        _run(tmp_path / "dv3_s1", "dreamerv3", "cartpole_swingup", 1, short, steps=20_000),
    ]
    out = tmp_path / "out"
    assert report.main([*map(str, folders), "--out", str(out), "--reps", "50"]) == 0
    text = (out / "report.md").read_text()
    pub = lambda f: f"{anchors.at('dreamerv3_dmc_vision', 'cartpole_swingup', f):.1f}"  # noqa: E731
    (a,) = _rows(text, "| cartpole_swingup | elvis (ac.entropy 0.3) |")
    assert "| 1 | 100,800 | 256.9 [256.9, 256.9] |" in a and f"| {pub(100_800)} |" in a
    (b,) = _rows(text, "| cartpole_swingup | elvis (ac.entropy 0.0003) |")
    assert "| 1 | 30,400 | 185.1 [185.1, 185.1] |" in b and f"| {pub(30_400)} |" in b
    # DreamerV3's two seeds differ only in seed and length: one group, at the 30,400 frames both
    # reached, the mean of 170.0 and 185.1 there.
    (c,) = _rows(text, "| cartpole_swingup | dreamerv3 |")
    assert "| 2 | 30,400 | 177.6 [" in c and f"| {pub(30_400)} |" in c
    assert not _rows(text, "| cartpole_swingup | elvis |")
    assert "DreamerV3 curve is of" in text and "training episodes" in text
