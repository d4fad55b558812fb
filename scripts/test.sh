#!/usr/bin/env bash
# The test suite on the CPU (GPU-only checks skip themselves). Extra args go to pytest.
# Tests run in TEST_WORKERS processes (default 2, pytest-xdist): most of the suite's time is XLA
# compiling and JAX tracing; tracing is serial, and a compile alone runs 1.7-1.8x faster on two cores than on one
# (docs/BENCHMARKS.md, "XLA:CPU's settings for the suite"), so two workers keep both cores of a 2-core
# machine busy. Tests of one xdist_group (tests/conftest.py) run on one worker.
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL="${MUJOCO_GL:-osmesa}" JAX_PLATFORMS="${JAX_PLATFORMS:-cpu}"
# One command per line: under `set -e` a failing lint stops the script (in an `a && b` list it would
# not). No cache: its verdicts on import order can outlive the modules they were based on.
.venv/bin/ruff check --no-cache .
.venv/bin/ruff format --no-cache --check .
# The type check runs beside the tests (it is single-threaded and takes ~14 s); its verdict is
# printed and counted after them. The settings and the files: pyproject.toml, [tool.mypy].
typed=$(mktemp)
.venv/bin/python -m mypy --no-incremental >"$typed" 2>&1 &
mypy_pid=$!
rc=0
.venv/bin/python -m pytest -q -n "${TEST_WORKERS:-2}" --dist loadgroup "$@" || rc=$?
if wait "$mypy_pid"; then
  tail -1 "$typed"
else
  cat "$typed" >&2
  echo "test.sh: the type check failed" >&2
  rc=1
fi
rm -f "$typed"
exit "$rc"
