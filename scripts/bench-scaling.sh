#!/usr/bin/env bash
# The engine's scaling curve, N = 100 … 100,000 in one process (docs/benchmarks.md, "Scaling
# in N"): radial Scenario 2 in groups of 10, density held (σ = 5·√(N/15) m), one thread.
#
#   scripts/bench-scaling.sh [N …]                  # default 100 300 1000 3000 10000 30000 100000
#   ROBOT_STEPS=20000000 scripts/bench-scaling.sh   # robot-steps timed per N (default 10 M)
#
# Builds the `scaling` example of swarmseg-world (release) and runs it.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
cargo build -q --release -p swarmseg-world --example scaling
bin="${CARGO_TARGET_DIR:-target}/release/examples/scaling"
echo "commit $(git rev-parse --short HEAD)$(git diff --quiet || echo +dirty), $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)"
"$bin" "$@"
