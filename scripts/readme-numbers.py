#!/usr/bin/env python3
"""Produce the numbers of the README's set-up sections from their sources, and check them.

Each such number stands in README.md between markers, `<!--n:KEY-->VALUE<!--/n-->`
(invisible when rendered). This script measures every KEY and writes the value in:

  unit_tests, hil_tests    pytest --collect-only: every test not marked `hil` (the unit
                           and integration tests scripts/test.sh runs, `slow` ones
                           included) and the `hil` ones (tests/hil)
  fast_tests, slow_tests   of the unit_tests, those plain `pytest` runs (the fast loop:
                           neither `slow` nor `hil`) and those marked `slow`
  demo_mae_deg, demo_within_1deg_pct, demo_coverage_pct
                           `gradientd demo` as scripts/demo.sh runs it (virtual bus), from
                           its summary line
  systemd_exposure         scripts/check-systemd.sh (systemd-analyze security --offline)

  scripts/readme-numbers.py            measure and rewrite README.md
  scripts/readme-numbers.py --check    measure and compare; exit 1 naming each stale number
                                       (tests/test_readme_numbers.py runs this with
                                       --unless-loaded: the demo's figures are not checked
                                       while the 1-minute load average is above twice the
                                       number of CPUs, and it says so)

The demo runs on threads against the wall clock at 6x real time, so its figures move from
run to run and with the host's load (an input is stale after 0.1 s of simulated time, 17 ms
of wall time, and a busy host delays the player's frames that long). Measured on this
project's 2-core machine: MAE 0.23-0.24 deg, within +/-1 deg 99.8-99.9 %, coverage 90.0-90.5
% at load average < 3; coverage 86.6 % at load average 10. --check allows 0.05 deg of MAE,
1 point of the within share and 5 points of coverage; everything else must match exactly.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
MARKER = re.compile(r"<!--n:([a-z0-9_]+)-->(.*?)<!--/n-->")
TOLERANCE = {"demo_mae_deg": 0.05, "demo_within_1deg_pct": 1.0, "demo_coverage_pct": 5.0}
PYTHON = str(REPO / ".venv" / "bin" / "python") if (REPO / ".venv").is_dir() else sys.executable


def _run(argv: list[str], timeout: float = 600) -> str:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    env.pop("GRADIENTD_CONFIG", None)
    proc = subprocess.run(argv, cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL)  # fmt: skip
    if proc.returncode != 0:
        raise SystemExit(f"readme-numbers: {' '.join(argv)} failed:\n{proc.stdout}{proc.stderr}")
    return proc.stdout + proc.stderr


def _collected(*args: str) -> str:
    out = _run([PYTHON, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", *args])
    # "N tests collected", or "N/TOTAL tests collected (K deselected)" with -m
    m = re.search(r"^(\d+)(?:/\d+)? tests? collected", out, re.M)
    if not m:
        raise SystemExit(f"readme-numbers: no count in pytest's output:\n{out[-500:]}")
    return m.group(1)


# key -> the tests it counts; each -m replaces the default one of pyproject.toml's addopts
TEST_COUNTS = {
    "unit_tests": "not hil",
    "hil_tests": "hil",
    "fast_tests": "not slow and not hil",
    "slow_tests": "slow and not hil",
}


def measure_tests(keys: set[str]) -> dict[str, str]:
    return {k: _collected("-m", m, "tests") for k, m in TEST_COUNTS.items() if k in keys}


def measure_demo() -> dict[str, str]:
    out = _run([PYTHON, "-m", "gradientd", "demo", "--bus", "virtual"])
    m = re.search(
        r"MAE ([0-9.]+) deg, .* within \+/-1 deg ([0-9.]+) %; coverage at >= 8 m/s ([0-9.]+) %",
        out,
    )
    if not m:
        raise SystemExit(f"readme-numbers: no summary in the demo's output:\n{out[-800:]}")
    return {
        "demo_mae_deg": m.group(1),
        "demo_within_1deg_pct": m.group(2),
        "demo_coverage_pct": m.group(3),
    }


def measure_systemd() -> dict[str, str]:
    out = _run(["bash", "scripts/check-systemd.sh"])
    m = re.search(r"exposure ([0-9.]+) \(limit", out)
    if not m:
        raise SystemExit(f"readme-numbers: no exposure in check-systemd's output:\n{out}")
    return {"systemd_exposure": m.group(1)}


def measure(keys: set[str]) -> dict[str, str]:
    values: dict[str, str] = {}
    if keys & set(TEST_COUNTS):
        values |= measure_tests(keys)
    if any(k.startswith("demo_") for k in keys):
        values |= measure_demo()
    if "systemd_exposure" in keys:
        values |= measure_systemd()
    unknown = keys - set(values)
    if unknown:
        raise SystemExit(f"readme-numbers: README.md has markers nobody measures: {unknown}")
    return values


def stale(text: str, values: dict[str, str]) -> list[str]:
    """The README's numbers that do not match their measurement, one line each."""
    out = []
    for m in MARKER.finditer(text):
        key, shown = m.group(1), m.group(2)
        got = values[key]
        if key in TOLERANCE:
            ok = abs(float(shown) - float(got)) <= TOLERANCE[key] + 1e-9
        else:
            ok = shown == got
        if not ok:
            line = text.count("\n", 0, m.start()) + 1
            out.append(f"README.md:{line}: {key} says {shown}, measured {got}")
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare only; exit 1 if stale")
    parser.add_argument(
        "--unless-loaded",
        action="store_true",
        help="with --check: leave the demo's figures out while the host is overloaded",
    )
    args = parser.parse_args()
    text = README.read_text()
    keys = {m.group(1) for m in MARKER.finditer(text)}
    load, cpus = os.getloadavg()[0], os.cpu_count() or 1
    if args.check and args.unless_loaded and load > 2 * cpus:
        demo = {k for k in keys if k.startswith("demo_")}
        print(f"readme-numbers: host load {load:.1f} on {cpus} CPUs: not checking {sorted(demo)}")
        keys -= demo
        text = MARKER.sub(lambda m: "" if m.group(1) in demo else m.group(0), text)
    values = measure(keys)
    if args.check:
        problems = stale(text, values)
        for line in problems:
            print(line)
        if problems:
            print("run scripts/readme-numbers.py to write the measured numbers in")
            return 1
        print(f"readme-numbers: {len(keys)} numbers match their sources")
        return 0

    def write(m: re.Match[str]) -> str:
        key, shown = m.group(1), m.group(2)
        if key in TOLERANCE and not stale(m.group(0), values):
            values[key] = shown  # within the run-to-run spread: no churn in the README
        return f"<!--n:{key}-->{values[key]}<!--/n-->"

    new = MARKER.sub(write, text)
    README.write_text(new)
    for key in sorted(keys):
        print(f"{key} = {values[key]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
