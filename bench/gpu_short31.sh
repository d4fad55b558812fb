#!/usr/bin/env bash
# Issue 31's update questions in one short device call (~6-7 minutes after the machine starts), for a
# lease too short for learning runs: the bf16 matmul peak (peak.txt), a convolution's kernel gradient
# in and out of a scan (conv_in_scan.txt), the per-op profile of the default preset's 64 x 64 update in
# float32 and bfloat16 (profile.md: updates/s, by part, top ops), then the same update at --seeds 1
# and 4 (seeds_model.txt). Each table is written as it finishes.
#   bash bench/gpu_short31.sh
#   LIMITS="40 200 120" bash bench/gpu_short31.sh   # each step's seconds (peak and conv, profile, seeds), for ~10 minutes left
set -uo pipefail
cd "$(dirname "$0")/.."
source bench/gpu_bench.sh
read -r t_peak t_prof t_seeds <<< "${LIMITS:-40 230 170}"
git log -1 --format=%h 2>/dev/null | tee -a "$OUT/gpu.txt"
t "$t_peak" python3 bench/peak.py | tee "$OUT/peak.txt"
# Is a convolution's kernel gradient slower in a scan body on the card too, as on XLA:CPU (BENCHMARKS)?
t "$t_peak" python3 bench/conv_cpu.py --in-scan --frames 4096 --size 64 --depth 16 | tee "$OUT/conv_in_scan.txt"
PYTHONUNBUFFERED=1 t "$t_prof" python3 bench/profile_update.py --preset default --batch 64x64 --dtypes float32 bfloat16 \
  --updates 5 --out "$OUT" | tee "$OUT/profile.log"
t "$t_seeds" python3 bench/model.py --preset default --batch 64x64 --dtypes float32 --seeds 1 4 --updates 5 | tee "$OUT/seeds_model.txt"
