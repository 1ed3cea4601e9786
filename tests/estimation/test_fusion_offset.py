"""The fusion method learns the accelerometer's offset while driving (issue #27 item 2).

A simulated country drive with the GNSS receiver on the bus, streamed through the fusion
method twice: the config as calibrated, and its accel_offset_mps2 wrong by 0.05 m/s^2
(0.3 deg). Within five minutes the wrong one has learned the offset the right one has,
to 0.01 m/s^2, and its estimates no longer differ by a bias. scripts/offset-learning.py
runs the same on more drives and seeds (docs/accuracy.md).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from gradientd.config import load_config
from gradientd.estimation import make_estimator
from gradientd.samples import Signal
from gradientd.sim import build_drive

pytestmark = pytest.mark.slow  # two whole drives: the fast loop (plain `pytest`) skips it

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "sim-xkr-fusion.yaml"


def _run(samples, vehicle, settings):
    est = make_estimator(vehicle, settings)
    rows = []
    for s in samples:
        e = est.push(s)
        if e is not None:
            rows.append((e.t_s, e.grade_deg, e.valid, est.method.accel_offset_mps2))
    return np.array(rows, dtype=float)


@pytest.fixture(scope="module")
def runs():
    cfg = load_config(CONFIG)
    assert Signal.ALTITUDE in cfg.estimator.mapped_signals
    samples = cfg.signals.samples_from_drive(build_drive("country", 0, 300.0))
    opt = cfg.estimator.options
    wrong = dataclasses.replace(
        cfg.estimator,
        options=dataclasses.replace(opt, accel_offset_mps2=opt.accel_offset_mps2 + 0.05),
    )
    return _run(samples, cfg.vehicle, cfg.estimator), _run(samples, cfg.vehicle, wrong)


def test_an_offset_wrong_by_005_is_learned_within_five_minutes(runs) -> None:
    right, bad = runs
    ref = right[-1, 3]
    assert abs(bad[0, 3] - ref) > 0.03  # it did start wrong
    assert abs(bad[-1, 3] - ref) < 0.01
    late = bad[:, 0] >= bad[-1, 0] - 60.0
    both = late & (bad[:, 2] > 0.5) & (right[:, 2] > 0.5)
    assert both.sum() > 1000
    assert abs(np.mean(bad[both, 1] - right[both, 1])) < 0.05
