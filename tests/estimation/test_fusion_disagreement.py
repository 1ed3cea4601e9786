"""Fusion while its two views part (issue #25): neither is believed before the latch.

A brake pressure stuck on enters the force balance once its step has settled (the brake
gate), ~2 m/s^2 off the kinematic side. Until the disagreement has lasted
disagreement_min_s the fused output used to follow it, VALID and ~10-14 deg off; now the
grade from before they parted is held, else nothing is VALID.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gradientd.config import load_config
from gradientd.estimation import make_estimator
from gradientd.samples import Estimate, Sample, Signal
from gradientd.sim import build_drive

FUSION = Path(__file__).resolve().parents[2] / "configs" / "sim-xkr-fusion.yaml"
WRONG_DEG = 1.0  # the fault matrix's: off the truth and the clean run by more than this


@pytest.fixture(scope="module")
def drive():
    config = load_config(FUSION)
    drive = build_drive("a_road", 0, 120.0)
    samples = config.signals.samples_from_drive(drive)
    return config, drive, samples, _run(config, samples)


def _run(config, samples: list[Sample]) -> list[Estimate]:
    est = make_estimator(config.vehicle, config.estimator)
    return [e for e in (est.push(s) for s in samples) if e is not None]


# onsets at which the fused output went wrong before (VALID rows ~10 deg off from 1 s;
# of 25, 30, 35, 45, 50 and 90 s none did)
@pytest.mark.parametrize("onset_s", [40.0, 55.0, 70.0, 75.0])
def test_a_brake_stuck_on_is_not_fused_before_the_latch(drive, onset_s) -> None:
    config, sim, samples, clean = drive
    stuck = [
        Sample(s.t_s, s.signal, 15.0) if s.signal is Signal.BRAKE_PRESSURE and s.t_s >= onset_s
        else s
        for s in samples
    ]  # fmt: skip
    out = _run(config, stuck)
    clean_by_t = {e.t_s: e.grade_deg for e in clean if e.valid}
    truth = np.interp([e.t_s for e in out], sim.truth.t_s, sim.truth.grade_deg)
    after = [(e, g) for e, g in zip(out, truth, strict=True) if e.t_s >= onset_s + 1.0 and e.valid]
    assert after, "the kinematic side still answers with the brake stuck on"
    wrong = [
        (round(e.t_s - onset_s, 2), round(e.grade_deg, 2), round(g, 2))
        for e, g in after
        if abs(e.grade_deg - g) > WRONG_DEG
        and abs(e.grade_deg - clean_by_t.get(e.t_s, g)) > WRONG_DEG
    ]
    assert wrong == []
