#!/usr/bin/env python3
"""The fuzz targets at full budget: >= 100,000 hypothesis cases each (CI runs 200).

Runs the same property tests as CI (tests/test_fuzz_*.py) with GRADIENTD_FUZZ_EXAMPLES
cases each and a random (seeded) search instead of CI's derandomized one, one pytest
process per target, in parallel, and prints each target's passing cases (hypothesis'
statistics), failures and time. Exit status 1 if any target failed.

    .venv/bin/python benchmarks/fuzz_targets.py                 # 100,000 per target
    .venv/bin/python benchmarks/fuzz_targets.py --examples 5000 --seed 7 --jobs 2
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# target -> the property test that fuzzes it
TARGETS = {
    "frame decoder": "tests/test_fuzz_decoder.py::test_fuzz_one_frame",
    "frame decoder (sequences)": "tests/test_fuzz_decoder.py::test_fuzz_frame_sequences",
    "output encoder": "tests/test_fuzz_codec.py::test_fuzz_output_encoder",
    "message packer": "tests/test_fuzz_codec.py::test_fuzz_message_packer_reads_back",
    "estimator (streaming, both methods)": (
        "tests/test_fuzz_estimator.py::test_fuzz_streaming_never_raises_never_nonfinite"
    ),
    "estimator (batch vs streaming)": (
        "tests/test_fuzz_estimator.py::test_fuzz_batch_never_raises_and_agrees_on_ordered_input"
    ),
}
_PASSING = re.compile(r"- (\d+) passing, (\d+) failing, and (\d+) invalid")


def run_target(name: str, test: str, examples: int, seed: int) -> tuple[str, int, int, float, str]:
    env = dict(os.environ, GRADIENTD_FUZZ_EXAMPLES=str(examples), GRADIENTD_FUZZ_SEED=str(seed))
    argv = [
        sys.executable,
        "-m",
        "pytest",
        "-q",
        "-p",
        "no:cacheprovider",
        test,
        "--hypothesis-show-statistics",
        f"--hypothesis-seed={seed}",
    ]
    t0 = time.monotonic()
    proc = subprocess.run(argv, cwd=REPO, env=env, capture_output=True, text=True)
    took = time.monotonic() - t0
    m = _PASSING.search(proc.stdout)
    passing = int(m.group(1)) if m else 0
    return name, passing, proc.returncode, took, proc.stdout[-3000:]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--examples", type=int, default=100_000, help="cases per target")
    p.add_argument("--seed", type=int, default=2026, help="hypothesis seed (not 0)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="targets in parallel")
    p.add_argument("--only", action="append", help="run only targets whose name contains this")
    args = p.parse_args(argv)
    targets = {k: v for k, v in TARGETS.items() if not args.only or any(o in k for o in args.only)}
    failed = 0
    with ThreadPoolExecutor(args.jobs) as pool:
        futures = [
            pool.submit(run_target, n, t, args.examples, args.seed or 1) for n, t in targets.items()
        ]
        for f in futures:
            name, passing, rc, took, out = f.result()
            ok = rc == 0 and passing >= args.examples
            failed += not ok
            print(
                f"{name:40s} {passing:>8d} cases passed in {took:7.1f} s "
                f"({passing / took if took else 0:.0f}/s){'' if ok else '  FAILED'}",
                flush=True,
            )
            if not ok:
                print(out)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
