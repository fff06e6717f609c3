#!/usr/bin/env bash
# The cost of the scenario-wide barrier certificate ([barrier], docs/bridge.md "Mutual
# avoidance"): `swarmseg sim` of examples/radial-robotarium-unicycle.toml (15 GRITSbot
# unicycles, radial Scenario 2) for seeds 1..N, without and with [barrier] (D_s = 0.22 m, the
# arena walls, the default speed limit), and with the speed limit alone (D_s = 1e-3 m: no pair
# is ever in play). Prints one row per seed: first segregated tick and smallest distance
# between controlled points over all ticks, then the medians.
#
#   scripts/barrier-cost.sh [SEEDS=10] [SWARMSEG=target/release/swarmseg]
set -euo pipefail
N="${1:-10}"
BIN="${2:-target/release/swarmseg}"
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
TMP="$(mktemp -d)"
trap 'rm -rf "$TMP"' EXIT
BASE="$ROOT/examples/radial-robotarium-unicycle.toml"
cp "$BASE" "$TMP/off.toml"
{ cat "$BASE"; printf '\n[barrier]\nsafety_distance = 0.22\narena_min = [-1.6, -1.0]\narena_max = [1.6, 1.0]\n'; } >"$TMP/on.toml"
{ cat "$BASE"; printf '\n[barrier]\nsafety_distance = 0.001\n'; } >"$TMP/speed.toml"
for seed in $(seq 1 "$N"); do
    for v in off on speed; do
        "$BIN" sim "$TMP/$v.toml" --seed "$seed" --steps 4000 --record-every 1 -q --no-viz \
            --force --out "$TMP/$v-$seed" >/dev/null 2>&1
    done
done
python3 - "$TMP" "$N" <<'PY'
import csv, json, statistics, sys
tmp, n = sys.argv[1], int(sys.argv[2])
def fig(d):
    s = json.load(open(f"{tmp}/{d}/summary.json"))
    rows = list(csv.DictReader(open(f"{tmp}/{d}/metrics.csv")))
    start = float(rows[0]["min_distance"])
    return s["first_segregated_tick"], s["min_distance"], start
print("seed | start min dist | off: seg, min dist | on: seg, min dist | speed limit only: seg")
cols = {"off": [], "on": [], "speed": []}
for seed in range(1, n + 1):
    f = {v: fig(f"{v}-{seed}") for v in cols}
    for v in cols:
        cols[v].append(f[v])
    print(f"{seed} | {f['off'][2]:.3f} | {f['off'][0]}, {f['off'][1]:.3f} | {f['on'][0]}, {f['on'][1]:.3f} | {f['speed'][0]}")
def med(v):
    t = [x[0] if x[0] is not None else 4000 for x in cols[v]]
    return statistics.median(t)
print(f"median first segregated tick (never = 4000): off {med('off')}, on {med('on')}, speed limit only {med('speed')}")
print(f"runs segregated within 4000 ticks: off {sum(x[0] is not None for x in cols['off'])}/{n}, on {sum(x[0] is not None for x in cols['on'])}/{n}, speed {sum(x[0] is not None for x in cols['speed'])}/{n}")
print(f"smallest distance, all seeds: off {min(x[1] for x in cols['off']):.3f}, on {min(x[1] for x in cols['on']):.3f} (min start {min(x[2] for x in cols['on']):.3f})")
PY
