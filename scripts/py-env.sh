#!/usr/bin/env bash
# Create (idempotently) the Python venv used by the ROS 2 / Zenoh bridge tests and by the
# swarmseg Python package's tests (tests/python.rs).
#
#   scripts/py-env.sh            -> last line of stdout: path of the venv's python
#   PY=$(scripts/py-env.sh | tail -n1)
#
# Location: ${SWARMSEG_PYENV:-target/py-venv}, relative to the repo root unless absolute.
# Interpreter used to create it: ${SWARMSEG_PYTHON:-python3} (CPython >= 3.11).
# Packages: the full pinned set in tests/bridge/requirements.txt. A stamp file in the venv
# holds the hash of that file (plus the interpreter version); when it matches, nothing is
# installed and the script returns at once. Progress goes to stderr.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
REQ="$ROOT/tests/bridge/requirements.txt"
VENV="${SWARMSEG_PYENV:-target/py-venv}"
case "$VENV" in
    /*) ;;
    *) VENV="$ROOT/$VENV" ;;
esac
BASE_PY="${SWARMSEG_PYTHON:-python3}"
STAMP="$VENV/.swarmseg-requirements.sha256"
VPY="$VENV/bin/python"

log() { echo "py-env: $*" >&2; }
die() { log "error: $*"; exit 1; }

[ -f "$REQ" ] || die "missing $REQ"
command -v "$BASE_PY" >/dev/null 2>&1 || die "no '$BASE_PY' on PATH (set SWARMSEG_PYTHON)"

want_stamp() {
    # requirements hash + the venv interpreter's version: a rebuilt interpreter re-installs.
    local py_version
    py_version="$("$1" -c 'import platform,sys; print(platform.python_implementation(), sys.version.split()[0], platform.machine())')"
    printf '%s  %s\n' "$(sha256sum "$REQ" | cut -d' ' -f1)" "$py_version"
}

venv_ok() { [ -x "$VPY" ] && "$VPY" -c 'import sys' >/dev/null 2>&1; }

# Fast path: already installed for exactly these requirements.
if venv_ok && [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$(want_stamp "$VPY")" ]; then
    echo "$VPY"
    exit 0
fi

mkdir -p "$(dirname "$VENV")"
# Serialize concurrent callers (e.g. two test binaries starting at once).
exec 9>"$VENV.lock"
if command -v flock >/dev/null 2>&1; then
    flock -w 1800 9 || die "timed out waiting for the lock $VENV.lock"
fi

# Another caller may have finished the install while we waited.
if venv_ok && [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$(want_stamp "$VPY")" ]; then
    echo "$VPY"
    exit 0
fi

"$BASE_PY" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' \
    || die "$BASE_PY is $("$BASE_PY" -V 2>&1); the pinned wheels need CPython >= 3.11"

if ! venv_ok; then
    if [ -e "$VENV" ]; then
        [ -f "$VENV/pyvenv.cfg" ] || die "$VENV exists and is not a venv; refusing to replace it"
        log "removing broken venv $VENV"
        rm -rf "$VENV"
    fi
    log "creating venv $VENV with $("$BASE_PY" -V 2>&1)"
    "$BASE_PY" -m venv "$VENV"
fi

log "installing $(grep -cE '^[A-Za-z0-9]' "$REQ") pinned packages from ${REQ#"$ROOT"/}"
rm -f "$STAMP"
PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_INPUT=1 \
    "$VPY" -m pip install --quiet --progress-bar off --only-binary=:all: -r "$REQ" >&2 \
    || die "pip install failed"

# Import check: the top-level packages must load without a display.
MPLBACKEND=Agg "$VPY" -c 'import zenoh, zenoh_ros2_sdk, rps.robotarium, pymavlink.mavutil, numpy, pytest' >&2 \
    || die "installed packages do not import"

want_stamp "$VPY" >"$STAMP"
log "ready"
echo "$VPY"
