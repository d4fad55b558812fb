# Sourced by the bench/gpu_*.sh scripts: makes the carried wheels (.whl/) importable when the lent
# machine has no mujoco.mjx, and points the tasks at the carried assets (.assets/).
if ! python3 -c "import mujoco.mjx" 2>/dev/null; then
  site=$(mktemp -d) && python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target "$site" .whl/*.whl && export PYTHONPATH="$PWD:$site" || exit 1
fi
export PYTHONPATH="${PYTHONPATH:-$PWD}" ELVIS_ASSETS="$PWD/.assets" XLA_PYTHON_CLIENT_PREALLOCATE=false
