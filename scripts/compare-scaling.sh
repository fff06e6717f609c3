#!/usr/bin/env bash
# Two builds of the in-process `scaling` example alternated (docs/benchmarks.md, "Large swarms
# and late robots, session 9"): old new old new …, ROUNDS rounds per N, then the median, max and
# min ticks/s of each and the ratio of the medians. Build each with `cargo build --release -p swarmseg-world --example
# scaling` (a git worktree of the old commit for the old one) and copy the binary aside.
#
#   ROUNDS=5 scripts/compare-scaling.sh OLD_BIN NEW_BIN 10000 [N …]
#   ROBOT_STEPS=3000000 (default) robot-steps timed per run; THREADS=2 for the parallel tick;
#   COLUMN=8: the inverse of the median tick instead of the run's ticks/s (less moved by a
#   moment of stolen CPU; both builds' `scaling` must print it);
#   OLD_THREADS / NEW_THREADS for one side each (one binary against itself on 1 and 2 threads:
#   OLD_THREADS=1 NEW_THREADS=2 scripts/compare-scaling.sh BIN BIN 1000)
set -euo pipefail
[ $# -ge 3 ] || { echo "usage: $0 OLD_BIN NEW_BIN N [N ...]" >&2; exit 2; }
old=$1; new=$2; shift 2
rounds=${ROUNDS:-5}
export ROBOT_STEPS=${ROBOT_STEPS:-3000000}
echo "$(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg), $rounds rounds, $ROBOT_STEPS robot-steps a run"
for n in "$@"; do
  declare -A runs=([old]="" [new]="")
  for _ in $(seq "$rounds"); do
    for which in old new; do
      bin=$old; threads=${OLD_THREADS:-${THREADS:-}}
      [ "$which" = new ] && { bin=$new; threads=${NEW_THREADS:-${THREADS:-}}; }
      if [ -n "$threads" ]; then out=$(THREADS=$threads "$bin" "$n"); else out=$(env -u THREADS "$bin" "$n"); fi
      runs[$which]+="$(echo "$out" | tail -1 | awk -v c="${COLUMN:-3}" '{print $c}') "
    done
  done
  declare -A median=()
  for which in old new; do
    line=$(echo "${runs[$which]}" | tr ' ' '\n' | grep . | sort -n | awk -v n="$n" -v w="$which" \
      '{a[NR]=$1} END {printf "N %7d %s  median %10.1f  max %10.1f  min %10.1f ticks/s\n", n, w, a[int((NR+1)/2)], a[NR], a[1]}')
    echo "$line"
    median[$which]=$(echo "$line" | awk '{print $5}')
  done
  awk -v n="$n" -v o="${median[old]}" -v w="${median[new]}" \
    'BEGIN {printf "N %7d speed-up (median new / median old) %.2fx\n", n, w / o}'
done
