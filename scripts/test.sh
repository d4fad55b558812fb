#!/usr/bin/env bash
# The test suite on the CPU (GPU-only checks skip themselves). Extra args go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL="${MUJOCO_GL:-osmesa}" JAX_PLATFORMS="${JAX_PLATFORMS:-cpu}"
.venv/bin/ruff check . && .venv/bin/ruff format --check .
exec .venv/bin/python -m pytest -q "$@"
