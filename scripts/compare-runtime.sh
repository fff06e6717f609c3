#!/usr/bin/env bash
# Two builds of `swarmseg run` side by side (docs/benchmarks.md, "The bell"): OLD and NEW are
# swarmseg binaries (each next to its own swarmseg-world and swarmseg-robot), run alternately
# OLD NEW OLD NEW … (ROUNDS, default 3) on radial Scenario 2 in groups of 10.
#   lockstep (default): ticks/s, wall and CPU µs per robot and tick (CPU = user + sys of the
#     launcher and all its children, /usr/bin/time), and `cmp` of the two trajectories;
#   MODE=realtime RATE=HZ STEPS=K: late fraction, lateness p50/p99, start-up times.
# Build the old side in a worktree of its own, e.g.
#   git worktree add /tmp/old 4b3aea6
#   (cd /tmp/old && CARGO_TARGET_DIR=/tmp/old-target cargo build --release -p swarmseg)
#   scripts/compare-runtime.sh /tmp/old-target/release/swarmseg target/release/swarmseg 10 100 300
set -euo pipefail
[ $# -ge 3 ] || { echo "usage: $0 OLD_SWARMSEG NEW_SWARMSEG N [N ...]" >&2; exit 2; }
old=$1; new=$2; shift 2
rounds=${ROUNDS:-3}
mode=${MODE:-lockstep}
rate=${RATE:-50}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
groups() { python3 -c "import sys; n=int(sys.argv[1]); g=max(1,n//10); print(','.join(str(n//g + (1 if i < n%g else 0)) for i in range(g)))" "$1"; }
for n in "$@"; do
  if [[ $mode == lockstep ]]; then
    steps=$(( 200000 / n )); (( steps < 300 )) && steps=300; (( steps > 5000 )) && steps=5000
  else
    steps=${STEPS:-300}
  fi
  for r in $(seq "$rounds"); do
    for side in old new; do
      bin=$old; [[ $side == new ]] && bin=$new
      out=$work/$side-$n-$r
      if [[ $mode == lockstep ]]; then
        /usr/bin/time -f "%U %S" -o "$work/time" "$bin" run -q --groups "$(groups "$n")" \
          --steps "$steps" --record-every "$steps" --no-viz --out "$out" >/dev/null 2>&1
        read -r u s < "$work/time"
        python3 - "$out/summary.json" "$side" "$n" "$u" "$s" <<'PY'
import json, sys
s = json.load(open(sys.argv[1])); side, n, u, sy = sys.argv[2], int(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5])
t, tps = s["ticks_run"], s["ticks_per_second"]
print(f"{side} N={n} ticks/s={tps:.0f} wall_us/robot/tick={1e6 / tps / n:.2f} "
      f"cpu_us/robot/tick={(u + sy) * 1e6 / t / n:.2f} (user {u * 1e6 / t / n:.2f})")
PY
      else
        "$bin" run -q --mode realtime --rate "$rate" --groups "$(groups "$n")" --steps "$steps" \
          --record-every "$steps" --no-viz --out "$out" >/dev/null 2>&1 || true
        python3 - "$out/summary.json" "$side" "$n" "$rate" <<'PY'
import json, sys
try:
    s = json.load(open(sys.argv[1]))
except (OSError, ValueError) as e:
    print(f"{sys.argv[2]} N={sys.argv[3]} run failed: {e}"); sys.exit()
rt = s["runtime"]
print(f"{sys.argv[2]} N={sys.argv[3]} {sys.argv[4]} Hz late={rt['late_fraction'] * 100:6.2f} % "
      f"p50={rt.get('lateness_ms_p50', 0):.2f} p99={rt.get('lateness_ms_p99', 0):.2f} ms "
      f"world={rt.get('world_start_seconds', float('nan')):.2f} spawn={rt['spawn_seconds']:.2f} "
      f"ready={rt['ready_seconds']:.2f} s")
PY
      fi
    done
    if [[ $mode == lockstep ]]; then
      if cmp -s "$work/old-$n-$r/trajectory.csv" "$work/new-$n-$r/trajectory.csv"; then
        echo "  trajectories identical"
      else
        echo "  TRAJECTORIES DIFFER"
      fi
    fi
  done
done
