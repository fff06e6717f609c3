#!/usr/bin/env bash
# Lockstep across processes against its floor (docs/benchmarks.md, "The floor of a lockstep
# tick"): the bench `lockstep_floor` (the world wakes N processes, each replies once, no
# payload; iceoryx2 events as swarmseg used them up to protocol 6, one futex word in shared
# memory for all, and swarmseg's bell: a futex word per robot and a countdown), then
# `swarmseg run` in lockstep at the same N (radial Scenario 2, groups of 10), in one run so the
# figures compare. Usage: scripts/bench-lockstep-floor.sh [N ...]   (default 10 100 300)
set -euo pipefail
cd "$(dirname "$0")/.."
ns=("${@:-10 100 300}")
# shellcheck disable=SC2206
ns=(${ns[*]})
cargo build --release -q -p swarmseg
cargo bench -q -p swarmseg-ipc --bench lockstep_floor -- "${ns[@]}"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
echo
echo "swarmseg run --mode lockstep (radial Scenario 2, groups of 10):"
for n in "${ns[@]}"; do
  g=$(python3 -c "import sys; n=int(sys.argv[1]); k=max(1,n//10); print(','.join(str(n//k + (1 if i < n%k else 0)) for i in range(k)))" "$n")
  steps=$(( 200000 / n )); (( steps < 300 )) && steps=300; (( steps > 5000 )) && steps=5000
  target/release/swarmseg run -q --groups "$g" --steps "$steps" --record-every "$steps" --no-viz \
    --out "$work/run-$n" >/dev/null
  python3 - "$work/run-$n/summary.json" "$n" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
tps = s["ticks_per_second"]
print(f"swarmseg {int(sys.argv[2]):>4} {s['ticks_run']:>8} {tps:>9.0f} {1e6 / tps:>9.1f} {1e6 / tps / int(sys.argv[2]):>15.2f}")
PY
done
