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
.venv/bin/python -m pip install -q --upgrade pip
# Byte-compiled at install (pip's default): with PYTHONDONTWRITEBYTECODE set, as on the development
# machine, nothing is compiled later, and every process would compile jax from source on import.
.venv/bin/python -m pip install -q -e ".[test]"
echo "setup: ok ($(.venv/bin/python -c 'import jax; print("jax", jax.__version__)'))"
