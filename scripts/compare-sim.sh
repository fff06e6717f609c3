#!/usr/bin/env bash
# Two builds of `swarmseg sim` side by side on one command line: OLD NEW OLD NEW … (ROUNDS,
# default 5), each into a fresh run directory; prints each side's median, max and min ticks/s
# (from summary.json: the whole run, recording included) and the ratio of the medians, and
# `cmp`s the two sides' trajectory and metrics files of the last round.
#
#   ROUNDS=5 scripts/compare-sim.sh OLD_SWARMSEG NEW_SWARMSEG SCENARIO [sim options …]
#   e.g. 10,000 robots in 1,000 groups recording every tick (the default for 300 steps), the
#   density of the thesis's runs:
#   sed 's/^std = 5.0/std = 130.0/' examples/radial-s2.toml > /tmp/k10.toml
#   scripts/compare-sim.sh /tmp/old/swarmseg target/release/swarmseg /tmp/k10.toml \
#     --groups "$(python3 -c "print(','.join(['10'] * 1000))")" --steps 300
set -euo pipefail
[ $# -ge 3 ] || { echo "usage: $0 OLD_SWARMSEG NEW_SWARMSEG SCENARIO [sim options ...]" >&2; exit 2; }
old=$1; new=$2; shift 2
rounds=${ROUNDS:-5}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
args="$*"
(( ${#args} > 100 )) && args="${args:0:100}…"
echo "$(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg), $rounds rounds: sim $args"
declare -A runs=([old]="" [new]="")
for r in $(seq "$rounds"); do
  for side in old new; do
    bin=$old; [[ $side == new ]] && bin=$new
    rm -rf "$work/$side"
    "$bin" sim "$@" -q --no-viz --out "$work/$side" >/dev/null 2>&1
    runs[$side]+="$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['ticks_per_second'])" "$work/$side/summary.json") "
  done
done
declare -A median=()
for side in old new; do
  line=$(echo "${runs[$side]}" | tr ' ' '\n' | grep . | sort -g | awk -v w="$side" \
    '{a[NR]=$1} END {printf "%s  median %10.1f  max %10.1f  min %10.1f ticks/s\n", w, a[int((NR+1)/2)], a[NR], a[1]}')
  echo "$line"
  median[$side]=$(echo "$line" | awk '{print $3}')
done
awk -v o="${median[old]}" -v w="${median[new]}" 'BEGIN {printf "speed-up (median new / median old) %.2fx\n", w / o}'
for f in trajectory.csv metrics.csv trajectory.parquet metrics.parquet; do
  [ -e "$work/old/$f" ] || continue
  if cmp -s "$work/old/$f" "$work/new/$f"; then echo "$f: same bytes"; else echo "$f: DIFFERENT"; fi
done
