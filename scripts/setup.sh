#!/usr/bin/env bash
# Idempotent setup: a virtualenv in .venv with the package and its test extras.
# Usage: scripts/setup.sh            (from anywhere; works on a fresh clone)
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-python3}"
# dm_control's import of its renderer needs an OpenGL library even when nothing is drawn with it;
# OSMesa is the headless one (only the parity tests and asset export import dm_control).
if ! ldconfig -p 2>/dev/null | grep -q libOSMesa; then
  if command -v apt-get >/dev/null && [ "$(id -u)" = 0 ]; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libosmesa6 >/dev/null
  else
    echo "setup: libOSMesa not found; install libosmesa6 (Debian/Ubuntu) for dm_control" >&2
  fi
fi
[ -x .venv/bin/python ] || "$PY" -m venv .venv
# Byte-compiled at install: with PYTHONDONTWRITEBYTECODE set, as on the development machine, nothing
# is compiled later, and every process would compile jax from source on import. uv (a pip package)
# resolves the same versions as pip and installs them in 28 s instead of 66 on the 2-core machine
# (docs/BENCHMARKS.md, "The test suite's time"); pip is the fallback where uv cannot be had.
if ! { .venv/bin/python -m pip install -q uv &&
  .venv/bin/python -m uv pip install -q --python .venv/bin/python --compile-bytecode -e ".[test]"; }; then
  echo "setup: uv failed, installing with pip" >&2
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e ".[test]"
fi
echo "setup: ok ($(.venv/bin/python -c 'import jax; print("jax", jax.__version__)'))"
