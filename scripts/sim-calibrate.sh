#!/bin/sh
# Calibrate a simulated car the way a user calibrates a real one: record the calibration
# drives (here: simulate them as candump logs with `gradientd simulate`), then
# `gradientd calibrate` fits the whole model to the logs (coastdown, brakes, eta, the
# driveline; the accelerometer where a method uses it). The truth files are never read.
# Datasheet values (mass as weighed, gear ratios, final drive, nominal tyre radius, the
# engine's published torque and power, a converter chart where one is published) come
# from the car's base config.
#
#   scripts/sim-calibrate.sh [CAR [WORKDIR]]   (default xkr, build/sim-calibration/CAR)
#
#   xkr        configs/sim-xkr-calibrated.yaml (the paper's model: issue #3's tables) and
#              configs/sim-xkr.yaml (the whole model: method robust + driveline), from the
#              Jaguar example with the simulated car's converter chart (its datasheet)
#   bmw_330i   configs/sim-bmw330i-datasheet.yaml  -> configs/sim-bmw330i.yaml
#   golf_dsg   configs/sim-golf-dsg-datasheet.yaml -> configs/sim-golf-dsg.yaml
#   civic_cvt  configs/sim-civic-cvt-datasheet.yaml -> configs/sim-civic-cvt.yaml
#
# The usage drives (--usage: ordinary driving, for the coverage warnings only) are the
# evaluation scenarios with seed 100, not the seeds docs/accuracy.md scores.
set -eu
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
CAR=${1:-xkr}
DIR=${2:-build/sim-calibration/$CAR}

case "$CAR" in
    xkr) BASE=$DIR/base.yaml; OUT=configs/sim-xkr.yaml
         SRC="configs/jaguar-xkr.yaml with the simulated XKR's converter chart" ;;
    bmw_330i) BASE=configs/sim-bmw330i-datasheet.yaml; OUT=configs/sim-bmw330i.yaml ;;
    golf_dsg) BASE=configs/sim-golf-dsg-datasheet.yaml; OUT=configs/sim-golf-dsg.yaml ;;
    civic_cvt) BASE=configs/sim-civic-cvt-datasheet.yaml; OUT=configs/sim-civic-cvt.yaml ;;
    *) echo "sim-calibrate.sh: unknown car $CAR (xkr, bmw_330i, golf_dsg, civic_cvt)" >&2
       exit 64 ;;
esac
SRC=${SRC:-$BASE}

"$PY" -m gradientd simulate --scenario calibration --seed 0 --car "$CAR" --out "$DIR"
"$PY" -m gradientd simulate --scenario evaluation --seed 100 --car "$CAR" --out "$DIR/usage"

if [ "$CAR" = xkr ]; then
    # base: the Jaguar XKR example with the simulated car's converter chart (its datasheet)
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
fi

calibrate() {
    "$PY" -m gradientd calibrate --config "$BASE" \
        --coastdown "$DIR/cal_coastdown.log" \
        --braking "$DIR/cal_braking.log" \
        --level "$DIR/cal_level_mixed.log" \
        --drive "$DIR/cal_mixed_hilly.log" "$DIR/cal_mixed_urban.log" \
        --usage "$DIR"/usage/*.log \
        "$@"
}

if [ "$CAR" = xkr ]; then
    # the paper's model alone (issue #3): coastdown, brakes, eta (exact and the paper's GA)
    calibrate --no-driveline --eta-method both --out configs/sim-xkr-calibrated.yaml
fi
# --method robust: the configs run the sensorless method (the data sheet configs map the
# ESC accelerometer, for which calibrate would recommend fusion: configs/sim-xkr-fusion.yaml)
calibrate --method robust --out "$OUT"
# say where the written config comes from, above the base config's own header
{
    echo "# WRITTEN by scripts/sim-calibrate.sh $CAR: \`gradientd calibrate\` on the simulated"
    echo "# calibration logs of the $CAR, from $SRC"
    echo "# (its data sheet); re-run the script rather than editing this file."
    echo "#"
    cat "$OUT"
} > "$OUT.tmp" && mv "$OUT.tmp" "$OUT"
