"""The fault matrix's harness (issue #25 item 4): an injected fault is really in the
samples (and in the CAN frames), the scoring counts a known wrong row and nothing else,
a clean run scores 0, and a run from the onset's estimator copy is the run from t = 0.

The matrix itself: scripts/inject-faults.py --matrix (docs/faults.md, "Fault matrix").
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from gradientd.config import load_config
from gradientd.estimation import make_estimator
from gradientd.evaluation import fault_report
from gradientd.evaluation.fault_matrix import (
    UNITS,
    ConfigSpec,
    DriveSpec,
    Rows,
    _clean_run,
    _push,
    brake_switch_variant,
    inject_samples,
    run_unit,
    score,
    settings_for,
    signal_bounds,
)
from gradientd.evaluation.fault_types import (
    FAULT_TYPES,
)
from gradientd.samples import Signal, Status

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "configs" / "sim-xkr-fusion.yaml"
DRIVE = DriveSpec("a_road", duration_s=40.0)


@pytest.fixture(scope="module")
def setup():
    config = load_config(CONFIG)
    drive = DRIVE.build()
    return config, drive, config.signals.samples_from_drive(drive)


def test_the_matrix_covers_four_drives_and_configs_with_and_without_the_accelerometer():
    assert len({d.label for d, _ in UNITS}) >= 4
    assert {c.accel for _, c in UNITS} == {True, False}
    assert {c.path for _, c in UNITS} >= {"configs/sim-xkr-calibrated.yaml",
                                          "configs/sim-xkr-fusion.yaml"}  # fmt: skip


def _of(samples, signal):
    return [s for s in samples if s.signal is signal]


@pytest.mark.parametrize(
    "name",
    [
        "brake_stuck_15bar",
        "wheel_zero",
        "accel_delay_0.5s",
        "gear_up",
        "accel_garbage_valid",
        "speed_kmh_as_mph",
    ],
)
def test_an_injected_fault_is_in_the_samples_and_only_there(setup, name) -> None:
    config, _drive, samples = setup
    fault = FAULT_TYPES[name]
    onset, end = 15.0, 25.0
    out = inject_samples(samples, fault, onset, end, n_gears=config.vehicle.forward_gears,
                         bounds=signal_bounds(config, fault.target))  # fmt: skip
    assert len(out) == len(samples)
    assert [s.t_s for s in out] == [s.t_s for s in samples]
    for a, b in zip(samples, out, strict=True):
        if a.signal is not fault.target or not onset <= a.t_s < end:
            assert a == b
    before = _of(samples, fault.target)
    after = _of(out, fault.target)
    inside = [(a, b) for a, b in zip(before, after, strict=True) if onset <= a.t_s < end]
    assert inside
    if name == "brake_stuck_15bar":
        assert all(b.value == 15.0 for _, b in inside)
    elif name == "wheel_zero":
        assert all(b.values[0] == 0.0 and math.isclose(b.value, sum(b.values) / 4)
                   for _, b in inside)  # fmt: skip
        assert all(b.values[1:] == a.values[1:] for a, b in inside)
    elif name == "accel_delay_0.5s":
        t = np.array([s.t_s for s in before])
        v = np.array([s.value for s in before])
        for _, b in inside[::50]:
            j = np.searchsorted(t, b.t_s - 0.5, side="right") - 1
            assert b.value == v[j]
    elif name == "gear_up":
        assert all(b.value == min(a.value + 1, 5) if a.value >= 1 else b.value == a.value
                   for a, b in inside)  # fmt: skip
        assert any(b.value != a.value for a, b in inside)
    elif name == "accel_garbage_valid":
        vals = np.array([b.value for _, b in inside])
        assert np.all(np.isfinite(vals)) and np.all(np.abs(vals) <= 20.0)  # the DBC's range
        assert np.std(vals) > 5.0
    elif name == "speed_kmh_as_mph":
        assert all(math.isclose(b.value, a.value * 1.609344) for a, b in inside if a.value)


def _rows(t, grade, valid, suspect=None, std=None):
    n = len(t)
    return Rows(np.asarray(t, float), np.asarray(grade, float), np.asarray(valid, bool),
                np.asarray(std if std is not None else np.zeros(n), float),
                np.array(["VALID" if v else "IMPLAUSIBLE_INPUT" for v in valid], object),
                np.array(suspect if suspect is not None else [""] * n, object))  # fmt: skip


def test_scoring_counts_a_known_wrong_row_and_nothing_else() -> None:
    t = np.arange(0.0, 20.0, 0.5)
    truth = np.zeros(t.size)
    clean_grade = np.where(t == 15.0, 1.2, 0.1)  # the clean run 1.2 deg off there
    clean = _rows(t, clean_grade, np.ones(t.size, bool))
    grade = truth + 0.1
    valid = np.ones(t.size, bool)
    grade[(t >= 10.0) & (t < 11.0)] = 5.0  # inside the 1 s window after the onset: not counted
    grade[t == 14.0] = 5.0  # the one wrong-VALID row
    grade[t == 15.0] = 1.5  # > 1 deg from the truth, but 0.3 from the clean run
    valid[t == 16.0] = False  # withdrawn: the detection
    fault = FAULT_TYPES["brake_stuck_15bar"]
    r = score(_rows(t, grade, valid), clean, t, truth, fault, 10.0, 18.0, True,
              drive="d", config="c", method="m", path="samples")  # fmt: skip
    assert (r.wrong_valid, r.max_wrong_deg, r.escaped) == (1, 5.0, True)
    assert r.detect_s == 6.0 and r.detect_status == "IMPLAUSIBLE_INPUT"
    assert r.suspect == "" and r.suspect_ok is False  # detected, nothing named
    # where the clean run was not VALID the truth alone counts
    c2 = _rows(t, clean_grade, t != 14.0)
    r2 = score(_rows(t, grade, valid), c2, t, truth, fault, 10.0, 18.0, True,
               drive="d", config="c", method="m", path="samples")  # fmt: skip
    assert r2.wrong_valid == 1 and r2.detect_s == 6.0
    # a suspect named is a detection, and it is the injected input
    sus = np.where(t >= 12.0, "brake_pressure", "")
    r3 = score(_rows(t, grade, valid, sus), clean, t, truth, fault, 10.0, 18.0, True,
               drive="d", config="c", method="m", path="samples")  # fmt: skip
    assert r3.detect_s == 2.0 and r3.suspect == "brake_pressure" and r3.suspect_ok is True
    # unobservable: escapes only beyond 2 sigma of what was reported
    std = np.where(t == 14.0, 3.0, 0.1)
    r4 = score(_rows(t, grade, valid, std=std), clean, t, truth, fault, 10.0, 18.0, False,
               drive="d", config="c", method="m", path="samples")  # fmt: skip
    assert r4.wrong_valid == 1 and r4.beyond_sigma == 0 and not r4.escaped and not r4.beyond
    # not VALID for an operating condition (a shift): withdrawn, but nothing detected
    rows5 = _rows(t, grade, valid)
    rows5.status[t == 16.0] = "SHIFT_IN_PROGRESS"
    r5 = score(rows5, clean, t, truth, fault, 10.0, 18.0, True,
               drive="d", config="c", method="m", path="samples")  # fmt: skip
    assert (r5.detect_s, r5.withdrawn_s, r5.suspect_ok) == (None, 6.0, None)


def test_a_clean_run_scores_zero_and_the_onset_copy_is_the_same_run(setup) -> None:
    config, drive, samples = setup
    for method in ("mangan2007", "fusion"):
        st = settings_for(config, method)
        i0 = len(samples) // 2
        clean, snaps = _clean_run(make_estimator(config.vehicle, st), samples, [i0])
        again = Rows.from_estimates(_push(copy.deepcopy(snaps[i0]), samples[i0:]))
        t0 = again.t_s[0]
        ref = clean.since(t0)
        assert np.array_equal(again.grade_deg, ref.grade_deg)
        assert np.array_equal(again.status, ref.status)
        r = score(clean, clean, drive.truth.t_s, drive.truth.grade_deg,
                  FAULT_TYPES["torque_frozen"], float(t0), float(t0) + 10.0, True,
                  drive="d", config="c", method=method, path="samples")  # fmt: skip
        assert (r.wrong_valid, r.detect_s, r.withdrawn_s, r.max_dev_deg) == (0, None, None, 0.0)
        assert r.valid_after == r.clean_valid_after > 0


def test_a_unit_runs_and_a_harmful_fault_scores(setup) -> None:
    config, drive, _ = setup
    spec = ConfigSpec("xkr-fus", "configs/sim-xkr-fusion.yaml", True)
    runs = run_unit(
        DRIVE,
        spec,
        config,
        ("fusion",),
        ("accel_stuck_20", "state_mass_1.8x", "cvt_ratio_x2"),
        drive=drive,
    )
    by = {r.fault: r for r in runs}
    assert set(by) == {"accel_stuck_20", "state_mass_1.8x"}  # no CVT ratio on the XKR
    assert by["accel_stuck_20"].max_dev_deg > 1.0  # the fault moved the estimate
    assert by["state_mass_1.8x"].restored is True
    assert "accel_stuck_20" in fault_report.per_fault(runs)
    line = fault_report.summary(runs)[0]
    assert line.startswith("fusion: 2 runs of 2 fault types")


def test_the_brake_switch_variant_maps_the_switch() -> None:
    text = brake_switch_variant((ROOT / "configs" / "sim-xkr-calibrated.yaml").read_text())
    assert "signal: BrakeSwitch" in text and "signal: BrakePressure" not in text
    with pytest.raises(ValueError):
        brake_switch_variant("signals: {}\n")


def test_the_suspect_is_read_from_the_estimate_where_it_exists() -> None:
    e = SimpleNamespace(
        t_s=1.0,
        grade_deg=0.0,
        valid=False,
        grade_std_deg=0.0,
        status=Status.IMPLAUSIBLE_INPUT,
        suspect=Signal.ENGINE_TORQUE,
    )
    old = SimpleNamespace(
        t_s=1.1, grade_deg=1.0, valid=True, grade_std_deg=0.2, status=Status.VALID
    )  # today's Estimate: no suspect field
    rows = Rows.from_estimates([e, old])
    assert list(rows.suspect) == ["engine_torque", ""]
