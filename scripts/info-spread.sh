#!/usr/bin/env bash
# The information a robot uses in the radial Scenario 1 runs of Fig. 5.17, against the initial
# spread (the thesis gives none): for each std and seed, the example with [initial] std changed,
# run by `swarmseg sim`, and three figures read off the run directory:
#   run_mean    summary.json mean_information_fraction (our headline: mean over all ticks)
#   until_seg   summary.json mean_information_until_segregated (ticks 0 ..= first segregated)
#   tick0       metrics.csv information_fraction of tick 0 (the initial cloud alone)
#
#   scripts/info-spread.sh [EXAMPLE.toml] [STDS] [SEEDS]
#   scripts/info-spread.sh examples/radial-s1-100.toml "5 10 20" "1 2 3"
# Needs a release build (cargo build --release -p swarmseg). Prints one TSV line per run and a
# mean per std. docs/results.md, "Information needed (Fig. 5.17)".
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BIN="${SWARMSEG_BIN:-$ROOT/target/release/swarmseg}"
EXAMPLE="${1:-$ROOT/examples/radial-s1-100.toml}"
STDS="${2:-2.5 5 7.5 10 15 20}"
SEEDS="${3:-1 2 3 4 5}"
[ -x "$BIN" ] || { echo "no $BIN: cargo build --release -p swarmseg" >&2; exit 1; }
grep -q '^std = ' "$EXAMPLE" || { echo "$EXAMPLE has no [initial] std line" >&2; exit 1; }
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT
printf 'example\tstd\tseed\tsegregated\tfirst_tick\trun_mean\tuntil_seg\ttick0\n'
for s in $STDS; do
    sed "s/^std = .*/std = $s/" "$EXAMPLE" > "$WORK/sc.toml"
    for seed in $SEEDS; do
        out="$WORK/run-$s-$seed"
        "$BIN" sim "$WORK/sc.toml" --seed "$seed" --out "$out" -q --no-viz >/dev/null
        python3 - "$out" "$(basename "$EXAMPLE" .toml)" "$s" "$seed" <<'PY'
import csv, json, sys
out, name, std, seed = sys.argv[1:]
s = json.load(open(f"{out}/summary.json"))
with open(f"{out}/metrics.csv") as f:
    tick0 = float(next(csv.DictReader(f))["information_fraction"])
u = s.get("mean_information_until_segregated")
print("\t".join([name, std, seed, str(s["segregated"]).lower(), str(s["first_segregated_tick"]),
                 f"{100 * s['mean_information_fraction']:.2f}",
                 "-" if u is None else f"{100 * u:.2f}", f"{100 * tick0:.2f}"]))
PY
        rm -rf "$out"
    done
done
