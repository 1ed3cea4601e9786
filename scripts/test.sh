#!/usr/bin/env bash
# Run the whole gradientd test suite on a fresh Debian machine, installing what it needs:
# Debian packages (user-mode-linux, kmod, can-utils, prometheus, systemd) through apt-get,
# a venv with the project and its test extras, then lint, unit tests, the scenario suite,
# and the hardware-in-the-loop tests on a real kernel vcan (inside user-mode-linux where
# this kernel has no CAN). Exits non-zero if anything fails; HIL tests never skip in CI.
set -euo pipefail
cd "$(dirname "$(readlink -f "$0")")/.."

scripts/install-system-deps.sh

if [ ! -x .venv/bin/python ]; then
    python3 -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip >/dev/null
.venv/bin/python -m pip install --quiet -e '.[test]'

echo "== ruff"
.venv/bin/ruff check .

echo "== unit and integration tests"
.venv/bin/python -m pytest -q -p no:cacheprovider --ignore=tests/hil tests

echo "== hardware-in-the-loop tests on vcan"
GRADIENTD_REQUIRE_VCAN=1 scripts/vcan-run --timeout 2400 -- .venv/bin/python -m pytest -q -p no:cacheprovider tests/hil
