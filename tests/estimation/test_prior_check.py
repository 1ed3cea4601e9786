"""Tests for gradientd.estimation.prior_check: a restored learned state is a prior, not a truth."""

from __future__ import annotations

import numpy as np
import pytest
from accel_synth import accel_samples, merged
from est_synth import synth_drive, truth_at
from test_fusion import FUSION, LOADED, OFFSET
from test_robust import VEHICLE, gentle_road, step_target

from gradientd.estimation import make_estimator
from gradientd.estimation.prior_check import (
    FLOOR,
    PriorCheck,
    PriorCheckSettings,
    floored,
    restore_checked,
)

CHECK = PriorCheckSettings(check_s=120.0, z_max=4.0)


@pytest.fixture(scope="module")
def drives():
    """Two drives of the same loaded car: the first one's state restored for the second."""
    out = []
    for seed in (5, 6):
        d = synth_drive(
            LOADED, duration_s=240.0, seed=seed, target=step_target, grade_deg=gentle_road,
            torque_noise_nm=1.0,
        )  # fmt: skip
        out.append((d, merged(d.samples, accel_samples(d, seed=seed, offset_mps2=OFFSET,
                                                        delay_s=0.03))))  # fmt: skip
    return out


@pytest.fixture(scope="module")
def learned(drives):
    est = make_estimator(VEHICLE, FUSION)
    for s in drives[0][1]:
        est.push(s)
    return est.method.learned()


def run(samples, values=None, settings=CHECK):
    est = make_estimator(VEHICLE, FUSION)
    drops: list[str] = []
    check = None
    if values is not None:
        check = restore_checked(est, values, reset_load=False, settings=settings,
                                on_drop=drops.append)  # fmt: skip
    out = [e for s in samples if (e := est.push(s)) is not None]
    return est, out, check, drops


def wrong_valid_rows(out, truth, after_s=-np.inf):
    t = np.array([e.t_s for e in out])
    g = np.array([e.grade_deg for e in out])
    valid = np.array([e.valid for e in out])
    err = np.abs(g - truth_at(truth, t, "grade_deg"))
    return int(np.sum(valid & (err > 1.0) & (t > after_s)))


@pytest.mark.slow
def test_the_state_the_car_learned_is_confirmed_and_kept(drives, learned) -> None:
    drive, samples = drives[1]
    est, out, check, drops = run(samples, learned)
    assert drops == [] and check is not None and check.verdict == "confirmed"
    assert check.driving_s >= CHECK.check_s
    # the check is over: the Estimator runs the restored method alone again
    assert not isinstance(est.method, PriorCheck)
    assert wrong_valid_rows(out, drive.truth) == 0
    # and the mass it kept is the loaded car's from the first row on
    first = next(e for e in out if e.valid)
    assert abs(first.mass_kg / LOADED.mass_kg - 1.0) < 0.03


@pytest.mark.slow
@pytest.mark.parametrize(
    ("key", "change"),
    [("accel_offset_mps2", 0.3), ("mass_ratio", 1.8), ("mass_ratio", 0.6)],
)
def test_a_state_the_drive_contradicts_is_dropped(drives, learned, key, change) -> None:
    drive, samples = drives[1]
    bad = dict(learned)
    if key == "mass_ratio":
        bad[key] = learned[key] * change
    else:
        bad[key] = learned[key] + change
    est, out, check, drops = run(samples, bad)
    assert check is not None and check.verdict == "dropped"
    assert len(drops) == 1 and drops[0].startswith(key)
    assert not isinstance(est.method, PriorCheck)
    # carried on from the fresh start, which saw the whole drive: what it ends with is the
    # loaded car's, not the state's
    end = est.method.learned()
    assert abs(end["mass_ratio"] * VEHICLE.mass_kg / LOADED.mass_kg - 1.0) < 0.05
    assert abs(end["accel_offset_mps2"] - OFFSET) < 0.02
    # the wrong state is used until the drive contradicts it, never after
    unchecked = run(samples, bad, PriorCheckSettings(check_s=0.0))[1]
    assert wrong_valid_rows(out, drive.truth) < wrong_valid_rows(unchecked, drive.truth)


@pytest.mark.slow
def test_an_offset_far_outside_the_prior_is_dropped_at_the_first_row(drives, learned) -> None:
    drive, samples = drives[1]
    bad = dict(learned, accel_offset_mps2=learned["accel_offset_mps2"] + 0.3)
    _, out, check, drops = run(samples, bad)
    assert check is not None and check.verdict == "dropped"
    # at the first row: by the drive's disagreement, or (the offset's prior one-sigma at a
    # cold start being at least accel_offset_floor_std_mps2, issue #27, above the state's)
    # as a value further from the config's than learning moves it
    assert "after 0 s of driving" in drops[0] or "than learning moves it" in drops[0]
    assert len(out) > 0 and check.driving_s == 0.0
    # as a start without any state (its first seconds' transient), no worse
    _, fresh_out, _, _ = run(samples)
    assert wrong_valid_rows(out, drive.truth) <= wrong_valid_rows(fresh_out, drive.truth)


@pytest.mark.slow
def test_check_s_zero_restores_without_a_check(drives, learned) -> None:
    est, _, check, drops = run(drives[1][1][:200], learned, PriorCheckSettings(check_s=0.0))
    assert check is None and drops == []
    assert not isinstance(est.method, PriorCheck)


def test_variances_are_floored() -> None:
    m = VEHICLE.mass_kg
    values = {"accel_offset_mps2": 0.1, "accel_offset_var": 0.0, "mass_ratio": 1.0,
              "mass_var_kg2": 1e-6, "bias_mps2": 0.0, "bias_var": 1.0}  # fmt: skip
    out = floored(values, m)
    assert out["accel_offset_var"] == pytest.approx(FLOOR["accel_offset_mps2"][1] ** 2)
    assert out["mass_var_kg2"] == pytest.approx((FLOOR["mass_ratio"][1] * m) ** 2)
    assert out["bias_var"] == 1.0  # above its floor: kept
    assert values["accel_offset_var"] == 0.0  # the caller's values untouched


@pytest.mark.slow
def test_the_check_stands_in_for_the_method(drives, learned) -> None:
    """While checking, what the daemon asks of the method (learned, restore, its filter)
    is the restored method's."""
    est = make_estimator(VEHICLE, FUSION)
    restore_checked(est, learned, reset_load=False, settings=CHECK)
    assert isinstance(est.method, PriorCheck)
    assert est.method.learned()["mass_ratio"] == pytest.approx(learned["mass_ratio"])
    assert est.method.kalman is est.method.active.kalman
    est.reset()
    assert not isinstance(est.method, PriorCheck)
