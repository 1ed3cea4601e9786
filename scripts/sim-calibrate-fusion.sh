#!/bin/sh
# Make configs/sim-xkr-fusion.yaml, the fusion method's config of the simulated XKR (issue
# #13), as a user would for a real car: configs/sim-xkr-driveline.yaml (the calibrated
# vehicle and driveline), method fusion, and the ESC accelerometer's offset, the body's
# pitch gain, the sensor's delay and the tyres' slip calibrated from the CAN logs of the
# level-road calibration drives: the coastdown and braking tests and the level mixed
# drive (simulated here; the truth files are never read). Every level drive counts: the
# sensor's turn-on bias differs from drive to drive.
#
#   scripts/sim-calibrate-fusion.sh [WORKDIR]     (default build/sim-calibration)
set -eu
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
DIR=${1:-build/sim-calibration}
OUT=configs/sim-xkr-fusion.yaml

for SC in cal_coastdown cal_braking cal_level_mixed; do
    "$PY" -m gradientd simulate --scenario "$SC" --seed 0 --out "$DIR"
done

# base: the driveline config with method fusion
"$PY" - "$OUT" <<'PYEOF'
import sys
text = open("configs/sim-xkr-driveline.yaml").read()
head = text.index("vehicle:")
text = (
    "# gradientd config for the paper's test car, a Jaguar XKR (Mangan & Wang 2007),\n"
    "# on the example powertrain database dbc/gradientd.dbc: method fusion (issue #13).\n"
    "#\n"
    "# = configs/sim-xkr-driveline.yaml with estimator.method fusion and the estimator.fusion\n"
    "#   block printed by python -m gradientd.commands.calibrate_fusion (the accelerometer\n"
    "#   calibrated on the level-road calibration drives' CAN logs). Made by\n"
    "#   scripts/sim-calibrate-fusion.sh.\n\n"
) + text[head:]
old = "  method: mangan2007        # the paper's method\n"
assert text.count(old) == 1
text = text.replace(old, "  method: fusion            # force balance + ESC accelerometer (issue #13)\n")
open(sys.argv[1], "w").write(text)
PYEOF

BLOCK=$("$PY" -m gradientd.commands.calibrate_fusion --config "$OUT" \
    --level "$DIR/cal_coastdown.log" "$DIR/cal_braking.log" "$DIR/cal_level_mixed.log")
"$PY" - "$OUT" "$BLOCK" <<'PYEOF'
import sys
path, block = sys.argv[1], sys.argv[2]
text = open(path).read()
anchor = "\ncan:\n"
i = text.index(anchor)
text = text[:i] + "\n" + block + "\n" + text[i:]
open(path, "w").write(text)
PYEOF
"$PY" -m gradientd check-config "$OUT" >/dev/null
echo "wrote $OUT"
