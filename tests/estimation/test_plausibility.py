"""Cross-signal plausibility (issue #15 item 2) on the project's simulated drives.

Each single-signal fault of gradientd.evaluation.faults is injected into a simulated A-road
drive: with the default checks no VALID estimate is more than 1 deg off because of it; for
each check, the fault it exists for is caught by that check alone and escapes (VALID
estimates > 1 deg off) once it is switched off too. scripts/inject-faults.py runs every
fault on every evaluation and robustness drive.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from gradientd.config import load_config
from gradientd.estimation.plausibility import WheelCheck
from gradientd.evaluation.faults import FAULTS, _stream, run_fault, with_wheel_values
from gradientd.model.plausibility_settings import PlausibilitySettings
from gradientd.sim import build_drive

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "sim-xkr-calibrated.yaml"


@pytest.fixture(scope="module")
def drive_data():
    config = load_config(CONFIG)
    drive = build_drive("a_road", 0, 150.0)
    samples = with_wheel_values(config.signals.samples_from_drive(drive), drive)
    return config, drive, samples, _stream(samples, config, None)


def _with_checks(config, checks):
    pl = dataclasses.replace(config.estimator.plausibility, checks=frozenset(checks))
    estimator = dataclasses.replace(config.estimator, plausibility=pl)
    return dataclasses.replace(config, estimator=estimator)


def _run(drive_data, fault, checks=None):
    config, drive, samples, clean = drive_data
    if checks is not None:
        config = _with_checks(config, checks)
    return run_fault("a_road", fault, config, clean=clean, samples=samples, drive=drive)


@pytest.mark.slow
@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_no_fault_escapes_the_default_checks(drive_data, fault) -> None:
    r = _run(drive_data, fault)
    assert r.escaped == 0, r
    assert r.valid_in_window < 5000  # the window is the drive's middle 30 %


# (check, fault, harmful): harmful faults give VALID estimates > 1 deg off once the check
# is switched off; engine speed 0 makes the converter model take mu = 1 (lock-up), which
# is harmless on this car, so the engine-speed checks are defence in depth there.
@pytest.mark.parametrize(
    ("check", "fault", "harmful"),
    [
        ("wheel_speeds", "wheel_zero", True),
        ("gear_ratio", "gear_first", True),
        ("gear_ratio", "gear_down", True),
        ("gear_ratio", "gear_up", False),
        ("gear_ratio", "turbine_frozen", False),
        ("engine_speed", "engine_zero", False),
        ("converter_ratio", "engine_zero", False),
        ("turbine_speed", "turbine_16000", False),  # nu = 8: coupled, mu = 1
        ("torque_envelope", "torque_3000", True),
    ],
)
def test_each_check_alone_catches_its_fault(drive_data, check, fault, harmful) -> None:
    alone = _run(drive_data, fault, {check})
    assert alone.escaped == 0, alone
    # the check itself fires (switched off, it cannot: this fails)
    assert alone.statuses.get(f"IMPLAUSIBLE_INPUT:{check}", 0) > 0, alone.statuses
    if harmful:
        config, drive, samples, clean = drive_data
        config = _with_checks(config, set())
        # issue #27's envelopes (full load, the prediction jumping, a converter state its
        # learned capacity does not know) are a second line against a torque read far
        # too high: off too, to show what the check alone stops
        env = dataclasses.replace(
            config.estimator.envelope,
            max_torque_share=0.0,
            max_accel_change_mps2=0.0,
            converter_states=False,
        )
        config = dataclasses.replace(
            config, estimator=dataclasses.replace(config.estimator, envelope=env)
        )
        off = run_fault("a_road", fault, config, clean=clean, samples=samples, drive=drive)
        assert off.escaped > 0, off  # no check: the fault gives wrong VALID estimates


def test_clean_drive_has_no_implausible_estimate(drive_data) -> None:
    _, _, _, clean = drive_data
    assert not any(str(x).startswith("IMPLAUSIBLE_INPUT") for x in clean["label"])


def test_wheel_check_median_outlier_and_frozen() -> None:
    wc = WheelCheck(PlausibilitySettings())
    assert wc.step(0.0, (20.0, 20.2, 19.9, 20.1), 20.05) == (pytest.approx(20.05), True)
    v, ok = wc.step(0.02, (0.0, 20.2, 19.9, 20.1), 15.05)  # one sensor at 0: dropped ...
    assert not ok and v == pytest.approx(20.0)  # ... the step it makes restarts the filter
    assert wc.step(0.04, (0.0, 20.2, 19.9, 20.1), 15.05) == (pytest.approx(20.0), True)
    assert wc.step(0.06, (0.0, 0.0, 19.9, 20.1), 10.0)[1] is False  # two: implausible
    assert WheelCheck(PlausibilitySettings()).step(0.0, (10.0, 20.0), 15.0)[1] is False
    frozen = WheelCheck(PlausibilitySettings())
    for k in range(20):  # the car accelerates 0.1 m/s per sample, one wheel stuck at 20
        v = 20.0 + 0.1 * k
        frozen.step(0.02 * k, (v, v + 0.05, 20.0, v - 0.05), v)
    # as the car comes back to 20 m/s the stuck wheel sits among the middle ones
    assert frozen.step(0.5, (20.0, 20.05, 20.0, 19.95), 20.0)[1] is False
