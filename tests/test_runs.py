"""Runs a user can trust (issue 30): one writer per run folder, a folder that cannot be written, a
checkpoint that finds no room or whose write fails, each in one line with nothing partial left."""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from elvis_mjx.io import checkpoint, runlock  # noqa: E402
from tests.test_loop import _main  # noqa: E402

HOLD = (
    "import sys, time; from elvis_mjx.io import runlock; h = runlock.acquire(sys.argv[1]); print('held', flush=True); "
    "time.sleep(600)"
)


def _holder(folder: pathlib.Path) -> subprocess.Popen:
    """Another process that takes the folder's lock (what a running train.py holds) and keeps it."""
    folder.mkdir(parents=True, exist_ok=True)
    p = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(folder)],
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        stdout=subprocess.PIPE,
        text=True,
    )
    assert p.stdout.readline().strip() == "held"
    return p


def test_a_second_writer_is_refused_until_the_first_is_killed(tmp_path, capsys):
    run = tmp_path / "run"
    holder = _holder(run)
    try:
        rc, _, err = _main([f"--logdir={run}", "--steps=100"], capsys)
        assert rc == 2 and f"pid {holder.pid}" in err and len(err.strip().splitlines()) == 1, err
        assert sorted(p.name for p in run.iterdir()) == [runlock.LOCK]  # nothing of a run written
        with pytest.raises(runlock.RunLocked):
            runlock.acquire(run)
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    # The kernel dropped the dead holder's lock: no stale lock to clean by hand.
    runlock.acquire(run).close()


def test_a_resume_while_the_first_run_starts_gets_the_locks_message(tmp_path, capsys):
    """The lock comes before any file of a run: a resume of a folder whose writer has not written
    its config.json yet is told about the writer, not about a missing config.json."""
    run = tmp_path / "run"
    holder = _holder(run)
    try:
        rc, _, err = _main([f"--logdir={run}", "--resume"], capsys)
        assert rc == 2 and f"pid {holder.pid}" in err and "config.json" not in err, err
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()


def test_no_room_for_the_checkpoints_is_found_at_the_start_and_nothing_is_written(tmp_path, capsys, monkeypatch):
    import shutil

    real = shutil.disk_usage
    monkeypatch.setattr(shutil, "disk_usage", lambda p: real(p)._replace(free=1 << 20))
    rc, _, err = _main([f"--logdir={tmp_path / 'run'}"], capsys)
    assert rc == 2 and "no room for the run's checkpoints" in err and "MiB are free" in err, err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


def test_train_takes_the_lock_for_the_whole_run(tmp_path, capsys, monkeypatch):
    import train
    from elvis_mjx.training import driver

    seen = []

    def spy(cfg, log=print, given=frozenset()):
        # While the run builds, another process cannot take its folder.
        probe = subprocess.run(
            [
                sys.executable,
                "-c",
                "import sys; from elvis_mjx.io import runlock; runlock.acquire(sys.argv[1])",
                cfg.logdir,
            ],
            cwd=ROOT,
            env=dict(os.environ, PYTHONPATH=str(ROOT)),
            capture_output=True,
            text=True,
        )
        seen.append((probe.returncode, probe.stderr))
        raise train.BadInput("stop here")

    monkeypatch.setattr(driver, "build_trainer", spy)
    rc, _, err = _main([f"--logdir={tmp_path / 'run'}"], capsys)
    assert rc == 2 and "stop here" in err
    assert seen and seen[0][0] != 0 and "RunLocked" in seen[0][1] and f"pid {os.getpid()}" in seen[0][1]
    assert not (tmp_path / "run").exists()  # a fresh folder of a run that never started is removed


@pytest.mark.parametrize("where", ["proc", "file"])
def test_a_logdir_that_cannot_be_written_exits_2_in_one_line(where, tmp_path, capsys):
    if where == "file":
        (tmp_path / "afile").write_text("x")
        logdir = tmp_path / "afile" / "run"
    else:
        logdir = pathlib.Path("/proc/forbidden/run")
    rc, _, err = _main([f"--logdir={logdir}"], capsys)
    assert rc == 2 and "cannot use --logdir" in err and len(err.strip().splitlines()) == 1, err
    rc, _, err = _main([f"--logdir={logdir}", "--dry-run"], capsys)
    assert rc == 2 and "cannot use --logdir" in err, err


@struct.dataclass
class _Carry:
    w: jax.Array
    replay: jax.Array  # the Checkpointer drops it with include_replay=False


def _small_carry():
    return {"w": jnp.arange(1000, dtype=jnp.float32), "replay": jnp.ones((10, 10))}


def test_a_checkpoint_without_room_is_one_line_and_writes_nothing(tmp_path, monkeypatch):
    ck = checkpoint.Checkpointer(tmp_path / "ck", include_replay=True)
    ck.save(100, _Carry(**_small_carry()))
    real = checkpoint.shutil.disk_usage
    monkeypatch.setattr(checkpoint.shutil, "disk_usage", lambda p: real(p)._replace(free=1 << 20))
    with pytest.raises(checkpoint.CheckpointError) as err:
        ck.save(200, _Carry(**_small_carry()))
    msg = str(err.value)
    assert "no room" in msg and "MiB are free" in msg and "newest intact checkpoint is step 100" in msg
    assert "\n" not in msg
    assert sorted(p.name for p in (tmp_path / "ck").iterdir()) == ["100"]
    ck.close()


def test_a_failed_checkpoint_write_removes_its_partial_files(tmp_path, monkeypatch):
    ck = checkpoint.Checkpointer(tmp_path / "ck", include_replay=True)
    ck.save(100, _Carry(**_small_carry()))

    def full_disk(step, args):  # what orbax leaves when the disk fills mid-write
        (tmp_path / "ck" / f"{step}.orbax-checkpoint-tmp-1234").mkdir()
        (tmp_path / "ck" / f"{step}.orbax-checkpoint-tmp-1234" / "d").write_bytes(b"x" * 1000)
        raise ValueError("RESOURCE_EXHAUSTED: No space left on device\n<many more lines>")

    monkeypatch.setattr(ck.manager, "save", full_disk)
    with pytest.raises(checkpoint.CheckpointError) as err:
        ck.save(200, _Carry(**_small_carry()))
    msg = str(err.value)
    assert "RESOURCE_EXHAUSTED" in msg and "partial files are removed" in msg and "step 100" in msg
    assert "\n" not in msg
    assert sorted(p.name for p in (tmp_path / "ck").iterdir()) == ["100"]
    ck.close()
    # A later run's checkpointer (and a resume) sees only the intact step.
    assert checkpoint.saved_steps(tmp_path / "ck") == [100]
    ck2 = checkpoint.Checkpointer(tmp_path / "ck")
    step, restored = ck2.restore(_Carry(**_small_carry()))
    assert step == 100 and np.array_equal(np.asarray(restored.w), np.arange(1000))
    ck2.close()


def test_leftover_temporary_folders_are_removed_by_the_next_writer(tmp_path):
    (tmp_path / "ck").mkdir()
    (tmp_path / "ck" / "300.orbax-checkpoint-tmp-99").mkdir()
    ck = checkpoint.Checkpointer(tmp_path / "ck")
    assert ck.latest_step() is None and checkpoint.saved_steps(tmp_path / "ck") == []
    ck.remove_partial()
    assert list((tmp_path / "ck").iterdir()) == []
    ck.close()


def test_steps_that_are_not_whole_chunks_are_said_at_the_start(tmp_path, capsys):
    # TINY moves 25 loop steps x 4 envs = 100 agent steps per chunk.
    rc, out, _ = _main([f"--logdir={tmp_path / 'run'}", "--steps=150", "--dry-run"], capsys)
    assert rc == 0 and "--steps 150 rounds up to 200 agent steps" in out and "(--chunk-steps)" in out, out
    assert "would train 200 agent steps" in out
    # TINY's 50 seed steps end inside the first chunk; its seed pretraining runs after that chunk.
    assert "--train.seed-steps 50 becomes 100 agent steps of random acting" in out
    # ... said only where the user gave the flag: the tiny preset's own 200 seed steps in chunks of
    # 30 x 4 envs also last 240, and a run that did not ask for 200 is not told so.
    import train

    capsys.readouterr()
    args = ["--preset=tiny", "--task=toy_reach", "--chunk-steps=30", f"--logdir={tmp_path / 'p'}", "--dry-run"]
    assert train.main(args) == 0
    out = capsys.readouterr().out
    assert "would train" in out and "seed" not in out, out
    rc, out, _ = _main([f"--logdir={tmp_path / 'run'}", "--steps=200", "--dry-run"], capsys)
    assert rc == 0 and "rounds up" not in out


# ---------------------------------------------------------------- a kill/resume soak
SOAK_STEPS = 600  # four kills move the run on by at most 500 steps, so each kill comes before its end
SOAK = [f"--steps={SOAK_STEPS}", "--checkpoint-every=100", "--eval-every=200"]
# The process kills itself (SIGKILL: no handler runs) at the N-th call of one of these, in this run
# (SOAK_KILL=KIND:N; a KIND not named here runs train.py untouched):
HOOKS = (
    "import os, signal, sys\n"
    "kind, n = os.environ['SOAK_KILL'].split(':'); n = int(n); calls = [0]\n"
    "def die():\n"
    "    os.kill(os.getpid(), signal.SIGKILL)\n"
    "def dying(fn):\n"
    "    def wrapped(*a, **k):\n"
    "        calls[0] += 1\n"
    "        if calls[0] == n and kind != 'chunk':  # before the eval, the arrays, the manifest\n"
    "            die()\n"
    "        out = fn(*a, **k)\n"
    "        if calls[0] == n:  # the chunk's program is dispatched, its results not yet read\n"
    "            die()\n"
    "        return out\n"
    "    return wrapped\n"
    "from elvis_mjx.io import checkpoint\nfrom elvis_mjx.training import loop\n"
    "if kind == 'chunk':\n"
    "    make = loop.make_run_chunk\n"
    "    loop.make_run_chunk = lambda *a: dying(make(*a))\n"
    "elif kind == 'eval':\n"
    "    make_eval = loop.make_evaluate\n"
    "    loop.make_evaluate = lambda *a: dying(make_eval(*a))\n"
    "elif kind == 'save':\n"
    "    checkpoint.Checkpointer.save = dying(checkpoint.Checkpointer.save)\n"
    "elif kind == 'manifest':\n"
    "    checkpoint.write_manifest = dying(checkpoint.write_manifest)\n"
    "import train\n"
    "sys.exit(train.main(sys.argv[1:]))\n"
)


@pytest.mark.slow
def test_kill_resume_soak_ends_as_the_uninterrupted_run(cache_env, tmp_path):
    """Four SIGKILLs in a seeded random order (inside a chunk, inside an evaluation, before a
    checkpoint's arrays, between its arrays and its manifest), each followed by --resume: the run
    ends with the uninterrupted run's metrics rows (each step once), eval returns and final state.
    Every run is a process of its own with XLA's optimisations on (six runs of the same programs:
    they run longer than they compile). None runs in this one, whose eager ops may have compiled at
    the suite's other setting and round differently."""
    import train
    from elvis_mjx.io.outputs import read_metrics
    from elvis_mjx.training.loop import make_trainer
    from tests.conftest import OPTIMIZED, TINY
    from tests.test_loop import _learning_rows

    def soak(logdir, kill="none:0", resume=()):
        return subprocess.run(
            [sys.executable, "-c", HOOKS, *TINY, f"--logdir={logdir}", *SOAK, *resume],
            env=dict(cache_env, **OPTIMIZED, SOAK_KILL=kill),
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=600,
        )

    ref = tmp_path / "ref"
    r = soak(ref)
    assert r.returncode == 0, r.stderr[-2000:]
    rng = np.random.default_rng(0)
    # Each moment comes after the segment's first checkpoint, so that every resume has one to start from.
    moments = [("chunk", 2), ("eval", 1), ("save", 2), ("manifest", 2)]
    moments = [moments[i] for i in rng.permutation(len(moments))]
    run = tmp_path / "soak"
    kills = 0
    for i, (kind, n) in enumerate(moments):
        resume = ["--resume"] if (run / "checkpoints").is_dir() and any((run / "checkpoints").iterdir()) else []
        r = soak(run, f"{kind}:{n}", resume)
        assert r.returncode in (-signal.SIGKILL, 0), (i, kind, r.stderr[-2000:])
        kills += r.returncode == -signal.SIGKILL
    r = soak(run, resume=["--resume"])
    assert r.returncode == 0, r.stderr[-2000:]
    assert _learning_rows(run) == _learning_rows(ref)
    rows = read_metrics(run / "metrics.jsonl")
    chunk_steps = [r["step"] for r in rows if "train/update_phases" in r]
    assert kills == len(moments), f"{kills} of {len(moments)} kills happened before the run finished"
    assert chunk_steps == list(range(100, SOAK_STEPS + 1, 100))
    assert [r["step"] for r in rows if "eval/return_mean" in r] == list(range(200, SOAK_STEPS + 1, 200))
    # The checkpoint killed between its arrays and its manifest was never trained from: moved aside.
    assert any(p.name.endswith(".unverified") for p in (run / "checkpoints").iterdir())
    # The final state, restored from each run's last checkpoint, is the same to the bit.
    cfg = train.resolve_config(train.build_parser().parse_args([*TINY, f"--logdir={ref}", *SOAK, "--resume"]))
    assert_same_final_params(make_trainer(cfg), ref, run)


def assert_same_final_params(trainer, *runs: pathlib.Path) -> None:
    """The parameters of each run folder's newest checkpoint are the same to the bit."""
    from elvis_mjx.io.checkpoint import Checkpointer

    like = jax.eval_shape(trainer.init, trainer.seed_keys(0))
    like = jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), like)
    states = []
    for d in runs:
        ck = Checkpointer(d / "checkpoints")
        states.append(ck.restore(like, log=lambda m: None)[1].agent.params)
        ck.close()
    for other in states[1:]:
        for a, b in zip(jax.tree.leaves(states[0]), jax.tree.leaves(other), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def _rss_mib() -> float:
    """This process's resident memory now (not its peak), MiB."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


@pytest.mark.usefixtures("optimized")  # 120 chunks
def test_host_memory_stays_flat_over_120_chunks(tmp_path):
    """120 chunks of the loop as train.py runs them (the jitted chunk, its host updates, a metrics
    row each): the resident memory after chunk 120 is within 64 MiB of that after chunk 20, when
    every program has compiled (a carry of ~2 MiB kept per chunk would grow it by ~200 MiB)."""
    from elvis_mjx.io.outputs import MetricsLogger
    from elvis_mjx.presets import make_config
    from elvis_mjx.training.loop import make_trainer
    from tests.conftest import IMAGE, TASK

    cfg = make_config(
        "tiny",
        {
            "env.image_size": IMAGE,
            "env.episode_length": 25,
            "train.seed_steps": 20,
            "train.replay_capacity": 2000,
            "train.train_every": 25,
        },
        task=TASK,
        chunk_steps=5,
        logdir=str(tmp_path),
    )
    trainer = make_trainer(cfg)
    carry = trainer.shard(jax.jit(trainer.init)(jax.random.PRNGKey(0)))
    log = MetricsLogger(tmp_path, tensorboard=False)
    rss = {}
    for i in range(1, 121):
        carry, summary = trainer.run_chunk(carry)
        log.log(int(carry.env_steps), summary)
        if i in (20, 120):
            rss[i] = _rss_mib()
    log.close()
    print(f"resident memory after chunk 20: {rss[20]:.0f} MiB, after chunk 120: {rss[120]:.0f} MiB")
    assert rss[120] - rss[20] < 64, rss
