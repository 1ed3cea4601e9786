#!/usr/bin/env bash
# Run the whole gradientd test suite on a fresh Debian machine, installing what it needs:
# Debian packages (user-mode-linux, kmod, can-utils, prometheus, systemd) through apt-get,
# a venv with the project and its test extras, then lint, the type check, unit tests, the
# scenario suite, the Debian package (built, installed, run, verified, purged) and the
# hardware-in-the-loop tests on a real kernel vcan (inside user-mode-linux where this
# kernel has no CAN). Exits non-zero if anything fails; HIL tests never skip in CI.
# Each phase says what it does and how long it took; the times are summed up at the end.
set -euo pipefail
cd "$(dirname "$(readlink -f "$0")")/.."

TIMES=()
PHASE=""
PYTEST_LOG=$(mktemp)
phase() {
    if [ -n "$PHASE" ]; then TIMES+=("$(printf '%5d s  %s' $((SECONDS - PHASE_START)) "$PHASE")"); fi
    PHASE=$1
    PHASE_START=$SECONDS
    echo
    echo "== $1 ($(date +%H:%M:%S)${2:+; $2})"
}
summary() {
    local rc=$?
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

phase "mypy (config in pyproject.toml)"
.venv/bin/mypy

phase "unit and integration tests" "about 3 min; one dot per test"
.venv/bin/python -m pytest -q -p no:cacheprovider --ignore=tests/hil tests |
    tee -a "$PYTEST_LOG"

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
    "about 5 min: boots user-mode-linux where this kernel has no vcan, then one line per test"
GRADIENTD_REQUIRE_VCAN=1 scripts/vcan-run --timeout 2400 -- \
    env PYTHONUNBUFFERED=1 .venv/bin/python -m pytest -v -p no:cacheprovider tests/hil |
    tee -a "$PYTEST_LOG"
