"""How many processes plain `pytest` uses (pytest-xdist's `-n auto`, pyproject addopts).

Both cores for the fast loop, but one process for the hardware-in-the-loop tests (run
inside scripts/vcan-run, which sets VCAN_RUN, or selected with `-m hil`): they share one
vcan bus, and their bounds are the daemon's own timing. At most 4 workers: each collects
the whole suite (~6 s) before it runs any test.
"""

from __future__ import annotations

import os

import pytest

MAX_WORKERS = 4


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    markexpr = str(config.getoption("markexpr", "") or "")
    if os.environ.get("VCAN_RUN") or ("hil" in markexpr and "not hil" not in markexpr):
        return 0
    return max(1, min(MAX_WORKERS, os.cpu_count() or 1))
