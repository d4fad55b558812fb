"""The training loop end to end on the tiny preset: outputs, resume equality, NaN guard, bad input.

Every run here uses the same tiny config (`TINY`), so XLA's persistent compilation cache (a
session-wide temp folder) compiles the chunk once and later runs, in-process or in subprocesses,
reuse it.
"""

from __future__ import annotations

import hashlib
import json
import pathlib
import subprocess
import sys

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from elvis_mjx.io.outputs import read_metrics  # noqa: E402
from elvis_mjx.presets import make_config  # noqa: E402
from tests.conftest import IMAGE, TASK, TINY, run_train  # noqa: E402


def _cli(args: list[str], env: dict, timeout: int = 600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ROOT / "train.py"), *TINY, *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


def _main(args: list[str], capsys) -> tuple[int, str, str]:
    """train.main in this process (the CLI's own exit code, printed output and errors): for checks
    where a fresh interpreter is not the point."""
    capsys.readouterr()
    try:
        rc = run_train(args)
    except SystemExit as stop:  # argparse's own errors
        rc = stop.code
    out = capsys.readouterr()
    return rc, out.out, out.err


def _learning_rows(logdir):
    """Metrics that depend only on the run's state (not on wall time)."""
    out = {}
    for r in read_metrics(logdir / "metrics.jsonl"):
        keys = [k for k in r if k.startswith(("train/", "loss/", "eval/return"))]
        if keys:
            out.setdefault(r["step"], {}).update({k: r[k] for k in keys})
    return out


def test_outputs_exist_and_parse(full_run):
    cfg = json.loads((full_run / "config.json").read_text())
    assert cfg["task"] == TASK and cfg["num_envs"] == 4
    rows = read_metrics(full_run / "metrics.jsonl")
    keys = set().union(*rows)
    for prefix in ("train/", "eval/", "loss/", "perf/"):
        assert any(k.startswith(prefix) for k in keys), prefix
    assert rows[-1]["step"] == 200
    assert any("eval/return_mean" in r for r in rows)
    # Learning happened: updates ran after the seed phase and their losses are finite.
    assert any(r.get("train/update_phases", 0) > 0 for r in rows)
    assert all(np.isfinite(r["loss/world_model"]) for r in rows if r.get("train/update_phases", 0) > 0)
    img = cv2.imread(str(full_run / "curves.png"))
    assert img is not None and img.shape[0] > 100 and img.std() > 1
    videos = sorted((full_run / "videos").glob("*.mp4"))
    assert videos
    cap = cv2.VideoCapture(str(videos[-1]))
    frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, frame = cap.read()
    assert ok and frames == 25 and frame.shape[1] == 2 * frame.shape[0]  # obs | reconstruction
    rollouts = sorted((full_run / "rollouts").glob("*.npz"))
    assert rollouts
    with np.load(rollouts[-1]) as r:
        assert r["qpos"].shape[0] == 25 and r["mean"].shape[1:3] == (3, 8)  # [T, M, H, A]
        assert r["imagined"].shape[1:] == (8, IMAGE, IMAGE, 3)
        assert np.all((r["best_mode"] >= 0) & (r["best_mode"] < 3))
    ckpts = sorted(p.name for p in (full_run / "checkpoints").iterdir() if p.name.isdigit())
    assert ckpts[-1] == "200"


def test_resume_reproduces_the_uninterrupted_run(full_run, tmp_path):
    logdir = tmp_path / "split"
    # The first leg stops on its time limit after one chunk (100 steps), as a run cut off would.
    assert run_train([f"--logdir={logdir}", "--steps=200", "--time-limit=0.001"]) == 0
    assert [p.name for p in (logdir / "checkpoints").iterdir() if p.name.isdigit()] == ["100"]
    assert run_train([f"--logdir={logdir}", "--steps=200", "--resume"]) == 0
    full, split = _learning_rows(full_run), _learning_rows(logdir)
    assert 200 in full and 200 in split
    for k, v in full[200].items():
        assert split[200][k] == pytest.approx(v, rel=1e-6, abs=1e-6), k


@pytest.mark.parametrize("placement", ["scan", "host"])
def test_nonfinite_update_is_skipped_and_counted(cache_env, placement):
    from elvis_mjx.training.loop import make_trainer

    cfg = make_config(
        "tiny",
        # The actor acts (no planner): the updates are what this test is about, and a smaller
        # chunk program compiles faster.
        {
            "env.episode_length": 25,
            "env.image_size": IMAGE,
            "train.seed_steps": 0,
            "train.update_placement": placement,
            "planner.enabled": False,
        },
        task=TASK,
        num_envs=4,
        chunk_steps=25,
    )
    tr = make_trainer(cfg)
    assert tr.host_updates == (placement == "host")
    carry = tr.shard(jax.jit(tr.init)(jax.random.PRNGKey(0)))
    chunk = tr.run_chunk
    carry, _ = chunk(carry)  # fills 25 rows per env (>= seq_len 16), trains on the last steps
    before = jax.tree.map(np.asarray, carry.agent.params)
    # Poison every stored reward: every sampled batch now has a NaN reward target.
    data = carry.replay.data
    carry = carry.replace(replay=carry.replay.replace(data=data.replace(reward=jnp.full_like(data.reward, jnp.nan))))
    skipped0 = int(carry.agent.skipped)
    carry, summary = chunk(carry)
    assert int(carry.agent.skipped) > skipped0
    assert summary["train/updates_skipped_total"] == int(carry.agent.skipped)
    after = jax.tree.map(np.asarray, carry.agent.params)
    assert all(np.isfinite(x).all() for x in jax.tree.leaves(after))
    # Every update in that chunk was skipped, so the parameters did not move.
    for a, b in zip(jax.tree.leaves(before), jax.tree.leaves(after), strict=True):
        np.testing.assert_array_equal(a, b)


def _digest(folder: pathlib.Path) -> dict:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.rglob("*") if p.is_file()
    }


@pytest.mark.parametrize(
    "args, message",
    [
        (["--task=cheetah_sprint"], "unknown task"),
        (["--num-envs=0"], "num_envs must be positive"),
        (["--steps=0"], "steps must be >= 1"),
        (["--preset=huge"], "unknown preset"),
        (["--planner.modes=-1"], "modes must be >= 1"),
        (["--train.replay-capacity=1000000000"], "lower --train.replay-capacity"),
        (["--env.image-size=24"], "a multiple of 16, got 24"),
        (["--agent=tdmpc2"], f"tdmpc2 needs 64x64 pixel frames, got ({IMAGE}, {IMAGE}, 3)"),
    ],
)
def test_bad_input_exits_2(args, message, tmp_path, capsys):
    rc, _, err = _main([f"--logdir={tmp_path / 'x'}", *args], capsys)
    assert rc == 2 and message in err, err
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("bad", [["--num-envs=0"], ["--task=cheetah_sprint"], ["--modes=3"], ["--resume"]])
def test_bad_flags_are_refused_before_jax_loads(bad, tmp_path):
    code = (
        "import sys, train\n"
        "try:\n    rc = train.main(sys.argv[1:])\nexcept SystemExit as e:\n    rc = e.code\n"
        "print(rc, 'jax' in sys.modules, 'mujoco' in sys.modules)"
    )
    r = subprocess.run([sys.executable, "-c", code, *bad], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.stdout.split() == ["2", "False", "False"], (r.stdout, r.stderr)
    assert len(r.stderr.strip().splitlines()) == 1 and r.stderr.startswith("error: "), r.stderr


def test_bad_input_exits_2_from_the_shell_in_one_line(cache_env, tmp_path):
    r = _cli([f"--logdir={tmp_path / 'x'}", "--task=cheetah_sprint"], cache_env, timeout=120)
    assert r.returncode == 2 and "unknown task" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_bad_asset_folder_exits_2(cache_env, tmp_path):
    env = dict(cache_env, ELVIS_ASSETS=str(tmp_path / "no_assets"))
    # An MJX task reads its MJCF from the asset folder (toy_reach needs none).
    r = _cli([f"--logdir={tmp_path / 'x'}", "--task=cartpole_balance"], env, timeout=120)
    assert r.returncode == 2, r.stderr[-2000:]
    assert "not an exported asset folder" in r.stderr
    assert len([line for line in r.stderr.splitlines() if line.startswith(("error", "Traceback"))]) == 1
    assert not (tmp_path / "x").exists()


def test_bad_resume_exits_2_and_touches_nothing(full_run, cache_env, tmp_path, capsys):
    import shutil

    run = tmp_path / "copy"
    shutil.copytree(full_run, run)
    before = _digest(run)
    # A resume whose config does not match the run.
    rc, _, err = _main([f"--logdir={run}", "--resume", "--num-envs=8"], capsys)
    assert rc == 2 and "does not match" in err and len(err.strip().splitlines()) == 1, err
    # A fresh run into a folder that holds one.
    rc, _, err = _main([f"--logdir={run}"], capsys)
    assert rc == 2 and "holds an earlier run" in err and "--resume" in err, err
    # No run to resume; a resume that names no run.
    rc, _, err = _main([f"--logdir={tmp_path / 'empty'}", "--resume"], capsys)
    assert rc == 2 and "no run" in err, err
    rc, _, err = _main(["--resume"], capsys)
    assert rc == 2 and "--resume needs --logdir" in err, err
    # The run is finished: a resume says so, exits 0 and adds nothing (no second final eval).
    rc, out, err = _main([f"--logdir={run}", "--resume"], capsys)
    assert rc == 0 and "is finished (200 of --steps 200)" in out, err[-2000:]
    assert _digest(run) == before

    # A corrupt latest checkpoint (its array files truncated): the resume falls back to the newest
    # one that verifies, says so in one line, and moves the bad one aside.
    def truncate(folder):
        for p in folder.rglob("*"):
            if p.is_file() and p.stat().st_size > 64 and "metadata" not in p.name and p.name != "MANIFEST":
                p.write_bytes(p.read_bytes()[:32])

    truncate(run / "checkpoints" / "200")
    rc, out, err = _main([f"--logdir={run}", "--resume", "--steps=300"], capsys)
    assert rc == 0, err[-2000:]
    assert "checkpoints/200 fails verification" in err and "resumed from checkpoint at 100" in out
    assert (run / "checkpoints" / "200.unverified").exists()
    # The rows the fallback replays were cut first: each loop step and each eval appears once, in
    # order (as after a kill -9 between checkpoints), and TensorBoard was told to purge them.
    assert "metrics.jsonl cut back to step 100" in out
    rows = read_metrics(run / "metrics.jsonl")
    chunks = [row["step"] for row in rows if "train/update_phases" in row]
    evals = [row["step"] for row in rows if "eval/return_mean" in row]
    assert chunks == sorted(set(chunks)) and chunks[-1] == 300, chunks
    assert evals == [200], evals  # --eval-every 200: once, as in an uninterrupted run to 300
    # No checkpoint verifies: exit 2 before any training, nothing written.
    for d in (run / "checkpoints").iterdir():
        if d.name.isdigit():
            truncate(d)
    r = _cli([f"--logdir={run}", "--resume", "--steps=400"], cache_env)
    assert r.returncode == 2 and "passes verification" in r.stderr.strip().splitlines()[-1], r.stderr[-2000:]
    # One line per checkpoint moved aside, then the error: no traceback, no asyncio teardown noise.
    assert all(line.startswith(("warning: checkpoint", "error: ")) for line in r.stderr.strip().splitlines()), r.stderr


def test_default_logdir_is_new_per_run_and_a_stale_one_is_refused(tmp_path, monkeypatch):
    """Without --logdir each run gets runs/TASK-AGENT-PRESET-TIME (so the README's commands run one
    after another); a folder with an earlier run's metrics but no checkpoint (killed before its
    first) is refused, not appended to."""
    import train

    monkeypatch.chdir(tmp_path)
    parser = train.build_parser()
    first = pathlib.Path(train.resolve_config(parser.parse_args(TINY)).logdir)
    assert first.parent == pathlib.Path("runs") and first.name.startswith(f"{TASK}-elvis-tiny-")
    first.mkdir(parents=True)
    (first / "metrics.jsonl").write_text('{"step": 100}\n')
    second = pathlib.Path(train.resolve_config(parser.parse_args(TINY)).logdir)
    assert second != first and not second.exists()
    with pytest.raises(train.BadInput, match="no checkpoint to resume; remove it"):
        train.resolve_config(parser.parse_args([*TINY, f"--logdir={first}"]))


def test_envs_not_divisible_by_the_devices_exit_2(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(jax, "local_devices", lambda: jax.devices()[:1] * 2)  # two devices, as the loop sees them
    rc, _, err = _main([f"--logdir={tmp_path / 'odd'}", "--num-envs=3"], capsys)
    assert rc == 2 and "num_envs=3 is not divisible by the 2 local devices" in err, err
    assert not (tmp_path / "odd").exists()


def test_two_forced_cpu_devices(cache_env, tmp_path):
    env = dict(cache_env, XLA_FLAGS=cache_env["XLA_FLAGS"] + " --xla_force_host_platform_device_count=2")
    r = _cli([f"--logdir={tmp_path / 'two'}", "--steps=100", "--video=false"], env)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "on 2 cpu device(s)" in r.stdout
    rows = read_metrics(tmp_path / "two" / "metrics.jsonl")
    assert rows and rows[-1]["step"] == 100 and "eval/return_mean" in rows[-1]


def test_a_stop_leaves_a_due_evaluation_to_the_resume(tmp_path, capsys):
    """A stop at a chunk whose evaluation is due ends at once (no evaluation compiled or run), and
    the resume evaluates first: its metrics are the unstopped run's, evaluations included."""
    every = ["--steps=200", "--eval-every=100"]
    assert run_train([f"--logdir={tmp_path / 'whole'}", *every]) == 0
    split = tmp_path / "split"
    rc, out, _ = _main([f"--logdir={split}", *every, "--time-limit=0.001"], capsys)
    assert rc == 0 and "stopped (time_limit): 100 agent steps" in out, out
    assert "the evaluation due at 100 agent steps runs first thing after --resume" in out
    assert not [r for r in read_metrics(split / "metrics.jsonl") if "eval/return_mean" in r]
    assert not (split / "curves.png").exists()  # written by evaluations only
    rc, out, _ = _main([f"--logdir={split}", *every, "--resume"], capsys)
    assert rc == 0 and "eval at 100 agent steps: return" in out, out
    whole, resumed = _learning_rows(tmp_path / "whole"), _learning_rows(split)
    assert sorted(whole) == sorted(resumed) == [100, 200]  # chunks of 4 envs x 25 steps
    for step, row in whole.items():
        assert resumed[step] == pytest.approx(row, rel=1e-6, abs=1e-6), step
    assert "eval/return_mean" in resumed[100] and "eval/return_mean" in resumed[200]


def test_sigterm_checkpoints_at_the_chunk_boundary_and_resumes(cache_env, tmp_path, capsys):
    import signal
    import time

    logdir = tmp_path / "term"
    cmd = [sys.executable, str(ROOT / "train.py"), *TINY, f"--logdir={logdir}", "--steps=100000"]
    # No periodic checkpoint: only the stop path can write one.
    proc = subprocess.Popen(
        [*cmd, "--checkpoint-every=1000000"], env=cache_env, cwd=ROOT, stdout=subprocess.PIPE, text=True
    )
    metrics = logdir / "metrics.jsonl"
    deadline = time.time() + 600
    while not (metrics.exists() and metrics.read_text().strip()) and proc.poll() is None and time.time() < deadline:
        time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, out[-2000:]
    assert "stopped (SIGTERM)" in out
    last = read_metrics(metrics)[-1]["step"]
    assert 100 <= last < 100000
    assert [p.name for p in (logdir / "checkpoints").iterdir() if p.name.isdigit()] == [str(last)]
    # The resume in this process: the signal needed a process of its own, the resume does not.
    rc, out, err = _main([f"--logdir={logdir}", "--resume", f"--steps={last + 100}"], capsys)
    assert rc == 0 and f"resumed from checkpoint at {last}" in out, err[-2000:]


def test_seed_pretraining_runs_its_updates_before_the_first_policy_step(cache_env):
    """The reference's seed pretraining: the chunk after the seed phase starts with
    `pretrain_updates` world-model updates, then acts; no update runs while seeding. The replay's
    stored beliefs are written by acting and refreshed by every update."""
    from elvis_mjx.training.loop import make_trainer

    cfg = make_config(
        "tiny",
        {
            "env.episode_length": 25,
            "env.image_size": IMAGE,
            "train.seed_steps": 80,
            "train.pretrain_updates": 3,
            "train.train_every": 1000,
            "planner.enabled": False,  # the order of pretraining and acting does not need the planner
        },
        task=TASK,
        num_envs=4,
        chunk_steps=20,
    )
    tr = make_trainer(cfg)
    carry = tr.shard(jax.jit(tr.init)(jax.random.PRNGKey(0)))
    assert not bool(carry.pretrained)
    carry, summary = tr.run_chunk(carry)  # 80 agent steps (20 rows, a window of 16): the seed phase alone
    assert int(carry.agent.updates) == 0 and not bool(carry.pretrained) and summary["train/pretrain_updates"] == 0
    # The acting statistics leave out the seed phase's random actions.
    assert summary["train/action_at_bound"] == 0.0 and summary["train/action_abs"] == 0.0
    wm_before = jax.tree.map(np.asarray, carry.agent.params["wm"])
    actor_before = jax.tree.map(np.asarray, carry.agent.params["actor"])
    carry, summary = tr.run_chunk(carry)  # it starts with the pretraining, then the policy acts
    assert bool(carry.pretrained) and summary["train/pretrain_updates"] == 3
    # train_every=1000: no regular update phase fell in this chunk, so all 3 updates are the pretraining.
    assert int(carry.agent.updates) == 3 and summary["train/update_phases"] == 0
    moved = lambda a, b: max(
        float(np.abs(np.asarray(x) - y).max()) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
    )
    assert moved(carry.agent.params["wm"], wm_before) > 0
    assert moved(carry.agent.params["actor"], actor_before) == 0.0  # world model only
    # The untrained actor acted in all 20 loop steps x 4 envs: mean ~0 (its last layer is scaled by 0.01),
    # std sigma = 0.9 sigmoid(2) + 0.1, each component bounded onto [-1, 1]. The chunk's acting
    # statistics against that Gaussian's (80 draws per dimension: ~3 standard errors of slack).
    sigma = 0.9 / (1 + np.exp(-2.0)) + 0.1
    x = np.random.default_rng(0).normal(0.0, sigma, (200_000, tr.env.action_size))
    at_bound = np.mean(np.any(np.abs(x) >= 1.0, -1))
    assert abs(summary["train/action_at_bound"] - at_bound) < 3 * np.sqrt(at_bound * (1 - at_bound) / 80)
    assert abs(summary["train/action_abs"] - np.mean(np.minimum(np.abs(x), 1.0))) < 0.07
    # Acting (the 20 steps after the seed phase) stored non-zero beliefs; the updates rewrote their rows.
    assert float(jnp.abs(carry.replay.data.belief_deter.astype(jnp.float32)).max()) > 0


def test_metrics_lines_are_strict_json_and_imports_print_nothing(tmp_path, cache_env):
    """JSON has no NaN: a non-finite metric is left out of its line. Importing the tasks prints
    nothing (mujoco.mjx's note about the absent Warp backend is swallowed)."""
    from elvis_mjx.io.outputs import MetricsLogger

    log = MetricsLogger(tmp_path, tensorboard=False)
    log.log(7, {"eval/return_mean": float("nan"), "loss/x": 1.5, "loss/y": float("inf")})

    def no_constants(name):
        raise ValueError(f"non-JSON constant {name}")

    row = json.loads((tmp_path / "metrics.jsonl").read_text().strip(), parse_constant=no_constants)
    assert row["step"] == 7 and row["loss/x"] == 1.5 and "eval/return_mean" not in row and "loss/y" not in row
    out = subprocess.run(
        [sys.executable, "-c", "import tasks, elvis_mjx.training.loop"],
        env=cache_env,
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert out.returncode == 0 and out.stdout == "", out.stdout


def test_configs_that_differ_only_in_driver_fields_share_one_trainer(tmp_path):
    """make_trainer's per-process sharing: the same programs for a different logdir, seed or step
    count (each Trainer keeps its own config); new ones for a program setting or XLA setting."""
    import dataclasses

    from elvis_mjx.config import DRIVER_FIELDS, Config
    from elvis_mjx.training.loop import make_trainer

    assert set(DRIVER_FIELDS) <= {f.name for f in dataclasses.fields(Config)}
    base = make_config("tiny", {"env.image_size": IMAGE}, task=TASK, num_envs=4, logdir=str(tmp_path / "a"))
    a = make_trainer(base)
    b = make_trainer(base.replace(logdir=str(tmp_path / "b"), seed=3, steps=500, eval_every=100))
    assert b.run_chunk is a.run_chunk and b.init is a.init and b.cfg.logdir.endswith("b") and b.cfg.seed == 3
    assert make_trainer(base.replace(num_envs=8)).init is not a.init
    before = jax.config.read("jax_disable_most_optimizations")
    jax.config.update("jax_disable_most_optimizations", not before)
    try:
        assert make_trainer(base).init is not a.init
    finally:
        jax.config.update("jax_disable_most_optimizations", before)


@pytest.mark.parametrize("placement", ["host", "scan"])
def test_an_update_is_traced_once_per_trainer(placement, monkeypatch):
    """The metric-name probe, the chunk (with in-scan updates) and the host update call one jitted
    update with the same shapes and the run's mesh: the agent's update function is traced once, not
    once for each. (The carry is abstract, on the trainer's mesh as a run's is: arrays on a mesh
    have types of their own, and a probe without the mesh traced the update a second time.)"""
    import dataclasses

    from elvis_mjx import agents
    from elvis_mjx.training.loop import make_trainer
    from elvis_mjx.training.placement import abstract_on

    make, traced = agents.make, []

    def counting(cfg, task):
        agent = make(cfg, task)
        return dataclasses.replace(agent, update=lambda *a: (traced.append(1), agent.update(*a))[1])

    monkeypatch.setattr(agents, "make", counting)
    # A config no other test builds, so that make_trainer's per-process sharing builds it here.
    cfg = make_config("tiny", {"env.image_size": IMAGE, "train.update_placement": placement}, task=TASK, num_envs=3)
    trainer = make_trainer(cfg)
    assert len(traced) == 1
    carry = abstract_on(trainer.mesh, jax.eval_shape(trainer.init, jax.random.PRNGKey(0)))
    jax.jit(trainer.chunk).trace(carry)  # traced only: nothing compiles
    jax.jit(trainer.update).trace(carry.agent, carry.replay, carry.key)
    assert len(traced) == 1
