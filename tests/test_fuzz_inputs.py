"""Fuzzing config files and CAN logs (issue #15 "Must show"): no traceback, no case over
1 s. CI runs tests/fuzzing.py's small budget; `benchmarks/fuzz_campaign.py` runs >= 100,000
cases per target and prints the counts, the slowest case and the peak RSS growth."""

from __future__ import annotations

import fuzz_inputs
import pytest
from fuzzing import FUZZ
from hypothesis import given

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these


@FUZZ
@given(fuzz_inputs.config_texts)
def test_fuzz_config_files(text: str) -> None:
    fuzz_inputs.check_config_text(text)


@FUZZ
@given(fuzz_inputs.log_files)
def test_fuzz_log_files(case: tuple[str, bytes]) -> None:
    fuzz_inputs.check_log_file(case)
