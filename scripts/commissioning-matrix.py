#!/usr/bin/env python3
"""The mis-mapping matrix of issue #26: each deliberately mis-mapped config of
tests/commissioning/mismaps.py checked with `gradientd check-config --log` on a simulated
recording of the car's bus, and its `--write-config` output replayed.

  .venv/bin/python scripts/commissioning-matrix.py [--markdown]

Per fault: the finding check-config names (check and the start of its line), the wrong
config's replay against the right config's (mean |grade difference| where both are valid,
and its valid estimates as a share of the right config's), and the corrected config's. The
test (tests/commissioning/test_mismapped.py) asserts the corrected one within 0.05 deg
with >= 99 % of the valid estimates.
"""

from __future__ import annotations

import argparse
import io
import sys
import tempfile
from contextlib import redirect_stdout
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from gradientd.commands.cli import main as gradientd  # noqa: E402
from gradientd.config import load_config, parse_config  # noqa: E402
from tests.commissioning.mismaps import MISMAPS, compare, estimates, write_case  # noqa: E402


def _deg(mae: float, valid: float) -> str:
    if mae == float("inf"):
        return f"no valid estimate in common ({100 * valid:.0f} % valid)"
    return f"{mae:.3f} deg ({100 * valid:.0f} % valid)"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--markdown", action="store_true", help="a markdown table")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for i, m in enumerate(MISMAPS):
            case = write_case(m, Path(folder) / str(i))
            out = case.wrong.with_name("fixed.yaml")
            buf = io.StringIO()
            with redirect_stdout(buf):
                code = gradientd(["check-config", str(case.wrong), "--log", str(case.log), "-q",
                                  "--write-config", str(out)])  # fmt: skip
            lines = [x.strip() for x in buf.getvalue().splitlines()]
            check, words = m.expect
            hit = next((x for x in lines if x.startswith(f"{check}: ") and words in x), "MISSING")
            right = estimates(case.log, load_config(case.right))
            wrong = compare(right, estimates(case.log, load_config(case.wrong)))
            fixed = (compare(right, estimates(case.log, parse_config(out.read_text(), out)))
                     if out.exists() else (float("nan"), 0.0))  # fmt: skip
            finding, _, fix = hit.partition("; fix: ")
            rows.append((m.name, code, finding, fix, _deg(*wrong), _deg(*fixed)))
    if args.markdown:
        print("| fault | exit | finding | fix | wrong config vs right | corrected vs right |")
        print("|---|---|---|---|---|---|")
        for r in rows:
            print("| " + " | ".join(str(x).replace("|", "\\|") for x in r) + " |")
    else:
        for name, code, finding, fix, wrong_s, fixed_s in rows:
            print(f"{name} (exit {code})\n  finding: {finding}\n  fix: {fix}\n"
                  f"  wrong: {wrong_s}; corrected: {fixed_s}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
