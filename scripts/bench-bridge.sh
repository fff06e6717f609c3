#!/usr/bin/env bash
# End-to-end latency of the bridge (docs/bridge.md, docs/benchmarks.md): a Zenoh router, the
# ROS 2 robot emulator (5 robots, TwistStamped commands) and `swarmseg run --bridge` in real
# time at 30.3 Hz on examples/radial-robotarium-bridge.toml. Prints
#   world → cmd_vel put (bridge-<name>.json: latency_ms_*), and
#   world → emulator arrival (emulator report: stamped_latency_ms: header stamp = the world's
#   send time, so this is the whole path world → bridge → Zenoh → router → robot).
# Usage: scripts/bench-bridge.sh [TICKS]   (default 900 = 30 s; writes runs/bench-bridge-*/)
set -euo pipefail
cd "$(dirname "$0")/.."
ticks=${1:-900}
cargo build --release -q -p swarmseg -p swarmseg-bridge
PY=$(bash scripts/py-env.sh | tail -n1)
out=runs/bench-bridge-$(date +%s)
mkdir -p "$out"
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; }
trap cleanup EXIT
"$PY" tests/bridge/zenoh_router.py --listen tcp/127.0.0.1:0 > "$out/router.out" 2> "$out/router.err" &
pids+=($!)
for _ in $(seq 100); do grep -q READY "$out/router.out" 2>/dev/null && break; sleep 0.1; done
ep=$(awk '/READY/{print $2}' "$out/router.out")
sed -e "s|^connect = .*|connect = [\"$ep\"]|" -e 's|^command = "twist" |command = "twist_stamped" |' \
    examples/bridge-ros2.toml > "$out/bridge.toml"
target/release/swarmseg-hw-emulator --connect "$ep" --names robot_0,robot_3,robot_6,robot_9,robot_12 \
    --command twist_stamped --rate 30.3 --report "$out/emulator.json" > "$out/emulator.out" &
epid=$!
pids+=($epid)
for _ in $(seq 100); do grep -q READY "$out/emulator.out" 2>/dev/null && break; sleep 0.1; done
target/release/swarmseg run examples/radial-robotarium-bridge.toml --mode realtime --rate 30.3 \
    --steps "$ticks" --bridge "$out/bridge.toml" --out "$out/run" --no-viz -q
kill -TERM "$epid"; wait "$epid" || true
python3 - "$out" <<'PY'
import json, sys
d = sys.argv[1]
b = json.load(open(f"{d}/run/bridge-ros2.json")); e = json.load(open(f"{d}/emulator.json"))
s = json.load(open(f"{d}/run/summary.json"))
st = e.get("stamped_latency_ms", {})
print(f"ticks {s['ticks_run']}  segregated {s['segregated']}  cmd_vel published {b['cmd_vel_published']}  late actions {s['runtime']['late_fraction']*100:.2f} %")
print(f"world -> cmd_vel put      p50 {b['latency_ms_p50']:.3f} ms  p99 {b['latency_ms_p99']:.3f} ms  max {b['latency_ms_max']:.3f} ms")
print(f"world -> robot (stamped)  p50 {st.get('p50', float('nan')):.3f} ms  p99 {st.get('p99', float('nan')):.3f} ms  max {st.get('max', float('nan')):.3f} ms  (n = {st.get('count')})")
print(f"bridge -> robot (attach.) p50 {e['latency_ms']['p50']:.3f} ms  p99 {e['latency_ms']['p99']:.3f} ms")
PY
echo "run directory: $out"
