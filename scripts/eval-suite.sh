#!/bin/sh
# The evaluation suite as CI runs it, on one core, with its wall and CPU time:
# simulate every scenario, run the calibrated paper method (streaming), score, plot.
#
#   scripts/eval-suite.sh [PLOTDIR]     (default build/eval-plots)
set -eu
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
PLOTS=${1:-build/eval-plots}
PIN=""
command -v taskset >/dev/null 2>&1 && PIN="taskset -c 0"
start=$(date +%s)
$PIN "$PY" -c '
import resource, sys
from gradientd.commands.cli import main
rc = main(sys.argv[1:])
r = resource.getrusage(resource.RUSAGE_SELF)
print(f"cpu {r.ru_utime + r.ru_stime:.1f} s", file=sys.stderr)
sys.exit(rc)
' evaluate --plot "$PLOTS"
end=$(date +%s)
echo "wall $((end - start)) s (budget 120 s on one core)" >&2
[ $((end - start)) -le 120 ]
