#!/usr/bin/env bash
# Run the whole gradientd test suite on a fresh Debian machine, installing what it needs:
# Debian packages (user-mode-linux, kmod, can-utils, prometheus, systemd) through apt-get,
# a venv with the project and its test extras, then lint, the type check, unit tests, the
# scenario suite, the Debian package (built, installed, run, verified, purged) and the
# hardware-in-the-loop tests on a real kernel vcan (inside user-mode-linux where this
# kernel has no CAN). Exits non-zero if anything fails; HIL tests never skip in CI.
# Every test runs here, the `slow` ones included (plain `pytest` is the fast loop that
# leaves out `slow` and `hil`: pyproject.toml). Each phase says what it does and how long
# it took (the times are summed up at the end); a long one says every minute where it is.
set -euo pipefail
cd "$(dirname "$(readlink -f "$0")")/.."

TIMES=()
PHASE=""
PYTEST_LOG=$(mktemp)
HEARTBEAT=""
phase() {
    if [ -n "$PHASE" ]; then TIMES+=("$(printf '%5d s  %s' $((SECONDS - PHASE_START)) "$PHASE")"); fi
    PHASE=$1
    PHASE_START=$SECONDS
    echo
    echo "== $1 ($(date +%H:%M:%S)${2:+; $2})"
}
# One line on stderr every 60 s until heartbeat_stop: the phase, how long it has run, and
# the last line of pytest's output so far (the test running, with -v), so that a long test
# does not look like a hung run.
heartbeat_start() {
    local start
    start=$(date +%s)
    (
        while sleep 60; do
            last=$(tail -c 2000 "$PYTEST_LOG" 2>/dev/null | tr '\r' '\n' | grep -v '^ *$' | tail -n 1 | cut -c 1-110)
            echo "   .. $(date +%H:%M:%S): $(($(date +%s) - start)) s into \"$PHASE\"${last:+; last: $last}" >&2
        done
    ) &
    HEARTBEAT=$!
}
heartbeat_stop() {
    if [ -n "$HEARTBEAT" ]; then kill "$HEARTBEAT" 2>/dev/null || true; fi
    HEARTBEAT=""
}
summary() {
    local rc=$?
    heartbeat_stop
    phase "end"
    echo "== times (total $SECONDS s):"
    printf '%s\n' "${TIMES[@]}"
    [ $rc -eq 0 ] || echo "== FAILED in: ${TIMES[-1]##*  }"
    # One closing line over both pytest runs (their own summary lines are further up).
    count() {
        grep -E '^(=+ )?[0-9]+ (passed|failed|error|skipped).* in [0-9.]+s' "$PYTEST_LOG" |
            grep -oE "[0-9]+ $1" | awk '{s += $1} END {print s + 0}'
    }
    echo "total: $(count passed) passed, $(( $(count failed) + $(count error) )) failed, $(count skipped) skipped"
    rm -f "$PYTEST_LOG"
}
trap summary EXIT

phase "Debian packages" "apt-get only for what is missing"
scripts/install-system-deps.sh

phase "venv with gradientd and its test extras" "first run: 1-2 min of pip"
if [ ! -x .venv/bin/python ]; then
    python3 -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip >/dev/null
.venv/bin/python -m pip install --quiet -e '.[test]'
# Bytecode for the package and the tests, written here once: CI images often set
# PYTHONDONTWRITEBYTECODE, and then every `python -m gradientd` the tests start compiles the
# whole package again, 8-25 s of CPU inside user-mode-linux (one CPU shared with the test's
# own sender threads), enough to miss a 30 s readiness wait (the CI run of b4d1283).
.venv/bin/python -m compileall -q -j 0 gradientd tests >/dev/null

phase "ruff"
.venv/bin/ruff check .
.venv/bin/ruff format --check .

phase "mypy (config in pyproject.toml)"
.venv/bin/mypy

phase "pyright (config in pyproject.toml)"
.venv/bin/pyright

phase "unit and integration tests, the slow ones included" "3-9 min; one dot per test"
heartbeat_start
.venv/bin/python -m pytest -q -n 0 -p no:cacheprovider -m "not hil" --durations=15 \
    --ignore=tests/hil tests | tee -a "$PYTEST_LOG"
heartbeat_stop

phase "Debian package" "build (about 1 min), apt install, run, systemd-analyze verify, purge"
if [ "$(id -u)" = 0 ]; then
    scripts/test-deb.sh
elif [ -n "${CI:-}" ]; then
    echo "the package test needs root (apt-get install/purge)" >&2
    exit 1
else
    echo "skipped: not root (scripts/test-deb.sh needs apt-get install/purge)"
fi

phase "hardware-in-the-loop tests on vcan" \
    "10-15 min: boots user-mode-linux where this kernel has no vcan, then one line per test"
heartbeat_start
GRADIENTD_REQUIRE_VCAN=1 scripts/vcan-run --timeout 2400 -- \
    env PYTHONUNBUFFERED=1 .venv/bin/python -m pytest -v -n 0 -p no:cacheprovider -m hil \
    --durations=10 tests/hil | tee -a "$PYTEST_LOG"
heartbeat_stop
