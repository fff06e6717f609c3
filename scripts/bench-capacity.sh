#!/usr/bin/env bash
# Real-time capacity of `swarmseg run` (docs/benchmarks.md, "Real-time capacity"): late fraction
# of the robots' actions against the number of robot processes, at 20, 50 and 100 Hz, and the
# start-up time (world spawned → READY, READY → last robot spawned, READY → every robot's hello);
# pub50_ms: when the world had published a tick's observations (median, after the tick's start),
# wlate: ticks it published only after their deadline (every robot late in each). Radial Scenario 2, groups of 10, each run
# SECONDS of simulated time (default 6). Usage: scripts/bench-capacity.sh [N ...] (default
# 100 200 300 500). Needs a release build; prints one line per run.
#
# DENSITY=held spreads the swarm with N (initial σ = 5·√(N/15) m, the density of 15 robots at
# σ = 5 m, as `scripts/bench-scaling.sh` does): each robot then hears a handful of others. By
# default σ stays 5 m whatever N, so 500 robots start packed (~110 messages in each inbox).
set -euo pipefail
cd "$(dirname "$0")/.."
ns=("$@"); [ ${#ns[@]} -gt 0 ] || ns=(100 200 300 500)
secs=${SECONDS_PER_RUN:-6}
cargo build --release -q -p swarmseg
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
printf '%5s %5s %7s %8s %9s %9s %9s %9s %9s %9s %9s\n' N Hz ticks late% p50_ms p99_ms pub50_ms wlate world_s spawn_s ready_s
for n in "${ns[@]}"; do
  g=$(python3 -c "import sys; n=int(sys.argv[1]); k=max(1,n//10); print(','.join(str(n//k + (1 if i < n%k else 0)) for i in range(k)))" "$n")
  for hz in 20 50 100; do
    steps=$(( secs * hz ))
    out="$work/rt-$n-$hz"
    scenario=()
    if [ "${DENSITY:-}" = held ]; then
      std=$(python3 -c "import sys; print(5.0 * (int(sys.argv[1]) / 15) ** 0.5)" "$n")
      sed "s/^std = .*/std = $std/" examples/radial-s2.toml > "$work/s-$n.toml"
      scenario=("$work/s-$n.toml")
    fi
    target/release/swarmseg run -q --mode realtime --rate "$hz" --groups "$g" --steps "$steps" \
      --record-every "$steps" --no-viz --out "$out" "${scenario[@]}" >/dev/null 2>&1 || true
    python3 - "$out/summary.json" "$n" "$hz" <<'PY'
import json, sys
try:
    s = json.load(open(sys.argv[1]))
except (OSError, ValueError) as e:
    print(f"{sys.argv[2]:>5} {sys.argv[3]:>5} run failed: {e}"); sys.exit()
rt = s["runtime"]
f = lambda k: rt.get(k, float("nan"))
print(f"{int(sys.argv[2]):>5} {int(sys.argv[3]):>5} {s['ticks_run']:>7} {100 * f('late_fraction'):>8.2f} "
      f"{f('lateness_ms_p50'):>9.2f} {f('lateness_ms_p99'):>9.2f} {f('publish_ms_p50'):>9.2f} {rt.get('world_late_ticks', -1):>9} "
      f"{f('world_start_seconds'):>9.3f} {f('spawn_seconds'):>9.3f} {f('ready_seconds'):>9.3f}")
PY
  done
done
