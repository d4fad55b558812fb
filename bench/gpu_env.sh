# Sourced by the bench/gpu_*.sh scripts: makes the carried wheels (.whl/) importable when the lent
# machine has no mujoco.mjx, and points the tasks at the carried assets (.assets/) when present.
if ! python3 -c "import mujoco.mjx" >/dev/null 2>&1; then
  site=$(mktemp -d) && python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target "$site" .whl/*.whl && export PYTHONPATH="$PWD:$site" || exit 1
fi
export PYTHONPATH="${PYTHONPATH:-$PWD}" XLA_PYTHON_CLIENT_PREALLOCATE=false
# The carried asset folder when there is one; otherwise the tasks read dm_control's own (CPU machines).
if [ -d .assets/common ]; then export ELVIS_ASSETS="$PWD/.assets"; fi
