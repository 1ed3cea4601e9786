#!/bin/sh
# Calibrate the simulated XKR from ordinary drives with GNSS alone (issue #27): no
# coastdown, no braking tests, no level or surveyed road, no inclinometer. The drives are
# the evaluation scenarios at seeds none of the suites score (200-203 by default: two
# hours, 24 drives), simulated without the inclinometer, as candump logs with the car's
# GNSS on the bus; `gradientd calibrate --gnss` fits the whole model against the GNSS
# gradient. Then every evaluation and robustness scenario (seed 0) runs the configs it
# wrote against those of the full calibration set (scripts/sim-calibrate.sh,
# scripts/sim-calibrate-fusion.sh), MAE by MAE:
#
#   gnss-paper  --no-driveline: the paper's method  vs configs/sim-xkr-calibrated.yaml
#   gnss-fusion the recommended method (fusion)     vs configs/sim-xkr-fusion.yaml
#   gnss-robust --method robust                     vs configs/sim-xkr.yaml
#
# and, to tell the receiver's share of a difference from the drives', the same
# calibrations with a perfect receiver (perfect-paper, perfect-robust): the simulator's
# truth files as the --track of each log (true position and altitude at 100 Hz). Nothing
# else reads the truth.
#
#   scripts/sim-calibrate-gnss.sh [WORKDIR]   (default build/sim-calibration-gnss)
#   SEEDS="200 201" scripts/sim-calibrate-gnss.sh   (fewer drives)
#
# The table goes to WORKDIR/compare.md (docs/calibration.md shows it).
set -eu
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
DIR=${1:-build/sim-calibration-gnss}
SEEDS=${SEEDS:-200 201 202 203}
BASE=$DIR/base.yaml
mkdir -p "$DIR"

# the XKR's data sheet config, as scripts/sim-calibrate.sh builds it: the Jaguar example
# with the simulated car's converter chart
"$PY" - "$BASE" <<'PYEOF'
import re, sys
text = open("configs/jaguar-xkr.yaml").read()
chart = (
    "  torque_converter:  # the converter manufacturer's chart\n"
    "    speed_ratio:  [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.86]\n"
    "    torque_ratio: [1.95, 1.824, 1.701, 1.58, 1.463, 1.349, 1.24, 1.137, 1.044, 1.0]\n"
    "    coupling_speed_ratio: 0.86\n"
)
text, n = re.subn(r"^  torque_converter:\n(    .*\n)+", chart, text, flags=re.M)
assert n == 1, "torque_converter section not found"
open(sys.argv[1], "w").write(text)
PYEOF

LOGS=""
for SEED in $SEEDS; do
    "$PY" -m gradientd simulate --scenario evaluation --seed "$SEED" --no-inclinometer \
        --out "$DIR/seed$SEED" >/dev/null
    LOGS="$LOGS $(ls "$DIR/seed$SEED"/*.log | tr '\n' ' ')"
done

# shellcheck disable=SC2086  # LOGS is a list of paths without spaces
"$PY" -m gradientd calibrate --config "$BASE" --gnss $LOGS --no-driveline \
    --out "$DIR/gnss-paper.yaml" > "$DIR/gnss-paper.txt"
# shellcheck disable=SC2086
"$PY" -m gradientd calibrate --config "$BASE" --gnss $LOGS \
    --out "$DIR/gnss-fusion.yaml" > "$DIR/gnss-fusion.txt"
# shellcheck disable=SC2086
"$PY" -m gradientd calibrate --config "$BASE" --gnss $LOGS --method robust \
    --out "$DIR/gnss-robust.yaml" > "$DIR/gnss-robust.txt"

# the perfect receiver: each log's truth file as its track (CSV: t_s, latitude_deg,
# longitude_deg, altitude_m)
TRACKS=""
for LOG in $LOGS; do TRACKS="$TRACKS ${LOG%.log}.truth.csv"; done
# shellcheck disable=SC2086
"$PY" -m gradientd calibrate --config "$BASE" --gnss $LOGS --track $TRACKS --no-driveline \
    --out "$DIR/perfect-paper.yaml" > "$DIR/perfect-paper.txt"
# shellcheck disable=SC2086
"$PY" -m gradientd calibrate --config "$BASE" --gnss $LOGS --track $TRACKS --method robust \
    --out "$DIR/perfect-robust.yaml" > "$DIR/perfect-robust.txt"

SCENARIOS=$("$PY" -c "from gradientd.sim.scenarios import SCENARIOS
print(','.join(n for n, s in SCENARIOS.items() if s.kind in ('evaluation', 'robustness')))")
"$PY" scripts/compare-methods.py --scenarios "$SCENARIOS" --jobs 2 \
    --run ref-paper=@configs/sim-xkr-calibrated.yaml --run "gnss-paper=@$DIR/gnss-paper.yaml" \
    --run ref-fusion=@configs/sim-xkr-fusion.yaml --run "gnss-fusion=@$DIR/gnss-fusion.yaml" \
    --run ref-robust=@configs/sim-xkr.yaml --run "gnss-robust=@$DIR/gnss-robust.yaml" \
    --run "perfect-paper=@$DIR/perfect-paper.yaml" \
    --run "perfect-robust=@$DIR/perfect-robust.yaml" \
    --pair gnss-paper=ref-paper --pair gnss-fusion=ref-fusion --pair gnss-robust=ref-robust \
    --pair perfect-paper=ref-paper --pair perfect-robust=ref-robust \
    --pair gnss-paper=perfect-paper --pair gnss-robust=perfect-robust \
    --json "$DIR/compare.json" > "$DIR/compare.md"
sed -n '/^MAE against/,$p' "$DIR/compare.md"
