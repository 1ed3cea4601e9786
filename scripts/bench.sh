#!/usr/bin/env bash
# Run gradientd's benchmarks (issue #7) one after the other and print their figures:
#   benchmarks/bench_replay.py     replay throughput of a 30-minute drive with background
#                                  traffic, against python-can's LogReader on the same file
#   benchmarks/bench_estimator.py  streaming estimator cost per sample, paper and robust
#   benchmarks/bench_live.py       live on vcan (inside user-mode-linux where this kernel has
#                                  no CAN): rx-to-tx latency, CPU share against candump,
#                                  kernel drops, mapped frames played vs received
# Generated logs go to benchmarks/out/ (git-ignored) and are reused by later runs.
#
# usage: scripts/bench.sh [--quick] [replay|estimator|live]...
#   --quick   smaller inputs (5-minute replay log, 1-minute estimator stream, 30 s live)
#             to check that the benchmarks run; docs/performance.md's figures use the defaults
set -euo pipefail
cd "$(dirname "$(readlink -f "$0")")/.."

py=.venv/bin/python
[ -x "$py" ] || py=python3
quick=0
which=()
for arg in "$@"; do
	case $arg in
	--quick) quick=1 ;;
	replay | estimator | live) which+=("$arg") ;;
	-h | --help) sed -n '2,13p' "$0"; exit 0 ;;
	*) echo "bench.sh: unknown argument $arg (see --help)" >&2; exit 64 ;;
	esac
done
[ ${#which[@]} -gt 0 ] || which=(replay estimator live)

for name in "${which[@]}"; do
	echo "== bench_$name"
	case $name in
	replay)
		if [ $quick = 1 ]; then
			"$py" benchmarks/bench_replay.py --duration 300
		else
			"$py" benchmarks/bench_replay.py
		fi
		;;
	estimator)
		if [ $quick = 1 ]; then
			"$py" benchmarks/bench_estimator.py --scenarios a_road --duration 60
		else
			"$py" benchmarks/bench_estimator.py
		fi
		;;
	live)
		if [ $quick = 1 ]; then
			"$py" benchmarks/bench_live.py --duration 30
		else
			"$py" benchmarks/bench_live.py
		fi
		;;
	esac
done
