#!/usr/bin/env bash
# Newcomer's first command: install gradientd in a local venv and run the demo, a simulated
# drive played onto a CAN bus (vcan0 if this kernel has it, python-can's virtual bus
# otherwise) through the daemon pipeline, printing the live gradient against the truth.
set -euo pipefail
cd "$(dirname "$(readlink -f "$0")")/.."
if [ ! -x .venv/bin/python ]; then
    python3 -m venv .venv
fi
.venv/bin/python -m pip install --quiet -e . >/dev/null
exec .venv/bin/gradientd demo "$@"
