#!/usr/bin/env bash
# Side-by-side criterion benchmarks of two commits, in one run (docs/benchmarks.md):
#
#   scripts/bench-compare.sh OLD [NEW] [-- BENCH_FILTER]
#   scripts/bench-compare.sh HEAD~1            # HEAD~1 against the working tree
#   scripts/bench-compare.sh e140b28 HEAD -- radial_s2_step
#
# Each commit is checked out in its own git worktree under target/bench-compare/ (NEW = "." or
# omitted: this working tree, uncommitted changes included), built in one shared target dir
# (dependencies build once; the worktrees are removed at exit, the build is kept), and the bench binaries of `engine_step` are run alternately,
# OLD NEW OLD NEW … (ROUNDS, default 3), so that the machine's drift falls on both. Prints the
# median of the per-round criterion estimates per benchmark and the speed-up OLD/NEW.
# Environment: ROUNDS, BENCH (default engine_step), PKG (default swarmseg-world),
# MEASURE (criterion --measurement-time seconds, default 3).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
[ $# -ge 1 ] || { sed -n 2,14p "$0"; exit 2; }
OLD=$1; shift
NEW=.
if [ $# -ge 1 ] && [ "$1" != "--" ]; then NEW=$1; shift; fi
FILTER=
if [ $# -ge 1 ] && [ "$1" = "--" ]; then shift; FILTER=${1:-}; fi
ROUNDS=${ROUNDS:-3}
BENCH=${BENCH:-engine_step}
PKG=${PKG:-swarmseg-world}
MEASURE=${MEASURE:-3}
WORK="$ROOT/target/bench-compare"
export CARGO_TARGET_DIR="$WORK/target"
mkdir -p "$WORK"

CREATED=()
cleanup() { for d in "${CREATED[@]}"; do git worktree remove --force "$d" >/dev/null 2>&1 || true; done; }
trap cleanup EXIT
checkout() { # rev -> directory holding that commit (a worktree removed again at exit)
  if [ "$1" = "." ]; then echo "$ROOT"; return; fi
  local sha dir
  sha=$(git rev-parse --verify "$1^{commit}") || { echo "no commit $1" >&2; exit 2; }
  dir="$WORK/wt-${sha:0:12}"
  if [ ! -d "$dir" ]; then
    git worktree add -q --detach "$dir" "$sha" >&2
  fi
  echo "$dir"
}
remember() { [ "$1" = "$ROOT" ] || CREATED+=("$1"); }
build() { # dir -> path of the bench executable
  # Both sides' units have the same hash, so cargo keeps one fingerprint for them, whose
  # dep-info names the sources relative to the package: a side whose files are older than the
  # other side's last build looks fresh, and cargo hands back the other side's executable
  # (session 12: 97aa176 against HEAD ran one binary twice). Touching this side's sources
  # first makes cargo rebuild the workspace's crates for it (not the dependencies).
  (cd "$1" && git ls-files -z -- '*.rs' '*.toml' | xargs -0 touch)
  (cd "$1" && cargo bench -q -p "$PKG" --bench "$BENCH" --no-run --message-format=json 2>/dev/null) |
    python3 -c '
import json, sys
for line in sys.stdin:
    try: m = json.loads(line)
    except ValueError: continue
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["name"] == sys.argv[1]:
        print(m["executable"])' "$BENCH" | tail -n1
}
OLD_DIR=$(checkout "$OLD"); NEW_DIR=$(checkout "$NEW")
remember "$OLD_DIR"; remember "$NEW_DIR"
echo "building $OLD ($OLD_DIR) and $NEW ($NEW_DIR) in $CARGO_TARGET_DIR" >&2
# the two builds share one target dir and their bench executables one file name (cargo's hash
# does not depend on the worktree's path): copy each out before the next build overwrites it
OLD_BIN=$(build "$OLD_DIR")
[ -x "$OLD_BIN" ] || { echo "build of $OLD failed" >&2; exit 1; }
cp "$OLD_BIN" "$WORK/bench-old"; OLD_BIN="$WORK/bench-old"
NEW_BIN=$(build "$NEW_DIR")
[ -x "$NEW_BIN" ] || { echo "build of $NEW failed" >&2; exit 1; }
cp "$NEW_BIN" "$WORK/bench-new"; NEW_BIN="$WORK/bench-new"
cmp -s "$OLD_BIN" "$NEW_BIN" && echo "note: OLD and NEW built to identical executables" >&2
LOG="$WORK/log-$(date +%s)"
mkdir -p "$LOG"
for r in $(seq 1 "$ROUNDS"); do
  for side in old new; do
    bin=$OLD_BIN; dir=$OLD_DIR
    [ $side = new ] && { bin=$NEW_BIN; dir=$NEW_DIR; }
    echo "round $r/$ROUNDS: $side" >&2
    (cd "$dir/crates/${PKG#swarmseg-}" 2>/dev/null || cd "$dir"
     "$bin" --bench --noplot --warm-up-time 1 --measurement-time "$MEASURE" ${FILTER:+"$FILTER"}) \
      > "$LOG/$side-$r.txt" 2>&1
  done
done
python3 - "$LOG" "$ROUNDS" "$OLD" "$NEW" <<'PY'
import re, statistics, sys
log, rounds, old, new = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
unit = {"ns": 1e-9, "µs": 1e-6, "us": 1e-6, "ms": 1e-3, "s": 1.0}
def parse(path):
    out, name = {}, None
    for line in open(path):
        m = re.match(r"^(\S.*?)\s+time:\s+\[(.*)\]", line)
        if m:
            name, body = m.group(1).strip(), m.group(2)
        else:
            m = re.match(r"^\s+time:\s+\[(.*)\]", line)
            if not m:
                if line.strip() and not line.startswith(" ") and not line.startswith("Benchmarking") \
                        and not line.startswith("Found"):
                    name = line.strip()
                continue
            body = m.group(1)
        v = body.split()
        if len(v) == 6 and v[3] in unit and name not in out:  # not a "change:" line (%)
            out[name] = float(v[2]) * unit[v[3]]  # the middle estimate
    return out
res = {s: [parse(f"{log}/{s}-{r}.txt") for r in range(1, rounds + 1)] for s in ("old", "new")}
names = [n for n in res["old"][0] if n in res["new"][0]]
print(f"{'benchmark':<28} {'old ' + old:>18} {'new ' + new:>18} {'speed-up':>9}")
for n in names:
    o = statistics.median(r[n] for r in res["old"] if n in r)
    w = statistics.median(r[n] for r in res["new"] if n in r)
    print(f"{n:<28} {o * 1e6:>15.2f} µs {w * 1e6:>15.2f} µs {o / w:>8.2f}×")
print(f"(median of {rounds} alternating rounds; raw criterion output in {log})")
PY
