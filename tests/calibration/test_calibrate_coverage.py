"""Tests for gradientd.calibration.coverage: the warnings say what the calibration data missed."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from gradientd.calibration.coverage import (
    LOCKED_SLIP_RPM,
    Coverage,
    GearRange,
    coverage_warnings,
    gear_span_mps,
    operating_range,
)
from gradientd.estimation import FrontBatch
from gradientd.model.params import parse_vehicle
from gradientd.samples import Status
from gradientd.validate import parse_yaml

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "jaguar-xkr.yaml"
VEHICLE = parse_vehicle(parse_yaml(CONFIG.read_text(), CONFIG).section("vehicle"))


def gear_range(gear: int, v: tuple[float, float], tq=(0.0, 200.0), locked=0, n=2000):
    rng = np.random.default_rng(gear)
    speeds = rng.uniform(*v, n)
    torques = rng.uniform(*tq, n)
    return GearRange(gear, n, v, tq, locked, speeds, torques)


def coverage(seen, usage=None, **kw) -> Coverage:
    args = dict(
        vehicle=VEHICLE,
        seen=seen,
        usage=usage,
        has_coastdown=True,
        has_braking=True,
        has_reference=True,
        lockup_checkable=False,
    )
    return Coverage(**(args | kw))


def full(**over):
    """Every gear over 8-38 m/s: every speed band, and each gear's span of ordinary
    driving (coverage.gear_span_mps) too."""
    out = {g: gear_range(g, (8.0, 38.0), locked=100) for g in range(1, 6)}
    return out | over


def test_complete_data_give_no_warning() -> None:
    assert coverage_warnings(coverage(full(), full(), lockup_checkable=True)) == []


def test_a_gear_seen_only_in_part_of_its_speed_range_is_named() -> None:
    seen = full()
    seen[5] = gear_range(5, (18.0, 26.0))
    usage = full()
    usage[5] = gear_range(5, (12.0, 33.0))
    warnings = coverage_warnings(coverage(seen, usage))
    assert len(warnings) == 2
    assert "gear 5 seen only at 18.0-26.0 m/s" in warnings[0]
    assert "12.0-33.0 m/s in the usage drives" in warnings[0]
    # and, usage drives or not, the part of 5th gear's ordinary span not seen
    assert warnings[1].startswith("gear 5 driven at 18.0-26.0 m/s in the calibration "
                                  "drives, not at 26.0-36.0 m/s")  # fmt: skip


def test_a_torque_range_not_seen_is_named() -> None:
    seen = full()
    seen[3] = gear_range(3, (8.0, 38.0), tq=(0.0, 120.0))
    usage = full()
    usage[3] = gear_range(3, (8.0, 38.0), tq=(-50.0, 400.0))
    (w,) = coverage_warnings(coverage(seen, usage))
    assert w.startswith("gear 3 seen only at 0..120 N*m engine torque")


def test_a_gear_never_seen_is_named_with_or_without_usage_drives() -> None:
    seen = full()
    del seen[1]
    (w,) = coverage_warnings(coverage(seen))
    assert w == "gear 1 never seen in the calibration drives: its values are priors"
    usage = full()
    (w,) = coverage_warnings(coverage(seen, usage))
    assert "gear 1 never seen" in w and "% of the usage drives' estimates" in w
    # a gear nobody drives in is not worth a warning when usage drives say so
    del usage[1]
    assert coverage_warnings(coverage(seen, usage)) == []


def test_lockup_never_seen_and_missing_tests() -> None:
    seen = {g: gear_range(g, (8.0, 38.0), locked=0) for g in range(1, 6)}
    (w,) = coverage_warnings(coverage(seen, lockup_checkable=True))
    assert w.startswith("lock-up never seen")
    # without a converter slip on the bus, nothing can be said about lock-up
    assert coverage_warnings(coverage(seen, lockup_checkable=False)) == []
    seen[3] = gear_range(3, (8.0, 38.0), locked=500)
    (w,) = coverage_warnings(coverage(seen, full(), lockup_checkable=True))
    assert w.startswith("lock-up never seen in gear 1, 2, 4, 5")
    w = coverage_warnings(
        coverage(full(), has_coastdown=False, has_braking=False, has_reference=False)
    )
    assert [x.split(":")[0] for x in w] == [
        "no coastdown runs",
        "no braking runs",
        "no drive on a known gradient (--level, --drive)",
    ]


def test_usage_faster_than_the_coastdowns() -> None:
    (w,) = coverage_warnings(coverage(full(), coastdown_max_mps=25.0, usage_max_mps=36.0))
    assert "coastdown runs reach 25 m/s, the usage drives 36 m/s" in w
    assert coverage_warnings(coverage(full(), coastdown_max_mps=35.0, usage_max_mps=36.0)) == []


def test_operating_range_counts_valid_rows_by_gear() -> None:
    n = 1000
    gear = np.where(np.arange(n) < 600, 2, 4)
    status = np.where(np.arange(n) % 10 == 0, int(Status.SHIFT_IN_PROGRESS), int(Status.VALID))
    speed = np.linspace(5.0, 25.0, n)
    slip = np.where(np.arange(n) % 2 == 0, 0.0, 3 * LOCKED_SLIP_RPM)
    z = np.zeros(n)
    front = FrontBatch(
        z, z, status == int(Status.VALID), status, speed, z, z, gear,
        torque_nm=np.full(n, 150.0), slip_rpm=slip,
    )  # fmt: skip
    out = operating_range([front], VEHICLE)
    assert set(out) == {2, 4}
    assert out[2].rows == 540 and out[4].rows == 360
    assert out[2].speed_mps[0] >= 5.0 and out[2].speed_mps[1] <= speed[599]
    assert out[4].locked_rows == 160  # even rows, not the shifting tenth
    assert out[2].torque_nm == (150.0, 150.0)


def test_the_speeds_a_gear_is_driven_at_but_was_not_seen_at() -> None:
    # 3rd gear of the XKR runs 1200-3000 rpm at 9.8-24.4 m/s; seen at 10-15 only
    assert gear_span_mps(VEHICLE, 3, 8.0) == pytest.approx((9.757, 24.392), abs=0.01)
    assert gear_span_mps(VEHICLE, 5, 8.0) == pytest.approx((16.575, 36.0), abs=0.01)
    seen = full()
    seen[3] = gear_range(3, (10.0, 15.0))
    (w,) = coverage_warnings(coverage(seen))
    assert w.startswith("gear 3 driven at 10.0-15.0 m/s in the calibration drives, not "
                        "at 15.0-24.4 m/s where it is driven")  # fmt: skip
    c = coverage(seen)
    assert c.gear_gaps() == {3: [(15.0, pytest.approx(24.392, abs=0.01))]}
    assert c.as_dict()["not_spanned"]["gears"] == {"3": [[15.0, c.gear_gaps()[3][0][1]]]}


def test_speed_bands_the_drives_did_not_span() -> None:
    seen = {g: gear_range(g, (8.0, 20.0)) for g in range(1, 6)}
    w = coverage_warnings(coverage(seen))
    assert w[-1].startswith("speeds not spanned by the calibration drives: 20-35 m/s")
    assert any(x.startswith("gear 5 driven at 8.0-20.0 m/s") for x in w)
    # faster usage drives widen what is asked for
    assert coverage(seen, usage_max_mps=44.0).band_gaps()[-1] == (40.0, 44.0)


def test_resistance_and_brakes_from_gnss_drives() -> None:
    c = coverage(full(), has_coastdown=False, has_braking=False, resistance_from_gnss=True,
                 brake_from_gnss_std=5.0)  # fmt: skip
    (w,) = coverage_warnings(c)
    assert w.startswith("no coastdown runs: A, B, C fitted on the ordinary drives")
    c = dataclasses.replace(c, brake_from_gnss_std=40.0)  # of 253 N/bar: little braking
    assert coverage_warnings(c)[1].startswith("little braking on the ordinary drives: kb "
                                              "known to +/- 40 N/bar")  # fmt: skip
