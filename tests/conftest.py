import os

# Tests run on the CPU with float32, the way CI runs them; MuJoCo's renderer (for the renderer
# parity tests) uses OSMesa when there is no display.
os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=true")

import jax  # noqa: E402
import pytest  # noqa: E402


def has_gpu() -> bool:
    try:
        return any(d.platform == "gpu" for d in jax.devices())
    except RuntimeError:
        return False


def pytest_collection_modifyitems(config, items):
    if has_gpu():
        return
    skip = pytest.mark.skip(reason="needs a GPU (JAX sees none)")
    for item in items:
        if "gpu" in item.keywords:
            item.add_marker(skip)


# ---------------------------------------------------------------- a shared tiny training run
import pathlib  # noqa: E402
import sys  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
TASK = "cartpole_balance"
# 4 envs x 25 loop steps = 100 agent steps per chunk; episodes of 25 steps; learning after 50.
TINY = [
    "--preset=tiny",
    f"--task={TASK}",
    "--num-envs=4",
    "--chunk-steps=25",
    "--episode-length=25",
    "--seed-steps=50",
    "--eval-every=200",
    "--checkpoint-every=100",
    "--eval-episodes=2",
    "--progress=false",
]


def run_train(args: list[str]) -> int:
    sys.path.insert(0, str(ROOT))
    import train

    return train.main(TINY + args)


@pytest.fixture(scope="session")
def cache_env(tmp_path_factory):
    """XLA's persistent compilation cache for this session, in-process and for subprocesses:
    every run with the TINY config compiles once."""
    cache = tmp_path_factory.mktemp("xla_cache")
    jax.config.update("jax_compilation_cache_dir", str(cache))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    env = dict(os.environ)
    env.update(
        JAX_COMPILATION_CACHE_DIR=str(cache),
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
        JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0",
        JAX_PLATFORMS="cpu",
        PYTHONPATH=str(ROOT),
    )
    return env


@pytest.fixture(scope="session")
def full_run(tmp_path_factory, cache_env):
    """200 agent steps of the TINY config in one go (outputs, resume reference, viewer input)."""
    logdir = tmp_path_factory.mktemp("runs") / "full"
    assert run_train([f"--logdir={logdir}", "--steps=200"]) == 0
    return logdir
