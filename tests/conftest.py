import os

# Tests run on the CPU with float32, the way CI runs them; MuJoCo's renderer (for the renderer
# parity tests) uses OSMesa when there is no display.
os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Most of the suite's time is XLA:CPU compiling programs that then run a few times, so the suite
# compiles for speed of compiling (`python bench/xla_cpu_levels.py`; docs/BENCHMARKS.md, "The test
# suite's time"):
# - XLA's classic fusion codegen, not its newer fusion emitters: the tiny update compiles in 13 s,
#   not 17.5, and runs as fast;
# - most optimisations off (LLVM at -O0): an MJX step compiles in 34 s, not 50; code runs ~5x slower
#   than at -O2. Tests whose programs run long ask for them back (`optimized`): LLVM at -O1 without
#   its expensive passes (the XLA_FLAGS below), which compiles faster than -O2 (the tiny update in
#   18 s, not 24-30) and runs 1.2-1.4x slower.
# Subprocesses inherit both. The learning tests run train.py with LLVM at its default -O2.
CODEGEN_XLA_FLAGS = "--xla_cpu_multi_thread_eigen=true --xla_cpu_use_fusion_emitters=false"
SUITE_XLA_FLAGS = CODEGEN_XLA_FLAGS + " --xla_backend_optimization_level=1 --xla_llvm_disable_expensive_passes=true"
os.environ.setdefault("XLA_FLAGS", SUITE_XLA_FLAGS)
os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "1")

import jax  # noqa: E402
import pytest  # noqa: E402

OPTIMIZED = {"JAX_DISABLE_MOST_OPTIMIZATIONS": "0"}


def has_gpu() -> bool:
    try:
        return any(d.platform == "gpu" for d in jax.devices())
    except RuntimeError:
        return False


# Tests that read the shared TINY run, or run the TINY config again in a subprocess, go to one
# pytest-xdist worker (`--dist loadgroup`, scripts/test.sh): the run is built once, and the
# subprocesses hit the compilation cache it filled.
TINY_RUN_GROUP = ("test_sigterm_checkpoints_at_the_chunk_boundary_and_resumes",)


def pytest_collection_modifyitems(config, items):
    # The longest tests (marked slow) first: xdist hands out work in this order, and a long test
    # handed out last would hold its worker while the other one idles.
    items.sort(key=lambda item: "slow" not in item.keywords)
    for item in items:
        if "full_run" in item.fixturenames or item.name.startswith(TINY_RUN_GROUP):
            item.add_marker(pytest.mark.xdist_group("tiny_run"))
    if has_gpu():
        return
    skip = pytest.mark.skip(reason="needs a GPU (JAX sees none)")
    for item in items:
        if "gpu" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def optimized():
    """XLA's optimisations on again (at the suite's -O1), for a test whose programs run long enough
    to pay for them. A subprocess of such a test gets them with `OPTIMIZED` in its environment."""
    before = jax.config.read("jax_disable_most_optimizations")
    jax.config.update("jax_disable_most_optimizations", False)
    yield
    jax.config.update("jax_disable_most_optimizations", before)


# ---------------------------------------------------------------- a shared tiny training run
import pathlib  # noqa: E402
import sys  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
# The loop, resume and CLI tests run on the pure-JAX toy task (no MJX build, a fraction of a second to
# compile); the MJX tasks have their own parity tests, and `cartpole_run` gives the viewer a real scene.
TASK = "toy_reach"
# 4 envs x 25 loop steps = 100 agent steps per chunk; episodes of 25 steps; learning after 50;
# IMAGE x IMAGE frames, the smallest the encoder takes: a TINY chunk runs in ~2.3 s instead of
# ~3.1 at 32x32 (`python bench/tiny_run_time.py`); the benchmarks' 64x64 is what
# test_render checks against MuJoCo for every task.
IMAGE = 16
TINY = [
    "--preset=tiny",
    f"--task={TASK}",
    "--num-envs=4",
    "--chunk-steps=25",
    "--env.episode-length=25",
    f"--env.image-size={IMAGE}",
    "--train.seed-steps=50",
    "--eval-every=200",
    "--checkpoint-every=100",
    "--eval-episodes=2",
    "--progress=false",
]


def run_train(args: list[str]) -> int:
    sys.path.insert(0, str(ROOT))
    import train

    return train.main(TINY + args)


@pytest.fixture(scope="session", autouse=True)
def compilation_cache(tmp_path_factory):
    """One persistent XLA compilation cache for the whole suite, shared by the pytest-xdist workers
    and the subprocesses they start (pytest's temporary folder, so old ones are removed): the same
    program built by two tests, on either worker, compiles once."""
    base = tmp_path_factory.getbasetemp()
    cache = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "xla_cache"
    cache.mkdir(exist_ok=True)
    settings = {
        "jax_compilation_cache_dir": str(cache),
        "jax_persistent_cache_min_compile_time_secs": 0.0,
        "jax_persistent_cache_min_entry_size_bytes": 0,
    }
    for name, value in settings.items():
        jax.config.update(name, value)
        os.environ[name.upper()] = str(value)  # for subprocesses
    return cache


@pytest.fixture(scope="session")
def cache_env(compilation_cache):
    """The environment for a subprocess: the suite's settings, its compilation cache included."""
    return dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT))


@pytest.fixture(scope="session")
def full_run(tmp_path_factory, cache_env):
    """200 agent steps of the TINY config in one go (outputs, resume reference, viewer input)."""
    logdir = tmp_path_factory.mktemp("runs") / "full"
    assert run_train([f"--logdir={logdir}", "--steps=200"]) == 0
    return logdir


@pytest.fixture(scope="session")
def cartpole_run(tmp_path_factory):
    """A run folder on cartpole_balance (an MJX task, so the viewer has a scene) in the files' real
    schema, written without training: config.json of the TINY config, metrics rows of two chunks and
    two evals, and an eval rollout whose arrays have the shapes and dtypes the run's own evaluation
    gives (jax.eval_shape of Trainer.evaluate: nothing is compiled). The pose moves smoothly over
    the episode. Writing these files from a real run is test_loop's test_outputs_exist_and_parse."""
    import jax
    import numpy as np

    from elvis_mjx.io import rollout
    from elvis_mjx.io.outputs import MetricsLogger
    from elvis_mjx.training.loop import make_trainer

    logdir = tmp_path_factory.mktemp("runs") / "cartpole"
    logdir.mkdir()
    sys.path.insert(0, str(ROOT))
    import train

    args = train.build_parser().parse_args([*TINY, "--task=cartpole_balance", f"--logdir={logdir}"])
    cfg = train.resolve_config(args)
    trainer = make_trainer(cfg)
    carry = jax.eval_shape(trainer.init, jax.random.PRNGKey(0))
    returns, shapes, _ = jax.eval_shape(trainer.evaluate, carry.agent, jax.random.PRNGKey(1))
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 3.0, shapes.obs.shape[0])

    def fill(x):
        if x.dtype == np.uint8:
            return rng.integers(0, 256, x.shape, dtype=np.uint8)
        if np.issubdtype(x.dtype, np.integer):
            return rng.integers(0, trainer.cfg.planner.modes, x.shape).astype(x.dtype)
        return rng.uniform(-1, 1, x.shape).astype(x.dtype)

    recs = jax.tree.map(fill, shapes)
    wave = np.sin(t)[:, None] * np.linspace(0.5, 1.0, recs.task["qpos"].shape[1])[None]
    recs = recs.replace(task={"qpos": wave.astype(np.float32), "qvel": np.cos(t)[:, None] * wave.astype(np.float32)})
    (logdir / "config.json").write_text(cfg.to_json())
    log = MetricsLogger(logdir, tensorboard=False)
    for step in (100, 200):
        log.log(step, {"train/episodes": 4.0, "train/episode_return": 10.0 + step / 20, "loss/world_model": 1.0})
    # Two evals, so that the eval chart draws a line (one point is a dot a few pixels wide).
    log.log(100, {"eval/return_mean": 8.0, "eval/return_std": 1.0})
    log.log(200, {"eval/return_mean": 12.0, "eval/return_std": 1.0})
    log.close()
    (logdir / "rollouts").mkdir()
    rollout.write(logdir / "rollouts" / "eval_000000200.npz", cfg.task, 200, recs, fill(returns))
    return logdir
