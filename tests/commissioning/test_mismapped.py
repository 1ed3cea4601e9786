"""Deliberately mis-mapped configs of a real car (tests/commissioning/mismaps.py), each
checked by `gradientd check-config --log` on a recording of the car's bus: the fault and
its fix are named, and the config `--write-config` writes replays the recording within
0.05 deg (mean |difference| of the valid estimates) of the right config, with as many
valid estimates. The right config itself gives no finding on the same recording."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from gradientd.commands.cli import main
from gradientd.config import load_config, parse_config

from .mismaps import MAE_LIMIT_DEG, MISMAPS, Case, Mismap, compare, estimates, write_case

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these

_right: dict[Path, Any] = {}


def _right_estimates(case: Case) -> dict[float, float]:
    if case.log not in _right:
        _right[case.log] = estimates(case.log, load_config(case.right))
    return _right[case.log]


@pytest.mark.parametrize("mismap", MISMAPS, ids=[m.name for m in MISMAPS])
def test_check_config_log_names_the_fault_and_the_fix_replays_as_the_right_config(
    mismap: Mismap, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    case = write_case(mismap, tmp_path)
    out = tmp_path / "fixed.yaml"
    code = main(["check-config", str(case.wrong), "--log", str(case.log), "-q",
                 "--write-config", str(out)])  # fmt: skip
    printed = capsys.readouterr().out
    assert code == 65, printed
    findings = [line.strip() for line in printed.splitlines() if line.startswith("  ")
                and not line.strip().startswith("note:")]  # fmt: skip
    check, words = mismap.expect
    hits = [f for f in findings if f.startswith(f"{check}: ") and words in f]
    assert hits, "\n".join(findings)
    assert all("; fix: " in f for f in findings)
    assert "the corrected config, checked on the same recording: no findings" in printed
    fixed = parse_config(out.read_text(), out)
    mae, valid = compare(_right_estimates(case), estimates(case.log, fixed))
    assert mae <= MAE_LIMIT_DEG and valid >= 0.99, (mae, valid)


def test_the_right_configs_give_no_finding(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    """Every bus the matrix records, checked with its own right config: exit 0."""
    seen: set[str] = set()
    for mismap in MISMAPS:
        key = repr(mismap.bus)
        if key in seen:
            continue
        seen.add(key)
        case = write_case(mismap, tmp_path / str(len(seen)))
        code = main(["check-config", str(case.right), "--log", str(case.log), "-q"])
        printed = capsys.readouterr().out
        assert code == 0, (mismap.name, printed)
        assert "findings: 0 (the mapping fits)" in printed
