#!/usr/bin/env bash
# One device call as a list of steps, each under its own time limit, each writing its log (and the
# bench's .md/.json) straight into $OUT so that a step cut off by the call's limit loses only itself.
#   bench/gpu_call.sh "NAME:SECONDS:python3 bench/X.py ARGS" ["NAME:SECONDS:..." ...]
# Needs .whl/ and .assets/ carried (bench/gpu_env.sh).
set -uo pipefail
cd "$(dirname "$0")/.."
source bench/gpu_env.sh
export PYTHONUNBUFFERED=1 JAX_COMPILATION_CACHE_DIR=/tmp/elvis_xla_cache JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS=0
OUT="${OUT:-bench/out}"; mkdir -p "$OUT"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$OUT/gpu.txt"
git log -1 --format=%h 2>/dev/null | tee -a "$OUT/gpu.txt"
for spec in "$@"; do
  name=${spec%%:*}; rest=${spec#*:}; secs=${rest%%:*}; cmd=${rest#*:}
  t=$(date +%s)
  timeout "$secs" bash -c "$cmd" > "$OUT/$name.log" 2>&1
  echo "$name rc=$? $(( $(date +%s) - t )) s" | tee -a "$OUT/gpu.txt"
done
