#!/usr/bin/env bash
# Soak under load (issue 14). Not run in CI; its figures go into docs/reliability.md.
#
# Phase A (soak): N robot processes in real time (--mode realtime --rate RATE) for MINUTES, with
#   10 % Gilbert–Elliott loss, a robot crash every minute and a freeze every 30 s. Every
#   SAMPLE_S seconds it samples VmRSS and the open descriptors of the launcher, the world and
#   ROBOT_SAMPLE robots (never faulted ones) into samples.csv, then fits a least-squares slope
#   per process and checks: no zombie, no live process and no shared-memory file of the run
#   left, summary.json complete, failed robots == the crashed ones.
# Phase B (disk full): a run whose --out is on a small tmpfs with --record-every 1; checks a
#   clear "No space left" error, non-zero exit, no panic, no hang, no process or shared memory
#   of the run left, and lists what the run directory holds.
#
# Usage: scripts/soak.sh [-n N] [-m MINUTES] [-r RATE] [-p A|B|AB]
# Env (same meaning, flags win): SOAK_N (300), SOAK_MINUTES (10), SOAK_RATE (50), SOAK_PHASES (AB),
#   SOAK_GROUP_SIZE (10), SOAK_SAMPLE_S (10), SOAK_ROBOT_SAMPLE (5), SOAK_FREEZE_S (2),
#   SOAK_SEED (1), SOAK_BIN (target/release), SOAK_OUT (/tmp/soak-<time>),
#   SOAK_FULL_SIZE (2m), SOAK_FULL_STEPS (200000), SOAK_FULL_TIMEOUT (300 s),
#   SOAK_STALL_S (60: a world with no CPU time for this long counts as hung; evidence in hang.txt).
# Exit code: 0 if every check passed, 1 otherwise.
set -uo pipefail

repo=$(cd "$(dirname "$0")/.." && pwd)
N=${SOAK_N:-300}
MINUTES=${SOAK_MINUTES:-10}
RATE=${SOAK_RATE:-50}
PHASES=${SOAK_PHASES:-AB}
while getopts "n:m:r:p:h" opt; do
    case $opt in
        n) N=$OPTARG ;;
        m) MINUTES=$OPTARG ;;
        r) RATE=$OPTARG ;;
        p) PHASES=$OPTARG ;;
        *) sed -n '2,20p' "$0"; exit 2 ;;
    esac
done
GROUP_SIZE=${SOAK_GROUP_SIZE:-10}
SAMPLE_S=${SOAK_SAMPLE_S:-10}
ROBOT_SAMPLE=${SOAK_ROBOT_SAMPLE:-5}
FREEZE_S=${SOAK_FREEZE_S:-2}
SEED=${SOAK_SEED:-1}
BIN=${SOAK_BIN:-$repo/target/release}
OUT=${SOAK_OUT:-/tmp/soak-$(date +%Y%m%d-%H%M%S)}
FULL_SIZE=${SOAK_FULL_SIZE:-2m}
FULL_STEPS=${SOAK_FULL_STEPS:-200000}
FULL_TIMEOUT=${SOAK_FULL_TIMEOUT:-300}
STALL_S=${SOAK_STALL_S:-60}

# Gilbert–Elliott: stationary P(bad) = p_gb / (p_gb + p_bg) = 0.02 / 0.20 = 0.1;
# stationary loss = 0.9 · 0.02 + 0.1 · 0.82 = 0.018 + 0.082 = 0.100; mean burst 1/p_bg = 5.6 ticks.
GE_P_GB=0.02 GE_P_BG=0.18 GE_LOSS_GOOD=0.02 GE_LOSS_BAD=0.82

for b in swarmseg swarmseg-world swarmseg-robot; do
    [[ -x $BIN/$b ]] || { echo "soak: missing $BIN/$b (build it first: cargo build --release -p swarmseg)" >&2; exit 2; }
done
mkdir -p "$OUT" || exit 2
# A private copy of the binaries: a rebuild in the repo during the soak cannot swap them under us.
mkdir -p "$OUT/bin" && cp "$BIN"/swarmseg "$BIN"/swarmseg-world "$BIN"/swarmseg-robot "$OUT/bin/" || exit 2
SS=$OUT/bin/swarmseg
export SWARMSEG_RUNTIME_DIR=$OUT/runtime
mkdir -p "$SWARMSEG_RUNTIME_DIR"

fails=()
fail() { fails+=("$1"); echo "CHECK FAILED: $1" >&2; }
report=()
say() { report+=("$1"); echo "$1"; }

launcher=""
full_mnt=""
cleanup() {
    if [[ -n $launcher ]] && kill -0 "$launcher" 2>/dev/null; then kill -INT "$launcher" 2>/dev/null; sleep 5; kill -KILL "$launcher" 2>/dev/null; fi
    if [[ -n $full_mnt ]] && mountpoint -q "$full_mnt"; then umount "$full_mnt" || umount -l "$full_mnt"; rmdir "$full_mnt" 2>/dev/null; fi
    "$SS" clean >/dev/null 2>&1 || true
}
trap cleanup EXIT
trap 'echo "soak: interrupted" >&2; exit 130' INT TERM

# Processes of run $1: every process whose command line names it (world, robots), one pid a line.
run_pids() { pgrep -f -- "--run $1( |\$)" || true; }
# Zombies of the run: state Z, pid or parent pid among the run's pids seen (file $1, one a line).
zombies() {
    ps -eo pid=,ppid=,stat=,comm= | awk -v f="$1" 'BEGIN {while ((getline p < f) > 0) seen[p] = 1}
        $3 ~ /^Z/ && (($1 in seen) || ($2 in seen))'
}
shm_left() { ls -R /dev/shm 2>/dev/null | grep -- "ss_$1_" || true; }
sample() { # sample <csv> <t> <pid> <role>
    local rss fds
    # VmRSS, and its parts: RssAnon (heap), RssShmem (touched shared memory, e.g. iceoryx2 segments)
    rss=$(awk '/^VmRSS:/ {r=$2} /^RssAnon:/ {a=$2} /^RssShmem:/ {s=$2} END {if (r != "") print r "," a "," s}' "/proc/$3/status" 2>/dev/null) || return 0
    [[ -n $rss ]] || return 0
    fds=$(ls "/proc/$3/fd" 2>/dev/null | wc -l)
    echo "$2,$3,$4,${rss%%,*},$fds,${rss#*,}" >>"$1"
}

# ---------------------------------------------------------------------------------------------
phase_a() {
    local dir=$OUT/phase-a id=soak$(date +%s) ticks=$((MINUTES * 60 * RATE))
    local groups=$(( (N + GROUP_SIZE - 1) / GROUP_SIZE ))
    mkdir -p "$dir"
    # scenario + faults + the robots to sample (never crashed or frozen)
    python3 - "$dir" "$N" "$GROUP_SIZE" "$ticks" "$RATE" "$MINUTES" "$FREEZE_S" "$SEED" "$ROBOT_SAMPLE" \
        "$GE_P_GB" "$GE_P_BG" "$GE_LOSS_GOOD" "$GE_LOSS_BAD" <<'PY' || { fail "phase A: scenario generation"; return; }
import math, random, sys
d, n, gs, ticks, rate, minutes, freeze_s, seed, k = sys.argv[1:10]
pgb, pbg, lg, lb = sys.argv[10:14]
n, gs, ticks, rate, minutes, seed, k = map(int, (n, gs, ticks, rate, minutes, seed, k))
freeze_ticks = int(float(freeze_s) * rate)
sizes = [gs] * (n // gs) + ([n % gs] if n % gs else [])
# crash at 50 s, 110 s, ... (one a minute); freeze at 15 s, 45 s, ... (one every 30 s)
crash_ticks = [(60 * m - 10) * rate for m in range(1, minutes + 1)]
freeze_ticks_at = [(30 * j + 15) * rate for j in range(2 * minutes)]
crash_ticks = [t for t in crash_ticks if t < ticks]
freeze_ticks_at = [t for t in freeze_ticks_at if t + freeze_ticks < ticks]
rng = random.Random(seed)
pick = rng.sample(range(n), min(n, len(crash_ticks) + len(freeze_ticks_at) + k))
crash = pick[:len(crash_ticks)]
freeze = pick[len(crash_ticks):len(crash_ticks) + len(freeze_ticks_at)]
sampled = sorted(pick[len(crash_ticks) + len(freeze_ticks_at):])
std = 5.0 * math.sqrt(n / 15)  # radial-s2's density (15 robots, std 5) kept at n robots
lines = f'''# generated by scripts/soak.sh: radial Scenario 2 (examples/radial-s2.toml) with {n} robots
name = "soak-radial-s2"
seed = {seed}
steps = {ticks}
dt = 0.02
comm_radius = 5.0

[groups]
sizes = {sizes}

[initial]
distribution = "normal"
mean = [0.0, 0.0]
std = {std:.3f}

[controller]
kind = "radial"
scenario = 2
d = 2.4
gamma = 5.0
kp = 0.01
kd = 0.01
komega = 0.1
kbeta = 10.0
reference_point = [0.0, 0.0]

[record]
every = {rate}

[faults.loss]
model = "gilbert_elliott"
p_good_bad = {pgb}
p_bad_good = {pbg}
loss_good = {lg}
loss_bad = {lb}
'''
for t, r in zip(crash_ticks, crash):
    lines += f'\n[[faults.robot]]\ntick = {t}\nrobot = {r}\nkind = "crash"\n'
for t, r in zip(freeze_ticks_at, freeze):
    lines += f'\n[[faults.robot]]\ntick = {t}\nrobot = {r}\nkind = "freeze"\nticks = {freeze_ticks}\n'
open(f"{d}/scenario.toml", "w").write(lines)
open(f"{d}/crashed.txt", "w").write(" ".join(map(str, crash)) + "\n")
open(f"{d}/frozen.txt", "w").write(" ".join(map(str, freeze)) + "\n")
open(f"{d}/sampled.txt", "w").write(" ".join(map(str, sampled)) + "\n")
PY
    local crashed frozen sampled
    crashed=$(cat "$dir/crashed.txt"); frozen=$(cat "$dir/frozen.txt"); sampled=$(cat "$dir/sampled.txt")
    local csv=$dir/samples.csv
    echo "t_s,pid,role,rss_kb,fds,rss_anon_kb,rss_shmem_kb" >"$csv"
    echo "== phase A: $N robots ($groups groups), $MINUTES min = $ticks ticks at $RATE Hz, run id $id"
    echo "   crashes (robot@tick): $(grep -c 'kind = "crash"' "$dir/scenario.toml"), freezes: $(grep -c 'kind = "freeze"' "$dir/scenario.toml") of ${FREEZE_S}s; sampled robots: $sampled"
    local cmd=("$SS" run -q --no-viz --mode realtime --rate "$RATE" --run-id "$id" --out "$dir/run" "$dir/scenario.toml")
    echo "   SWARMSEG_RUNTIME_DIR=$SWARMSEG_RUNTIME_DIR ${cmd[*]}"
    local t0=$SECONDS
    "${cmd[@]}" >"$dir/stdout.txt" 2>"$dir/stderr.txt" &
    launcher=$!
    local reg=$SWARMSEG_RUNTIME_DIR/$id.json world="" i
    for ((i = 0; i < 600; i++)); do
        [[ -f $reg ]] && world=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1])).get('world_pid') or '')" "$reg" 2>/dev/null)
        [[ -n $world ]] && break
        kill -0 "$launcher" 2>/dev/null || break
        sleep 0.1
    done
    [[ -n $world ]] || fail "phase A: no world_pid in $reg"
    # wait until every robot process is up (spawning hundreds takes a while), then pick the sample
    local want=$N n_up=0
    for ((i = 0; i < 1200; i++)); do
        n_up=$(pgrep -fc -- "--run $id --robot " || true)
        ((n_up >= want)) && break
        kill -0 "$launcher" 2>/dev/null || break
        sleep 0.25
    done
    local spawn_s=$((SECONDS - t0)) pidf=$dir/pids.txt
    { echo "$launcher"; [[ -n $world ]] && echo "$world"; pgrep -f -- "--run $id --robot " ; } >"$pidf"
    echo "   $n_up robot processes up after ${spawn_s}s; world pid $world, launcher pid $launcher"
    declare -A rpid=()
    local r p
    for r in $sampled; do
        p=$(pgrep -f -- "--run $id --robot $r( |\$)" | head -1)
        [[ -n $p ]] && rpid[$r]=$p || fail "phase A: robot $r process not found"
    done
    local deadline=$((t0 + MINUTES * 60 * 3 + 600)) hung=0 ts still=0 last_cpu=""
    while kill -0 "$launcher" 2>/dev/null; do
        ts=$((SECONDS - t0))
        sample "$csv" "$ts" "$launcher" launcher
        [[ -n $world ]] && sample "$csv" "$ts" "$world" world
        for r in "${!rpid[@]}"; do sample "$csv" "$ts" "${rpid[$r]}" "robot$r"; done
        echo "$ts,$(pgrep -fc -- "--run $id --robot " || true)" >>"$dir/alive.csv"
        # stall: the world used no CPU for STALL_S seconds (a realtime world wakes every tick)
        if [[ -n $world && -r /proc/$world/stat ]]; then
            local cpu; cpu=$(awk '{print $14 + $15}' "/proc/$world/stat" 2>/dev/null)
            if [[ $cpu == "${last_cpu:-}" ]]; then
                ((still += SAMPLE_S))
            else
                still=0; last_cpu=$cpu
            fi
            if ((still >= STALL_S)); then
                hung=1
                fail "phase A: world $world used no CPU for ${still}s at t=${ts}s (last metrics tick $(tail -n 1 "$dir/run/metrics.csv" 2>/dev/null | cut -d, -f1), buffered): hung"
                { echo "== world $world stalled at t=${ts}s"; echo "syscall: $(cat /proc/$world/syscall)"; cat "/proc/$world/stack" 2>/dev/null
                  command -v gdb >/dev/null && timeout 60 gdb -p "$world" -batch -ex 'thread apply all bt 12' 2>&1 | grep -E '^#|^Thread' | cut -c1-200; } >"$dir/hang.txt" 2>&1
                say "   HANG: world $world idle ${still}s at t=${ts}s; evidence in $dir/hang.txt: $(cat /proc/$world/syscall 2>/dev/null | cut -d' ' -f1-4) (syscall nr, fd, buf, len)"
                kill -INT "$launcher"; sleep 20
                if kill -0 "$world" 2>/dev/null; then
                    say "   HANG: SIGINT to the launcher did not stop the world within 20 s; SIGKILL to the world $world"
                    kill -KILL "$world"
                fi
                for ((i = 0; i < 120; i++)); do kill -0 "$launcher" 2>/dev/null || break; sleep 0.5; done
                kill -0 "$launcher" 2>/dev/null && kill -KILL "$launcher"
                break
            fi
        fi
        if ((SECONDS > deadline)); then
            hung=1; fail "phase A: run still going after $((SECONDS - t0))s: SIGINT to the launcher"
            kill -INT "$launcher"; sleep 30; kill -0 "$launcher" 2>/dev/null && kill -KILL "$launcher"
            break
        fi
        # sleep SAMPLE_S, but wake early when the run ends
        for ((i = 0; i < SAMPLE_S * 4; i++)); do kill -0 "$launcher" 2>/dev/null || break; sleep 0.25; done
    done
    wait "$launcher"; local rc=$?
    launcher=""
    local wall=$((SECONDS - t0))
    sleep 1
    local left zomb shm
    left=$(run_pids "$id"); zomb=$(zombies "$pidf"); shm=$(shm_left "$id")
    [[ $rc -eq 0 ]] || fail "phase A: launcher exit code $rc"
    [[ -z $left ]] || { fail "phase A: processes of the run left: $(echo $left)"; ps -o pid,stat,args -p "$(echo $left | tr ' ' ,)" >&2; }
    [[ -z $zomb ]] || fail "phase A: zombies: $zomb"
    [[ -z $shm ]] || fail "phase A: shared-memory files left: $(echo "$shm" | wc -l) ($(echo "$shm" | head -3 | tr '\n' ' '))"
    [[ ! -e $reg ]] || fail "phase A: registry entry $reg left"
    grep -q panicked "$dir/stderr.txt" && fail "phase A: 'panicked' in stderr"
    local summ
    summ=$(python3 - "$dir/run/summary.json" "$crashed" <<'PY'
import json, sys
try:
    s = json.load(open(sys.argv[1]))
except Exception as e:
    print(f"FAIL summary.json unreadable: {e}"); sys.exit()
rt = s.get("runtime", {})
missing = [k for k in ("ticks_run", "failed_robots") if k not in s] + [k for k in ("late_fraction",) if k not in rt and k not in s]
if missing:
    print(f"FAIL summary.json lacks {missing}")
failed = sorted(f["robot"] for f in s.get("failed_robots", []))
crashed = sorted(int(x) for x in sys.argv[2].split())
if failed != crashed:
    print(f"FAIL failed_robots {failed} != crashed {crashed}")
if s.get("ticks_run") != s.get("steps"):
    print(f"FAIL ticks_run {s.get('ticks_run')} != steps {s.get('steps')}")
if s.get("interrupted"):
    print("FAIL run marked interrupted")
lf = rt.get("late_fraction", s.get("late_fraction"))
print(f"INFO ticks_run={s.get('ticks_run')}/{s.get('steps')} wall_seconds={s.get('wall_seconds', 0):.0f} "
      f"ticks_per_second={s.get('ticks_per_second', 0):.2f} late_fraction={lf} late_actions={rt.get('late_actions')} "
      f"lateness_ms_p50={rt.get('lateness_ms_p50')} p99={rt.get('lateness_ms_p99')} interrupted={s.get('interrupted')}")
print(f"INFO failed_robots={[(f['robot'], f['tick']) for f in s.get('failed_robots', [])]}")
codes = rt.get("robot_exit_codes")
if isinstance(codes, dict):
    from collections import Counter
    codes = dict(Counter(map(str, codes.values())))
elif isinstance(codes, list):
    from collections import Counter
    codes = dict(Counter(map(str, codes)))
print(f"INFO robot_exit_codes={codes} robots_killed_by_launcher={rt.get('robots_killed_by_launcher')} "
      f"spawn_seconds={rt.get('spawn_seconds')} messages={s.get('messages')}")
PY
)
    while IFS= read -r line; do
        case $line in FAIL*) fail "phase A: ${line#FAIL }" ;; INFO*) say "   ${line#INFO }" ;; esac
    done <<<"$summ"
    say "   phase A: launcher exit $rc, wall ${wall}s (spawn ${spawn_s}s), hung=$hung, processes left: $(echo $left | wc -w), zombies: $(echo -n "$zomb" | grep -c . ), shm files left: $(echo -n "$shm" | grep -c .), registry entry left: $([[ -e $reg ]] && echo yes || echo no)"
    # slopes: least squares over the whole run and over its second half (after warm-up)
    local slopes
    slopes=$(python3 - "$csv" <<'PY'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
by, parts = {}, {}
for r in rows:
    by.setdefault((r["role"], r["pid"]), []).append((float(r["t_s"]) / 60, int(r["rss_kb"]), int(r["fds"])))
    parts.setdefault((r["role"], r["pid"]), []).append((float(r["t_s"]) / 60, int(r["rss_anon_kb"] or 0), int(r["rss_shmem_kb"] or 0)))
def slope(pts):
    n = len(pts)
    if n < 2: return float("nan")
    mx = sum(x for x, _ in pts) / n; my = sum(y for _, y in pts) / n
    sxx = sum((x - mx) ** 2 for x, _ in pts)
    return sum((x - mx) * (y - my) for x, y in pts) / sxx if sxx else float("nan")
print(f"{'role':<11}{'pid':>8}{'n':>5}{'rss start→end KB':>22}{'KB/min':>9}{'KB/min 2nd half':>16}{'fds start→end':>15}{'fds/min':>9}{'peak rss':>10}")
order = {"world": 0, "launcher": 1}
for (role, pid), pts in sorted(by.items(), key=lambda kv: (order.get(kv[0][0], 2), kv[0][0])):
    half = [p for p in pts if p[0] >= pts[-1][0] / 2]
    rs = slope([(t, r) for t, r, _ in pts]); rh = slope([(t, r) for t, r, _ in half])
    fs = slope([(t, f) for t, _, f in pts])
    print(f"{role:<11}{pid:>8}{len(pts):>5}{pts[0][1]:>11}→{pts[-1][1]:<10}{rs:>9.1f}{rh:>16.1f}{pts[0][2]:>7}→{pts[-1][2]:<7}{fs:>9.2f}{max(r for _, r, _ in pts):>10}")
print("RSS parts (RssAnon = heap, RssShmem = touched shared memory):")
for (role, pid), pts in sorted(parts.items(), key=lambda kv: (order.get(kv[0][0], 2), kv[0][0])):
    a = slope([(t, x) for t, x, _ in pts]); sh = slope([(t, y) for t, _, y in pts])
    print(f"  {role:<11} anon {pts[0][1]}→{pts[-1][1]} KB ({a:.1f} KB/min), shmem {pts[0][2]}→{pts[-1][2]} KB ({sh:.1f} KB/min)")
PY
)
    while IFS= read -r line; do say "   $line"; done <<<"$slopes"
    say "   samples: $csv"
}

# ---------------------------------------------------------------------------------------------
phase_b() {
    local dir=$OUT/phase-b id=full$(date +%s)
    mkdir -p "$dir"
    full_mnt=/tmp/soak-full-$$
    mkdir -p "$full_mnt"
    if ! mount -t tmpfs -o size="$FULL_SIZE" tmpfs "$full_mnt"; then fail "phase B: cannot mount tmpfs"; full_mnt=""; return; fi
    local cmd=("$SS" run -q --no-viz --record-every 1 --steps "$FULL_STEPS" --run-id "$id" --out "$full_mnt/run")
    echo "== phase B: disk full: tmpfs size=$FULL_SIZE at $full_mnt, run id $id"
    echo "   SWARMSEG_RUNTIME_DIR=$SWARMSEG_RUNTIME_DIR timeout -s INT $FULL_TIMEOUT ${cmd[*]}"
    local t0=$SECONDS
    local pidf=$dir/pids.txt
    timeout -s INT -k 30 "$FULL_TIMEOUT" "${cmd[@]}" >"$dir/stdout.txt" 2>"$dir/stderr.txt" &
    local tpid=$!
    echo "$tpid" >"$pidf"
    while kill -0 "$tpid" 2>/dev/null; do pgrep -P "$tpid" >>"$pidf"; run_pids "$id" >>"$pidf"; sleep 0.05; done
    wait "$tpid"
    local rc=$? wall=$((SECONDS - t0))
    sleep 1
    ((rc == 124 || rc == 137)) && fail "phase B: hung, killed by timeout after ${wall}s (exit $rc)"
    [[ $rc -ne 0 ]] || fail "phase B: exit code 0 on a full disk"
    local line
    line=$(grep -i -m1 'no space left' "$dir/stderr.txt")
    [[ -n $line ]] || fail "phase B: no 'No space left' on stderr"
    grep -q panicked "$dir/stderr.txt" && fail "phase B: 'panicked' in stderr"
    local left zomb shm
    left=$(run_pids "$id"); zomb=$(zombies "$pidf"); shm=$(shm_left "$id")
    [[ -z $left ]] || fail "phase B: processes of the run left: $(echo $left)"
    [[ -z $zomb ]] || fail "phase B: zombies: $zomb"
    [[ -z $shm ]] || fail "phase B: shared-memory files left: $(echo "$shm" | wc -l)"
    [[ ! -e $SWARMSEG_RUNTIME_DIR/$id.json ]] || fail "phase B: registry entry left"
    say "   phase B: exit code $rc after ${wall}s; stderr ($(wc -l <"$dir/stderr.txt") lines, $dir/stderr.txt):"
    while IFS= read -r l; do say "     | $l"; done < <(head -c 3000 "$dir/stderr.txt")
    say "   first 'no space left' line: ${line:-<none>}"
    say "   processes left: $(echo $left | wc -w), zombies: $(echo -n "$zomb" | grep -c .), shm files left: $(echo -n "$shm" | grep -c .)"
    say "   run directory ($(df -h --output=used,size "$full_mnt" | tail -1 | xargs) used of tmpfs):"
    while IFS= read -r l; do say "     $l"; done < <(ls -la "$full_mnt/run" 2>&1)
    if [[ -f $full_mnt/run/trajectory.csv ]]; then
        say "   trajectory.csv: $(wc -l <"$full_mnt/run/trajectory.csv") lines, last tick $(tail -n 2 "$full_mnt/run/trajectory.csv" | head -1 | cut -d, -f1), last line $(tail -c 120 "$full_mnt/run/trajectory.csv" | tail -n 1 | head -c 80 | sed 's/^/"/; s/$/"/')"
    fi
    if [[ -f $full_mnt/run/summary.json ]]; then
        cp "$full_mnt/run/summary.json" "$dir/"
        say "   summary.json: $(python3 -c "import json,sys; s=json.load(open(sys.argv[1])); print({k: s.get(k) for k in ('interrupted','ticks_run','steps')})" "$full_mnt/run/summary.json" 2>&1)"
        python3 -c "import json,sys; sys.exit(0 if json.load(open(sys.argv[1])).get('interrupted') else 1)" "$full_mnt/run/summary.json" \
            || fail "phase B: summary.json present but not marked interrupted"
    else
        say "   summary.json: absent"
    fi
    ls -la "$full_mnt/run" >"$dir/run-dir.txt" 2>&1
    umount "$full_mnt" && rmdir "$full_mnt" && full_mnt=""
}

echo "soak: output $OUT, runtime dir $SWARMSEG_RUNTIME_DIR, binaries copied from $BIN ($(stat -c %y "$BIN/swarmseg" | cut -d. -f1))"
say "parameters: N=$N group_size=$GROUP_SIZE minutes=$MINUTES rate=$RATE sample=${SAMPLE_S}s robots_sampled=$ROBOT_SAMPLE freeze=${FREEZE_S}s seed=$SEED; GE p_good_bad=$GE_P_GB p_bad_good=$GE_P_BG loss_good=$GE_LOSS_GOOD loss_bad=$GE_LOSS_BAD (stationary loss 0.10)"
[[ $PHASES == *A* ]] && phase_a
[[ $PHASES == *B* ]] && phase_b

{
    echo
    echo "===== soak report ($OUT) ====="
    printf '%s\n' "${report[@]}"
    if ((${#fails[@]})); then
        echo "FAILED checks (${#fails[@]}):"; printf '  - %s\n' "${fails[@]}"
    else
        echo "all checks passed"
    fi
} | tee "$OUT/report.txt"
((${#fails[@]} == 0))
