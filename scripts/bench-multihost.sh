#!/usr/bin/env bash
# Lockstep ticks/s of one swarm: every robot on this machine (plain `swarmseg run`), every
# robot behind one `swarmseg host` daemon, and the robots split over two daemons — each daemon
# in a network namespace of its own, reached over a veth pair (docs/multihost.md,
# docs/benchmarks.md). Needs root. Configurations are interleaved, REPS times each, so the
# machine's drift hits them alike.
#
#   scripts/bench-multihost.sh [ROBOTS=100] [TICKS=2000] [REPS=3]
#   scripts/bench-multihost.sh drop [ROBOTS=10] [RATE=50]
#       real time over two daemons, the world's link to h1 dropped (iptables DROP) from 2 s
#       to 4 s of a 10 s run: late actions and round trips per host, from summary.json
set -euo pipefail
cd "$(dirname "$0")/.."
DROP=0
if [ "${1:-}" = drop ]; then
  DROP=1
  shift
fi
N=${1:-100}
TICKS=${2:-2000}
REPS=${3:-3}
if [ $DROP = 1 ]; then
  N=${1:-10}
  RATE=${2:-50}
fi
cargo build --release -q -p swarmseg -p swarmseg-host
B=$PWD/target/release
TAG=bm$$
W=${TAG}w
WORK=$(mktemp -d)
PIDS=()
cleanup() {
  for p in "${PIDS[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
  for p in "${PIDS[@]}"; do wait "$p" 2>/dev/null || true; done
  for n in "$W" "${TAG}h1" "${TAG}h2"; do ip netns del "$n" 2>/dev/null || true; done
  rm -rf "$WORK"
}
trap cleanup EXIT
ip netns add "$W"
ip -n "$W" link set lo up
for k in 1 2; do
  H=${TAG}h$k
  ip netns add "$H"
  ip -n "$H" link set lo up
  ip -n "$W" link add v$k type veth peer name v$k netns "$H"
  ip -n "$W" addr add 10.77.$k.1/24 dev v$k
  ip -n "$H" addr add 10.77.$k.2/24 dev v$k
  ip -n "$W" link set v$k up
  ip -n "$H" link set v$k up
  ip netns exec "$H" "$B/swarmseg-host" daemon --name h$k --listen tcp/10.77.$k.2:7447 \
    --runtime-dir "$WORK/h$k" >/dev/null 2>"$WORK/h$k.err" &
  PIDS+=($!)
done
sleep 2
g=$((N / 3))
GROUPS_ARG="$((N - 2 * g)),$g,$g"
CONNECT=tcp/10.77.1.2:7447,tcp/10.77.2.2:7447
run() { # name, extra flags...
  local name=$1
  shift
  local out=$WORK/$name-$RANDOM
  ip netns exec "$W" env SWARMSEG_RUNTIME_DIR="$WORK/world" "$B/swarmseg" run -q --no-viz \
    --groups "$GROUPS_ARG" --steps "$TICKS" --record-every 100 --out "$out" "$@" >/dev/null
  python3 -c "import json,sys; s=json.load(open('$out/summary.json')); print(f\"{s['ticks_per_second']:.0f}\")"
}
if [ $DROP = 1 ]; then
  out=$WORK/drop
  TICKS=$(python3 -c "print(int(10 * $RATE))")
  ip netns exec "$W" env SWARMSEG_RUNTIME_DIR="$WORK/world" "$B/swarmseg" run -q --no-viz \
    --groups "$GROUPS_ARG" --steps "$TICKS" --out "$out" --mode realtime --rate "$RATE" \
    --hosts h1:$((N / 2)),h2:$((N - N / 2)) --zenoh-connect "$CONNECT" >/dev/null &
  RUN=$!
  sleep 2.5 # ~0.5 s of start-up, then 2 s of ticks
  ip netns exec "$W" iptables -A OUTPUT -o v1 -j DROP
  sleep 2
  ip netns exec "$W" iptables -D OUTPUT -o v1 -j DROP
  wait $RUN
  python3 - "$out/summary.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1])); rt = s["runtime"]
print(f"{s['ticks_run']} ticks at {rt['rate_hz']} Hz; late fraction {rt['late_fraction']:.3f}; "
      f"lateness p50 {rt['lateness_ms_p50']:.2f} ms, p99 {rt['lateness_ms_p99']:.1f} ms; "
      f"lost hosts {rt.get('lost_hosts', [])}")
for h in rt["hosts"]:
    n = len(h["robots"])
    print(f"  {h['name']}: {n} robots, late {h['late_actions']} "
          f"({h['late_actions'] / (n * s['ticks_run']):.3f}), round trip p50 "
          f"{h['round_trip_ms_p50']:.2f} ms p99 {h['round_trip_ms_p99']:.1f} ms")
PY
  exit 0
fi
printf "robots %s, %s lockstep ticks, %s reps; ticks/s\n" "$N" "$TICKS" "$REPS"
printf "%-28s %s\n" configuration "ticks/s per rep"
declare -A R
for rep in $(seq 1 "$REPS"); do
  R[local]+="$(run local) "
  R[one]+="$(run one --hosts h1:"$N" --zenoh-connect "$CONNECT") "
  R[two]+="$(run two --hosts h1:$((N / 2)),h2:$((N - N / 2)) --zenoh-connect "$CONNECT") "
done
printf "%-28s %s\n" "all on this machine" "${R[local]}"
printf "%-28s %s\n" "all behind one host daemon" "${R[one]}"
printf "%-28s %s\n" "split over two daemons" "${R[two]}"
python3 - "${R[local]}" "${R[one]}" "${R[two]}" <<'PY'
import statistics, sys
loc, one, two = ([float(x) for x in a.split()] for a in sys.argv[1:])
m = [statistics.median(v) for v in (loc, one, two)]
print(f"medians: {m[0]:.0f} / {m[1]:.0f} / {m[2]:.0f} ticks/s")
print(f"the gateway's cost per tick (one daemon − local): {1e6 / m[1] - 1e6 / m[0]:.0f} µs")
PY
