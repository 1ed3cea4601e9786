"""Tests for gradientd.calibration.gnss_fit: the paper's model fitted against a GNSS
gradient with the same smoothing on both sides recovers what went into synthetic drives
made with the model (tests/est_synth.py) on a hilly road, through a receiver's realistic
altitude error; compared row by row against the same GNSS gradient it does not."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from est_synth import synth_drive

from gradientd.calibration import gnss_fit
from gradientd.calibration.gnss import GnssFixes, grade_profile
from gradientd.calibration.paper import eta_residuals, fit_eta, previous_eta
from gradientd.estimation import front_end_batch
from gradientd.model.params import parse_estimator, parse_vehicle
from gradientd.samples import Gear, Signal
from gradientd.validate import parse_yaml

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "jaguar-xkr.yaml"
_root = parse_yaml(CONFIG.read_text(), CONFIG)
VEHICLE = parse_vehicle(_root.section("vehicle"))
SETTINGS = dataclasses.replace(
    parse_estimator(_root.section("estimator", None), VEHICLE),
    mapped_signals=frozenset(
        {Signal.VEHICLE_SPEED, Signal.ENGINE_TORQUE, Signal.GEAR, Signal.BRAKE_PRESSURE}
    ),
    model="coastdown",
)
SHIFTING = int(Gear.SHIFTING)
TRUE_ETA = (0.12, 0.09, 0.06, 0.045, 0.035)  # forward gears 1..5, as test_calibrate's
TRUE = {**dict(enumerate(TRUE_ETA, start=1)), SHIFTING: 0.2}


def with_eta(vehicle, eta=TRUE_ETA, shifting=0.2, reverse=0.1):
    return dataclasses.replace(
        vehicle, eta_mps2=eta, eta_shifting_mps2=shifting, eta_reverse_mps2=reverse
    )


def gauss_markov(rng: np.random.Generator, n: int, sigma: float, tau_s: float, dt: float):
    rho = math.exp(-dt / tau_s)
    x = np.empty(n)
    x[0] = rng.normal(0.0, sigma)
    w = rng.standard_normal(n) * sigma * math.sqrt(1.0 - rho * rho)
    for i in range(1, n):
        x[i] = rho * x[i - 1] + w[i]
    return x


def hills(s: float) -> float:
    """Hills of 4 deg over 900 m with 2 deg crests and sags every 160 m: much of it
    shorter than the GNSS slope's 100 m window."""
    return 4.0 * math.sin(2 * math.pi * s / 900.0) + 2.0 * math.sin(2 * math.pi * s / 160.0)


def gnss_of(d, seed: int, alt_sigma_m: float = 4.0) -> GnssFixes:
    """A receiver's fixes at 10 Hz: the true altitude (the integral of sin(grade) over the
    road) with a 150 s wandering error and white noise, on a straight road north."""
    rng = np.random.default_rng(seed)
    t, v = d.truth.t_s, d.truth.speed_mps
    s = np.concatenate(([0.0], np.cumsum(v[1:] * np.diff(t))))
    h = np.concatenate(([0.0], np.cumsum(np.sin(np.radians(d.truth.grade_deg[1:])) * v[1:]
                                         * np.diff(t))))  # fmt: skip
    tf = np.arange(0.0, t[-1], 0.1)
    n = len(tf)
    alt = 50.0 + np.interp(tf, t, h) + gauss_markov(rng, n, alt_sigma_m, 150.0, 0.1)
    alt = alt + rng.normal(0.0, 0.8 if alt_sigma_m else 0.0, n)
    lat = 52.0 + np.degrees(np.interp(tf, t, s) / 6_375_000.0)
    return GnssFixes(tf, lat, np.full(n, -1.0), alt, np.ones(n))


@pytest.fixture(scope="module")
def drives():
    """Four drives of 5 minutes, 20 km, on the hills; a receiver's realistic altitude."""
    truth = with_eta(VEHICLE)
    out = []
    for seed in range(4):
        d = synth_drive(truth, duration_s=300.0, seed=seed, v0_mps=9.0, grade_deg=hills,
                        target=lambda t: 15.0 + 9.0 * math.sin(2 * math.pi * t / 70.0),
                        torque_noise_nm=3.0, shift_s=0.4, dt_s=0.002)  # fmt: skip
        out.append((d, gnss_of(d, 100 + seed)))
    return out


@pytest.fixture(scope="module")
def exact(drives):
    """The same drives with the true altitude (no receiver error)."""
    return [(d, gnss_of(d, 0, 0.0)) for d, _ in drives]


def _speed(d):
    rows = [(s.t_s, s.value) for s in d.samples if s.signal is Signal.VEHICLE_SPEED]
    t, v = np.array(rows).T
    return t, v


def _eta_fits(drives):
    """(the fit with the same smoothing, the median row by row) against the GNSS."""
    zero = with_eta(VEHICLE, (0.0,) * 5, 0.0, 0.0)
    lag = SETTINGS.filter.window_s / 2.0
    parts, pointwise = [], []
    for d, fixes in drives:
        t, v = _speed(d)
        prof = grade_profile(fixes, t, v)
        front = front_end_batch(d.samples, zero, SETTINGS)
        parts.append(gnss_fit.paper_bins(front, prof, zero, lag, 8.0))
        ref = prof.grade_deg_at(gnss_fit.row_distance(front, prof, lag))
        pointwise.append(eta_residuals(front, ref, window_s=SETTINGS.filter.window_s))
    fit = gnss_fit.fit_paper_gnss(gnss_fit.PaperBins.concat(parts), previous_eta(VEHICLE), fit=())
    rows = fit_eta(np.concatenate([g for g, _ in pointwise]),
                   np.concatenate([r for _, r in pointwise]), previous_eta(VEHICLE))  # fmt: skip
    return fit, rows


def test_eta_with_the_same_smoothing_has_no_smoothing_error(exact) -> None:
    # without the receiver's error, what is left is the window's flattening of the hills:
    # it cancels when both sides are smoothed alike (within 0.008 m/s^2 = 0.05 deg in
    # gears 3-5, measured 0.0055 in 4th: the windows across a shift, the quantisation),
    # not row by row (0.013 off in 3rd, uphill)
    fit, rows = _eta_fits(exact)
    driven = [g for g in (3, 4, 5) if fit.bins_per_code.get(g, 0.0) > 200]
    assert driven == [3, 4, 5]
    errs = {g: abs(fit.eta_mps2[g] - TRUE[g]) for g in driven}
    row_errs = {g: abs(rows.eta_mps2[g] - TRUE[g]) for g in driven}
    print("same smoothing", errs, "row by row", row_errs)
    assert max(errs.values()) < 0.008
    assert max(row_errs.values()) > 2.0 * max(errs.values())


def test_eta_against_a_realistic_receiver_within_its_stated_sigma(drives) -> None:
    # 20 km: the altitude error's slope (0.47 deg per 100 m, independent window to
    # window) is what limits: each gear within 3 of its stated sigmas, and those small
    # where the car drove (5th: 1700 bins' worth, sigma < 0.015 m/s^2 = 0.09 deg)
    fit, _ = _eta_fits(drives)
    for g in (3, 4, 5):
        err, sd = fit.eta_mps2[g] - TRUE[g], fit.eta_std_mps2[g]
        print(f"gear {g}: {err:+.4f} +/- {sd:.4f}")
        assert abs(err) < 3.0 * sd
    assert fit.eta_std_mps2[5] < 0.015
    assert "gear 3: eta = " in fit.format()


def _forces_fit(drives, wrong):
    zero = with_eta(wrong, (0.0,) * 5, 0.0, 0.0)
    parts = []
    for d, fixes in drives:
        t, v = _speed(d)
        prof = grade_profile(fixes, t, v)
        front = front_end_batch(d.samples, zero, SETTINGS)
        parts.append(gnss_fit.paper_bins(front, prof, zero, SETTINGS.filter.window_s / 2, 8.0))
    return gnss_fit.fit_paper_gnss(gnss_fit.PaperBins.concat(parts), previous_eta(wrong))


WRONG = dataclasses.replace(  # a config whose brakes are 25 % strong, its drag 30 % low
    with_eta(VEHICLE),
    brake_coefficient_n_per_bar=1.25 * VEHICLE.brake_coefficient_n_per_bar,
    coastdown_c_n_per_mps2=0.7 * VEHICLE.coastdown_c_n_per_mps2,
)


def test_kb_against_a_realistic_receiver(drives) -> None:
    # the drives brake from speed now and then: kb within 6 % (its sigma, 6 N/bar: 2.4 %)
    fit = _forces_fit(drives, WRONG)
    out = gnss_fit.apply_paper_fit(WRONG, fit)
    assert out.brake_coefficient_n_per_bar == pytest.approx(
        VEHICLE.brake_coefficient_n_per_bar, rel=0.06
    )
    assert fit.delta_std["kb"] < 10.0
    assert out.rolling_resistance_f == pytest.approx(out.coastdown_a_n / (1950.0 * 9.80665))


def test_what_the_estimator_uses_in_each_gear_is_recovered(exact) -> None:
    # A, B, C and eta are one prediction in each gear: (A + B v + C v^2) / m + eta_g at
    # the gear's speeds. The drives cannot tell C from eta (5th gear spans 21-24 m/s
    # only: the fit says so, C's sigma stays its prior's), but the prediction in each
    # gear is right: within 0.008 m/s^2 (0.05 deg) of the truth at the gear's speeds
    fit = _forces_fit(exact, WRONG)
    assert fit.delta_std["C"] > 0.8 * gnss_fit.PRIOR_STD["C"]
    out = gnss_fit.apply_paper_fit(WRONG, fit)
    truth = with_eta(VEHICLE)
    for g, v in ((3, 12.0), (4, 18.0), (5, 22.5)):

        def flat(p, g=g, v=v) -> float:
            r = p.coastdown_a_n + p.coastdown_b_n_per_mps * v + p.coastdown_c_n_per_mps2 * v * v
            return r / p.mass_kg + p.eta(g)

        assert abs(flat(out) - flat(truth)) < 0.008, (g, flat(out) - flat(truth))
        assert abs(flat(WRONG) - flat(truth)) > 0.01  # it was wrong there


def test_no_bins_without_gnss(drives) -> None:
    d, fixes = drives[0]
    t, v = _speed(d)
    prof = grade_profile(fixes.select(fixes.t_s < 0.0), t, v)  # no fix at all
    zero = with_eta(VEHICLE, (0.0,) * 5, 0.0, 0.0)
    bins = gnss_fit.paper_bins(front_end_batch(d.samples, zero, SETTINGS), prof, zero, 0.25, 8.0)
    assert len(bins) == 0
    fit = gnss_fit.fit_paper_gnss(bins, previous_eta(VEHICLE))
    assert fit.eta_mps2 == previous_eta(VEHICLE)  # nothing learned, nothing changed
    assert all(x == 0.0 for x in fit.delta.values())
