#!/usr/bin/env bash
# The cost of one communication round (Sec. 3.3 estimators) at 100 robot processes: an
# estimator 10 × 10 swarm run in lockstep `swarmseg run` and in `swarmseg sim` with
# rounds_per_tick = K for K = 1, 10, 30 (docs/benchmarks.md). Usage: scripts/rounds-cost.sh
# [SWARMSEG_BINARY]; writes under a fresh temporary directory, prints each run's line.
set -euo pipefail
bin=${1:-target/release/swarmseg}
dir=$(mktemp -d /tmp/rounds-cost.XXXXXX)
for k in 1 10 30; do
  cat > "$dir/k$k.toml" <<TOML
name = "estimator-10x10-k$k"
seed = 1
steps = 300
dt = 0.01
comm_radius = 2.5

[groups]
sizes = [10, 10, 10, 10, 10, 10, 10, 10, 10, 10]

[initial]
distribution = "uniform"
min = [-3.0, -3.0]
max = [3.0, 3.0]

[controller]
kind = "estimator"
robot_radius = 0.1
rounds_per_tick = $k
group_size_bound = 10
TOML
  echo "K = $k"
  "$bin" run "$dir/k$k.toml" --out "$dir/run-$k" -q --no-viz > "$dir/run-$k.log"
  "$bin" sim "$dir/k$k.toml" --out "$dir/sim-$k" -q --no-viz > "$dir/sim-$k.log"
  head -n 1 "$dir/run-$k.log" "$dir/sim-$k.log"
  if cmp -s "$dir/run-$k/trajectory.csv" "$dir/sim-$k/trajectory.csv"; then
    echo "  run == sim (trajectory.csv identical)"
  else
    echo "  run and sim DIFFER" >&2
    exit 1
  fi
done
echo "run directories: $dir"
