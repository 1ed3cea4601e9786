#!/usr/bin/env python3
"""Produce the numbers of the README and the docs pages from their sources, and check them.

Each such number stands in README.md or a docs/*.md page between markers,
`<!--n:KEY-->VALUE<!--/n-->` (invisible when rendered), and a whole generated table between
`<!--table:KEY-->` and `<!--/table-->` lines. This script measures every KEY and writes
the value in:

  unit_tests, hil_tests    pytest --collect-only: every test not marked `hil` (the unit
                           and integration tests scripts/test.sh runs, `slow` ones
                           included) and the `hil` ones (tests/hil)
  fast_tests, slow_tests   of the unit_tests, those plain `pytest` runs (the fast loop:
                           neither `slow` nor `hil`) and those marked `slow`
  demo_mae_deg, demo_within_1deg_pct, demo_coverage_pct
                           `gradientd demo` as scripts/demo.sh runs it (virtual bus), from
                           its summary line
  systemd_exposure         scripts/check-systemd.sh (systemd-analyze security --offline)
  table:evaluate, eval_SCENARIO_COLUMN
                           `gradientd evaluate` (the paper's method on the simulated XKR,
                           seed 0: deterministic): its table, and each cell by scenario and
                           column (e.g. eval_a_road_mae_deg, eval_motorway_within_1_deg_pct)

  scripts/readme-numbers.py            measure and rewrite README.md and docs/*.md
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
TABLE = re.compile(r"(<!--table:([a-z0-9_]+)-->\n)(.*?)(<!--/table-->)", re.S)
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
    out = _run(
        [PYTHON, "-m", "pytest", "--collect-only", "-q", "-n", "0", "-p", "no:cacheprovider", *args]
    )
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


def _slug(header: str) -> str:
    """A table column's key part: 'within 0.5 deg %' -> 'within_05_deg_pct'."""
    h = header.lower().replace("%", "pct").replace("m/s^2", "mps2").replace(".", "")
    return re.sub(r"[^a-z0-9]+", "_", h).strip("_")


def measure_evaluate() -> dict[str, str]:
    out = _run([PYTHON, "-m", "gradientd", "evaluate"])
    rows = [line for line in out.splitlines() if line.startswith("|")]
    if len(rows) < 3:
        raise SystemExit(f"readme-numbers: no table in evaluate's output:\n{out[-800:]}")
    values = {"table_evaluate": "\n".join(rows)}
    header = [c.strip() for c in rows[0].strip("|").split("|")]
    for row in rows[2:]:
        cells = [c.strip() for c in row.strip("|").split("|")]
        for column, cell in zip(header[1:], cells[1:], strict=True):
            values[f"eval_{cells[0]}_{_slug(column)}"] = cell
    return values


def measure(keys: set[str]) -> dict[str, str]:
    values: dict[str, str] = {}
    if keys & set(TEST_COUNTS):
        values |= measure_tests(keys)
    if any(k.startswith("demo_") for k in keys):
        values |= measure_demo()
    if "systemd_exposure" in keys:
        values |= measure_systemd()
    if any(k.startswith(("eval_", "table_evaluate")) for k in keys):
        values |= measure_evaluate()
    unknown = keys - set(values)
    if unknown:
        raise SystemExit(f"readme-numbers: markers nobody measures: {sorted(unknown)}")
    return values


def pages() -> list[Path]:
    """The files whose markers this script keeps: README.md and every docs page."""
    return [README, *sorted((REPO / "docs").glob("*.md"))]


def markers(text: str) -> set[str]:
    """The keys of a text's markers (a table's as table_KEY)."""
    keys = {m.group(1) for m in MARKER.finditer(text)}
    return keys | {f"table_{m.group(2)}" for m in TABLE.finditer(text)}


def stale(text: str, values: dict[str, str], name: str = "README.md") -> list[str]:
    """The numbers and tables of a page that do not match their measurement, one line each."""
    out = []
    for m in TABLE.finditer(text):
        key = f"table_{m.group(2)}"
        if m.group(3).strip() != values[key].strip():
            line = text.count("\n", 0, m.start()) + 1
            out.append(f"{name}:{line}: the {m.group(2)} table differs from its source")
    for m in MARKER.finditer(text):
        key, shown = m.group(1), m.group(2)
        got = values[key]
        if key in TOLERANCE:
            ok = abs(float(shown) - float(got)) <= TOLERANCE[key] + 1e-9
        else:
            ok = shown == got
        if not ok:
            line = text.count("\n", 0, m.start()) + 1
            out.append(f"{name}:{line}: {key} says {shown}, measured {got}")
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
    texts = {path: path.read_text() for path in pages()}
    texts = {path: text for path, text in texts.items() if markers(text)}
    keys = set().union(*(markers(text) for text in texts.values()))
    load, cpus = os.getloadavg()[0], os.cpu_count() or 1
    if args.check and args.unless_loaded and load > 2 * cpus:
        demo = {k for k in keys if k.startswith("demo_")}
        print(f"readme-numbers: host load {load:.1f} on {cpus} CPUs: not checking {sorted(demo)}")
        keys -= demo
        texts = {
            path: MARKER.sub(lambda m: "" if m.group(1) in demo else m.group(0), text)
            for path, text in texts.items()
        }
    values = measure(keys)
    if args.check:
        problems = [
            line
            for path, text in texts.items()
            for line in stale(text, values, str(path.relative_to(REPO)))
        ]
        for line in problems:
            print(line)
        if problems:
            print("run scripts/readme-numbers.py to write the measured numbers in")
            return 1
        names = ", ".join(str(path.relative_to(REPO)) for path in texts)
        print(f"readme-numbers: {len(keys)} numbers and tables match their sources ({names})")
        return 0

    def write(m: re.Match[str]) -> str:
        key = m.group(1)
        if key in TOLERANCE and not stale(m.group(0), values):
            return m.group(0)  # within the run-to-run spread: no churn in the page
        return f"<!--n:{key}-->{values[key]}<!--/n-->"

    def table(m: re.Match[str]) -> str:
        return f"{m.group(1)}\n{values['table_' + m.group(2)]}\n\n{m.group(4)}"

    for path, text in texts.items():
        path.write_text(MARKER.sub(write, TABLE.sub(table, text)))
    for key in sorted(keys - {k for k in keys if k.startswith("table_")}):
        print(f"{key} = {values[key]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
