#!/usr/bin/env bash
# Issue 32's one GPU question, "does it learn": bench/runs_learn32.txt's three runs side by side on one
# lent card (detached, each with --time-limit 1000 s so that it checkpoints and stops inside a 20-minute
# lease), polled in the same call and in later ones on the same warm machine. Each call writes
# $OUT/learn32.md (eval return beside the random policy and DreamerV3's published mean at equal frames;
# entropy, std, advantage mean, at-bound fraction, skipped updates, agent steps/s), $OUT/learn32.png
# (the curves and the published ones) and $OUT/learn.tgz (every run's metrics and logs).
#
#   bash bench/gpu_learn32.sh start 540    # call 1: start the runs, poll up to 540 s
#   EXTRA="--time-limit 480 --eval-every 2400" bash bench/gpu_learn32.sh start 560   # a short lease
#   bash bench/gpu_learn32.sh poll 540     # later calls: poll up to 540 s more (ends early once all stop)
#   RUNS_FILE=bench/runs_learn32_one.txt EXTRA="--time-limit 500 --eval-every 4000" bash bench/gpu_learn32.sh start 570
#                                          # ~12 minutes of device time left: ELVIS on cartpole_swingup alone
set -uo pipefail
cd "$(dirname "$0")/.."
OUT="${OUT:-bench/out}"; export RUNS="${RUNS:-/tmp/learn_runs}"
case "${1:-}" in
  # EXTRA: flags after the common ones (later flags win), e.g. a shorter --time-limit for a short lease.
  start) COMMON="$(cat bench/runs_learn32.common) ${EXTRA:-}" bash bench/gpu_runs.sh start "${RUNS_FILE:-bench/runs_learn32.txt}" || exit ;;
  poll) ;;
  *) echo "usage: bench/gpu_learn32.sh start|poll SECONDS" >&2; exit 2 ;;
esac
nvidia-smi --query-gpu=name,memory.used,utilization.gpu --format=csv,noheader 2>/dev/null
bash bench/gpu_runs.sh poll "${2:-0}" > /dev/null
source bench/gpu_env.sh
python3 bench/does_it_learn.py "$RUNS" --out "$OUT"
for f in "$RUNS"/*.log; do echo "== $f"; grep -v "^\s*$" "$f" | tail -3; done
