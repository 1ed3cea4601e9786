#!/bin/sh
# Calibrate configs/sim-xkr-calibrated.yaml from the simulator's calibration drives, the
# way a user calibrates a real car: record the drives (here: simulate them as CAN logs),
# then fit the vehicle model to the logs. The truth files are never read.
#
#   scripts/sim-calibrate.sh [WORKDIR]     (default build/sim-calibration)
set -eu
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
DIR=${1:-build/sim-calibration}
mkdir -p "$DIR"
"$PY" -c "import sys; from gradientd.commands import simulate as s; import argparse; \
p = argparse.ArgumentParser(); s.add_arguments(p); \
sys.exit(s.run(p.parse_args(['--scenario', 'calibration', '--seed', '0', '--out', '$DIR'])))"
"$PY" scripts/sim-calibrate-fallback.py "$DIR"
