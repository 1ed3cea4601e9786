"""Shared settings of the fuzz tests (tests/test_fuzz_*.py): a small budget in CI, 100,000
cases per target in `benchmarks/fuzz_targets.py`, both through environment variables.

GRADIENTD_FUZZ_EXAMPLES  cases per target (default 200)
GRADIENTD_FUZZ_SEED      0 (default): derandomized, the same cases every run; otherwise a
                         seed for hypothesis' random generation (benchmark runs)
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

EXAMPLES = int(os.environ.get("GRADIENTD_FUZZ_EXAMPLES", "200"))
SEED = int(os.environ.get("GRADIENTD_FUZZ_SEED", "0"))

FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    database=None,
    derandomize=SEED == 0,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    print_blob=True,
)
