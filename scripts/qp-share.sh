#!/usr/bin/env bash
# The collision QP's share of an abstraction run (docs/benchmarks.md): `perf record` of
# `swarmseg sim` on batch fig-5-1's 12 × 5 (seed 2001) and 3D 20 × 7 (seed 4001) starts,
# 1,200 ticks, then the share of clarabel's symbols (clarabel::, amd::, qdldl) and of the
# controller's own code. Usage: scripts/qp-share.sh [SWARMSEG_BINARY]; needs perf.
set -euo pipefail
bin=${1:-target/release/swarmseg}
here=$(cd "$(dirname "$0")/.." && pwd)
dir=$(mktemp -d /tmp/qp-share.XXXXXX)
# the batch's starts: the base examples, groups changed, the box grown to keep the density,
# no pair closer than 3 R_b (bins/swarmseg/src/batch_abstraction.rs)
python3 - "$here" "$dir" <<'PY'
import sys, re
here, out = sys.argv[1], sys.argv[2]
def make(base, groups, per, n_base, dims, name):
    s = open(f"{here}/examples/{base}").read()
    half = (groups * per / n_base) ** (1 / dims)
    s = re.sub(r"^steps = .*$", "steps = 1200", s, flags=re.M)
    s = re.sub(r"^sizes = .*$", "sizes = [" + ", ".join([str(per)] * groups) + "]", s, flags=re.M)
    s = re.sub(r"^min = .*$", f"min = [{-half!r}, {-half!r}]", s, flags=re.M)
    s = re.sub(r"^max = .*$", f"max = [{half!r}, {half!r}]\nmin_separation = 0.06", s, flags=re.M)
    open(f"{out}/{name}.toml", "w").write(s)
make("abstraction-4x5.toml", 12, 5, 20, 2, "2d-12x5")
make("abstraction-3d-5x5.toml", 20, 7, 25, 3, "3d-20x7")
PY
for case in 2d-12x5:2001 3d-20x7:4001; do
  name=${case%:*}; seed=${case#*:}
  perf record -q -F 499 -o "$dir/$name.data" \
    "$bin" sim "$dir/$name.toml" --seed "$seed" --out "$dir/$name" -q --no-viz >/dev/null 2>&1
  perf report -i "$dir/$name.data" --no-children --sort sym --stdio 2>/dev/null | grep -v '^#' | awk -v n="$name" '
    /%/ { p=$1; sub("%","",p); if ($0 ~ /clarabel|amd::|qdldl/) q+=p; if ($0 ~ /clock_gettime/) v+=p; if ($0 ~ /AbstractionController/) c+=p }
    END { printf "%s: clarabel %.1f %%, clock_gettime %.1f %%, the controller %.1f %%\n", n, q, v, c }'
done
echo "files: $dir"
