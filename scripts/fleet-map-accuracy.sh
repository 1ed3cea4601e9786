#!/bin/sh
# The road-gradient map's accuracy by number of drives (issue #16): 10 simulated runs of
# the hilly route (route seed 3: the same road, other drivers, traffic, loads, GNSS
# errors), batch-replayed with CONFIG plus the GNSS position mapped as
# configs/sim-xkr-calibrated.yaml maps it, then `gradientd map --truth`, which prints the
# per-segment RMS error for the map of the first 1..10 drives and each drive's own.
#
#   scripts/fleet-map-accuracy.sh [WORKDIR]       (default build/fleet-map)
#   CONFIG=configs/sim-xkr-calibrated.yaml scripts/fleet-map-accuracy.sh build/fleet-map-paper
#   MAP_ARGS=--no-altitude scripts/fleet-map-accuracy.sh     (without the altitude fit)
#
# Defaults: method fusion (configs/sim-xkr-fusion.yaml) and the map's default altitude
# fit, which for a drive fused with the accelerometer fits its offset only (a force
# balance: scale and offset; see gradientd.fleet.roadmap.altitude_fit). The simulated route is reused when
# WORKDIR/route already holds it.
set -eu
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
DIR=${1:-build/fleet-map}
CONFIG=${CONFIG:-configs/sim-xkr-fusion.yaml}
MAP_ARGS=${MAP_ARGS-}
mkdir -p "$DIR"
if [ ! -f "$DIR/route/hilly_route-run9.log" ]; then
    "$PY" -m gradientd simulate --scenario hilly_route --route-seed 3 --runs 10 --out "$DIR/route"
fi
"$PY" - "$CONFIG" "$DIR/config.yaml" <<'PYEOF'
import sys
text = open(sys.argv[1]).read()
if "\n  latitude:" not in text:
    gnss = "".join(
        f"  {name}:\n    message: {msg}\n    signal: {sig}\n"
        for name, msg, sig in (
            ("latitude", "GNSS_POSITION", "Latitude"),
            ("longitude", "GNSS_POSITION", "Longitude"),
            ("altitude", "GNSS_STATUS", "Altitude"),
            ("gnss_fix", "GNSS_STATUS", "FixQuality"),
        )
    )
    anchor = "\ndaemon:\n"
    assert text.count(anchor) == 1, "no daemon: section after signals:"
    text = text.replace(anchor, "\n" + gnss + anchor)
open(sys.argv[2], "w").write(text)
PYEOF
"$PY" -m gradientd check-config "$DIR/config.yaml" >/dev/null
"$PY" -m gradientd batch "$DIR/route" --out "$DIR/fleet" --config "$DIR/config.yaml" --jobs 2
# shellcheck disable=SC2086
"$PY" -m gradientd map "$DIR/fleet" --out "$DIR/map" --truth "$DIR/route/hilly_route-run0.truth.csv" $MAP_ARGS
