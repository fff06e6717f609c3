#!/usr/bin/env bash
# Fig. 5.19 at the thesis's γ = 8 (examples/radial-robotarium-gamma8.toml) over seeds 1..N:
# first segregated tick, the tick it stays segregated from, the share of recorded ticks after
# 100 s (tick 3030) with radial order, and the minimum distance between two robots.
# Usage: scripts/gamma8-seeds.sh [SCENARIO] [N]   (needs a release build of swarmseg)
set -euo pipefail
scenario=${1:-examples/radial-robotarium-gamma8.toml}
n=${2:-10}
bin=${CARGO_TARGET_DIR:-target}/release/swarmseg
out=$(mktemp -d)
echo "seed first_tick first_s stays_from segregated_share_after_100s min_distance_m"
for s in $(seq 1 "$n"); do
  "$bin" sim "$scenario" --seed "$s" -q --no-viz --out "$out/$s" >/dev/null 2>&1
  python3 - "$out/$s" "$s" <<'PY'
import csv, json, sys
d, seed = sys.argv[1], sys.argv[2]
s = json.load(open(d + "/summary.json"))
rows = list(csv.DictReader(open(d + "/metrics.csv")))
late = [float(r["segregation_error"]) == 0 for r in rows if int(r["tick"]) >= 3030]
first = s["first_segregated_tick"]
print(seed, first, "-" if first is None else round(first * s["dt"], 1),
      s["settled_tick"], round(sum(late) / len(late), 2),
      round(min(float(r["min_distance"]) for r in rows), 3),
      "DIVERGED" if s["diverged_tick"] is not None else "")
PY
done
rm -rf "$out"
