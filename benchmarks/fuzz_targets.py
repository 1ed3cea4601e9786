#!/usr/bin/env python3
"""The fuzz targets at full budget: >= 100,000 hypothesis cases each (CI runs 200).

Runs the same property tests as CI (tests/test_fuzz_*.py), in batches of --batch cases
(GRADIENTD_FUZZ_EXAMPLES) with a random search seeded per batch (CI's is derandomized),
targets in parallel, and prints each target's running total of passing cases
(hypothesis' statistics) after each batch, and failures. Exit status 1 if any failed.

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
    "frame decoder (one frame)": "tests/test_fuzz_decoder.py::test_fuzz_one_frame",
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


def run_batch(test: str, examples: int, seed: int) -> tuple[int, int, float, str]:
    """One pytest run of `test` with `examples` cases from `seed`: (passing, rc, s, out)."""
    env = dict(os.environ, GRADIENTD_FUZZ_EXAMPLES=str(examples), GRADIENTD_FUZZ_SEED=str(seed))
    argv = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", test]
    argv += ["--hypothesis-show-statistics", f"--hypothesis-seed={seed}"]
    t0 = time.monotonic()
    proc = subprocess.run(argv, cwd=REPO, env=env, capture_output=True, text=True)
    m = _PASSING.search(proc.stdout)
    return (int(m.group(1)) if m else 0), proc.returncode, time.monotonic() - t0, proc.stdout


def run_target(name: str, test: str, examples: int, batch: int, seed: int) -> bool:
    """Batches of `batch` cases with seeds seed, seed+1, ... until `examples` passed;
    prints the running total after each batch (so a long run shows its progress)."""
    total, took, k = 0, 0.0, 0
    while total < examples:
        n = min(batch, examples - total)
        passing, rc, dt, out = run_batch(test, n, seed + k)
        k += 1
        total += passing
        took += dt
        print(f"{name:38s} {total:>8d} cases passed, {took:7.0f} s", flush=True)
        if rc != 0 or passing < n:
            print(f"{name}: FAILED in batch seed {seed + k - 1}\n{out[-4000:]}", flush=True)
            return False
    print(f"{name:38s} DONE: {total} cases, {took:.0f} s ({total / took:.0f}/s)", flush=True)
    return True


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--examples", type=int, default=100_000, help="cases per target")
    p.add_argument("--batch", type=int, default=10_000, help="cases per pytest run")
    p.add_argument("--seed", type=int, default=2026, help="first hypothesis seed (not 0)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="targets in parallel")
    p.add_argument("--only", action="append", help="run only targets whose name contains this")
    args = p.parse_args(argv)
    targets = {k: v for k, v in TARGETS.items() if not args.only or any(o in k for o in args.only)}
    with ThreadPoolExecutor(args.jobs) as pool:
        futures = [
            pool.submit(run_target, n, t, args.examples, args.batch, args.seed or 1)
            for n, t in targets.items()
        ]
        ok = [f.result() for f in futures]
    return 0 if all(ok) else 1


if __name__ == "__main__":
    sys.exit(main())
