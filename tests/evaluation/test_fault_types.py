"""The fault types of the fault matrix (issue #25 item 4): enough of them on every input,
onsets inside the drive, and each transform doing what its name says."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gradientd.evaluation.fault_types import (
    FAULT_TYPES,
    Channel,
    apply_fault,
    fault_window,
    faulty_state,
)
from gradientd.samples import Signal


def test_the_matrix_is_as_big_as_the_issue_asks() -> None:
    assert len(FAULT_TYPES) >= 25
    targets = {f.target for f in FAULT_TYPES.values()}
    assert targets >= {Signal.VEHICLE_SPEED, Signal.ENGINE_TORQUE, Signal.GEAR,
                       Signal.BRAKE_PRESSURE, Signal.BRAKE_SWITCH, Signal.ENGINE_SPEED,
                       Signal.TURBINE_SPEED, Signal.LONGITUDINAL_ACCEL, Signal.GEAR_RATIO,
                       None}  # fmt: skip
    for f in FAULT_TYPES.values():
        assert 0.0 < f.onset_frac < 1.0 and f.duration_s > 0.0  # inside the drive
        assert f.with_accel.reason and (f.without_accel is None or f.without_accel.reason)


def test_transforms_on_a_channel() -> None:
    t = np.arange(0.0, 10.0, 0.5)
    ch = Channel(t, np.arange(t.size, dtype=float))
    frozen = apply_fault(FAULT_TYPES["torque_frozen"], ch, 2.0, 4.0)
    assert list(frozen.value[4:8]) == [4.0] * 4 and frozen.value[8] == 8.0
    drift = apply_fault(FAULT_TYPES["torque_drift"], ch, 2.0, 4.0)
    assert np.allclose(drift.value[4:8] - ch.value[4:8], [0.0, 0.5, 1.0, 1.5])
    sat = apply_fault(FAULT_TYPES["accel_saturated_1.5"], ch, 0.0, 100.0)
    assert sat.value.max() == 1.5
    a = apply_fault(FAULT_TYPES["accel_noise_burst"], ch, 2.0, 4.0, seed=3)
    b = apply_fault(FAULT_TYPES["accel_noise_burst"], ch, 2.0, 4.0, seed=3)
    assert np.array_equal(a.value, b.value) and not np.array_equal(a.value, ch.value)
    with pytest.raises(ValueError):
        apply_fault(FAULT_TYPES["state_mass_1.8x"], ch, 2.0, 4.0)


def test_the_onset_is_inside_the_drive_while_moving() -> None:
    t = np.arange(0.0, 100.0, 0.01)
    speed = np.where((t > 40.0) & (t < 90.0), 15.0, 2.0)
    onset, end = fault_window(FAULT_TYPES["brake_zero"], t, speed)
    assert 40.0 < onset < 40.1 and end == onset + 120.0


def test_state_faults_make_the_learned_state_plausibly_wrong() -> None:
    learned = {"accel_offset_mps2": 0.08, "accel_offset_var": 1e-6, "mass_ratio": 1.0,
               "fallback_mass_ratio": 1.02}  # fmt: skip
    fresh = {"accel_offset_var": 1e-4}
    off = faulty_state(FAULT_TYPES["state_accel_offset_0.3"], learned, fresh=fresh)
    assert math.isclose(off["accel_offset_mps2"], 0.38) and off["accel_offset_var"] == 1e-4
    heavy = faulty_state(FAULT_TYPES["state_mass_1.8x"], learned, fresh=fresh)
    assert heavy["mass_ratio"] == 1.8 and math.isclose(heavy["fallback_mass_ratio"], 1.836)
    other = faulty_state(FAULT_TYPES["state_other_car"], learned, fresh=fresh,
                         donor={"mass_ratio": 1.2})  # fmt: skip
    assert other == {"mass_ratio": 1.2}
