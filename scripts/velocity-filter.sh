#!/usr/bin/env bash
# The differentiator's low-pass under pose noise (docs/bridge.md, "Velocities"): the scenario
# of tests/bridge.rs's velocity test (15 robots, radial Scenario 2, robots 2 5 8 11 14 bridged),
# a router, `swarmseg-hw-emulator --zero-twist --pose-noise NOISE`, and a real-time run with
# `velocity_source = SOURCE`, `velocity_filter_ms = TAU`. Prints the first segregated tick.
#
#   scripts/velocity-filter.sh SOURCE TAU ZERO_TWIST(0|1) NOISE [BIN_DIR=target/release]
#   e.g. scripts/velocity-filter.sh differentiate 30 1 0.002
set -euo pipefail
SRC="$1"; TAU="$2"; ZERO="$3"; NOISE="$4"
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BIN="${5:-$ROOT/target/release}"
PY="$(bash "$ROOT/scripts/py-env.sh" | tail -n1)"
TMP="$(mktemp -d)"
PIDS=()
cleanup() { for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null || true; wait "$p" 2>/dev/null || true; done; rm -rf "$TMP"; }
trap cleanup EXIT
cat >"$TMP/scenario.toml" <<'TOML'
name = "bridge-test"
seed = 11
steps = 600
dt = 0.033
comm_radius = 0.48
[groups]
sizes = [3, 3, 3, 3, 3]
[initial]
distribution = "explicit"
positions = [[0.2248850987577906, -0.6319198389818976], [-0.7817283275415777, 0.6205009133883164], [1.0322722212555064, -0.2967217963241878], [-0.8844724963653305, -0.1364225174219298], [0.5643670649782151, 0.5555950466424051], [-0.6723549696401385, -0.5488210744722681], [0.03764953119051073, 0.07353114336035471], [-0.5925272550364272, 0.05648575735971495], [-0.9591516573518855, 0.28435846508210405], [0.6470586242047678, -0.4531740973582787], [0.02770300896329947, 0.6429220458936871], [-0.10287488741148798, -0.6688340342523983], [-0.3353893251769948, -0.24372991694357382], [1.0191976683834463, 0.7261829822834414], [-0.334154973863938, 0.7103569796331342]]
[physics]
body = "unicycle"
[controller]
kind = "radial"
scenario = 2
d = 0.19
gamma = 4.0
kp = 0.001
kd = 0.005
komega = 0.03
kbeta = 0.1
reference_point = [0.0, 0.0]
[record]
every = 1
[bridge]
robots = [2, 5, 8, 11, 14]
TOML
"$PY" "$ROOT/tests/bridge/zenoh_router.py" --listen tcp/127.0.0.1:0 >"$TMP/router.out" 2>/dev/null &
PIDS+=($!)
for _ in $(seq 100); do grep -q READY "$TMP/router.out" && break; sleep 0.2; done
EP="$(awk '/READY/{print $2}' "$TMP/router.out")"
# the robots stand 5 cm off the scenario's start, as in the test
POSES="1.0310054405100224,-0.29848967265443604,-0.6;-0.6358918297235236,-0.6286958238024709,1.5;-0.8743137365351781,0.2764844872468466,3.6;-0.10461052665344595,-0.6712997571225164,5.7;-0.29685274489207053,0.6304298123644039,7.8"
EXTRA=()
[ "$ZERO" = 1 ] && EXTRA=(--zero-twist)
"$BIN/swarmseg-hw-emulator" --connect "$EP" --names gb_2,gb_5,gb_8,gb_11,gb_14 --poses="$POSES" \
    --rate 30.3 --pose-noise "$NOISE" --seed 3 "${EXTRA[@]}" >"$TMP/emulator.out" 2>&1 &
PIDS+=($!)
for _ in $(seq 100); do grep -q READY "$TMP/emulator.out" && break; sleep 0.2; done
printf '[zenoh]\nconnect = ["%s"]\n[defaults]\nname_template = "gb_{id}"\nvelocity_source = "%s"\nvelocity_filter_ms = %s\n[safety]\narena_min = [-1.6, -1.0]\narena_max = [1.6, 1.0]\n' \
    "$EP" "$SRC" "$TAU" >"$TMP/bridge.toml"
SWARMSEG_RUNTIME_DIR="$TMP/runtime" timeout 120 "$BIN/swarmseg" run "$TMP/scenario.toml" \
    --mode realtime --rate 30.3 --bridge "$TMP/bridge.toml" --no-viz -q \
    --run-id "vfilter-$$" --out "$TMP/run" >/dev/null
python3 -c "import json,sys; s=json.load(open(sys.argv[1])); print('velocity_source', sys.argv[2], 'tau', sys.argv[3], 'ms, zero twist', sys.argv[4], 'noise', sys.argv[5], 'm: first segregated', s['first_segregated_tick'])" \
    "$TMP/run/summary.json" "$SRC" "$TAU" "$ZERO" "$NOISE"
