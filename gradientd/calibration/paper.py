"""Calibration of the paper's vehicle model from recorded drives: coastdown, brakes, eta.

- `fit_coastdown`: A, B, C of F_R = A + B v + C v^2 from coastdowns in neutral on a level
  road. Integral form, no differentiation of the quantised speed:
  m (v(t) - v0) = -(A t + B int v dt + C int v^2 dt), linear least squares with one v0 per run.
- `fit_brake`: kb from braking runs, m (v(t) - v0) = -int (F_R - F_drive) dt - kb int bp dt.
- `fit_eta`: eta per gear code (forward gears 1..N and shifting; any N). The paper's mean
  absolute error (4) is separable per gear, and for each its exact minimiser is the median
  of the residuals
  a_flat - a_meas - g sin(theta_ref); `fit_eta_ga` is the paper's genetic algorithm
  (binary coding, 0..0.6, fitness 1000/(1 + AME), 50 generations, seeded) for comparison.
- `update_vehicle`: the vehicle with the fitted values in (gradientd.calibration.config_text
  writes it into a config).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from gradientd.estimation import BatchResult
from gradientd.estimation.frontend import NO_GEAR
from gradientd.model.params import GRAVITY_MPS2, VehicleParams
from gradientd.samples import Gear, Sample, Signal, Status

__all__ = [
    "BrakeFit",
    "CoastdownFit",
    "EtaFit",
    "Run",
    "Series",
    "ame_per_gear",
    "eta_residuals",
    "fit_brake",
    "fit_coastdown",
    "fit_eta",
    "fit_eta_ga",
    "gear_label",
    "previous_eta",
    "series_from_samples",
    "split_runs",
    "update_vehicle",
]


@dataclass(frozen=True)
class Run:
    """One contiguous recorded run: times and speed, plus what a fit may need."""

    t_s: np.ndarray
    speed_mps: np.ndarray
    brake_bar: np.ndarray | None = None
    drive_force_n: np.ndarray | None = None  # driveline force (0 in neutral)
    grade_deg: np.ndarray | None = None  # known road gradient (default: level)


@dataclass(frozen=True)
class Series:
    """Each input held at the vehicle_speed sample times (NaN before its first sample)."""

    t_s: np.ndarray
    speed_mps: np.ndarray
    gear: np.ndarray  # gear code; NO_GEAR before the first gear sample
    brake_bar: np.ndarray
    torque_nm: np.ndarray
    inclinometer_deg: np.ndarray


def series_from_samples(samples: Sequence[Sample]) -> Series:
    """Hold every signal at the speed samples; non-finite and out-of-order samples dropped."""
    latest = -math.inf
    t_out: list[float] = []
    cols: dict[Signal, list[float]] = {
        s: []
        for s in (Signal.GEAR, Signal.BRAKE_PRESSURE, Signal.ENGINE_TORQUE, Signal.INCLINOMETER)
    }
    held = dict.fromkeys(cols, math.nan)
    v_out: list[float] = []
    for smp in samples:
        t, x = smp.t_s, smp.value
        if not (math.isfinite(t) and math.isfinite(x)) or t < latest:
            continue
        latest = t
        if smp.signal is Signal.VEHICLE_SPEED:
            t_out.append(t)
            v_out.append(x)
            for sig, col in cols.items():
                col.append(held[sig])
        elif smp.signal in held:
            held[smp.signal] = x
    gear = np.array(cols[Signal.GEAR])
    return Series(
        np.array(t_out),
        np.array(v_out),
        np.where(np.isfinite(gear), gear, NO_GEAR).astype(np.int64),
        np.array(cols[Signal.BRAKE_PRESSURE]),
        np.array(cols[Signal.ENGINE_TORQUE]),
        np.array(cols[Signal.INCLINOMETER]),
    )


def split_runs(
    series: Series,
    mask: np.ndarray,
    *,
    min_duration_s: float = 5.0,
    max_gap_s: float = 0.5,
    grade_deg: np.ndarray | None = None,
) -> list[Run]:
    """Contiguous stretches where `mask` holds (no gap longer than max_gap_s) as Runs."""
    t = series.t_s
    mask = np.asarray(mask, bool)
    runs = []
    brk = np.ones(len(t), bool)
    brk[1:] = (~mask[1:]) | (~mask[:-1]) | (np.diff(t) > max_gap_s)
    starts = np.flatnonzero(brk & mask)
    for i0 in starts:
        i1 = i0 + 1
        while i1 < len(t) and mask[i1] and not brk[i1]:
            i1 += 1
        sl = slice(i0, i1)
        if t[i1 - 1] - t[i0] >= min_duration_s:
            bp = series.brake_bar[sl]
            runs.append(
                Run(
                    t[sl],
                    series.speed_mps[sl],
                    np.where(np.isfinite(bp), bp, 0.0),
                    None,
                    None if grade_deg is None else np.asarray(grade_deg)[sl],
                )
            )
    return runs


def _cumtrapz(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    out = np.zeros(len(t))
    if len(t) > 1:
        out[1:] = np.cumsum(0.5 * (x[1:] + x[:-1]) * np.diff(t))
    return out


def _trapz(x: np.ndarray, t: np.ndarray) -> float:
    return float(np.sum(0.5 * (x[1:] + x[:-1]) * np.diff(t)))


def _lstsq(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """OLS: parameters, their standard errors, residual RMS."""
    beta, *_ = np.linalg.lstsq(x, y, rcond=None)
    resid = y - x @ beta
    dof = max(1, len(y) - x.shape[1])
    sigma2 = float(resid @ resid) / dof
    try:
        cov = sigma2 * np.linalg.inv(x.T @ x)
        se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        se = np.full(x.shape[1], np.inf)
    return beta, se, math.sqrt(sigma2)


def _force_quality(
    runs: Sequence[Run], mass_kg: float, model_force, interval_s: float
) -> tuple[float, float, int]:
    """R^2 and RMS (N) of the force model against interval-mean decelerations."""
    meas, pred = [], []
    for run in runs:
        t, v = run.t_s, run.speed_mps
        edges = np.searchsorted(t, np.arange(t[0], t[-1], interval_s))
        edges = np.unique(np.append(edges, len(t) - 1))
        for i0, i1 in itertools.pairwise(edges):
            dt = t[i1] - t[i0]
            if dt <= 0.5 * interval_s:
                continue
            sl = slice(i0, i1 + 1)
            grav = _grade_force(run, mass_kg)[sl]
            meas.append(-mass_kg * (v[i1] - v[i0]) / dt - _trapz(grav, t[sl]) / dt)
            pred.append(_trapz(model_force(run)[sl], t[sl]) / dt)
    meas_a, pred_a = np.array(meas), np.array(pred)
    if len(meas_a) < 2:
        return math.nan, math.nan, len(meas_a)
    resid = meas_a - pred_a
    ss = float(np.sum((meas_a - meas_a.mean()) ** 2))
    r2 = 1.0 - float(resid @ resid) / ss if ss > 0 else math.nan
    return r2, float(np.sqrt(np.mean(resid**2))), len(meas_a)


def _grade_force(run: Run, mass_kg: float) -> np.ndarray:
    if run.grade_deg is None:
        return np.zeros(len(run.t_s))
    return mass_kg * GRAVITY_MPS2 * np.sin(np.radians(run.grade_deg))


@dataclass(frozen=True)
class CoastdownFit:
    """Coastdown coefficients with their fit quality."""

    a_n: float
    b_n_per_mps: float
    c_n_per_mps2: float
    stderr: tuple[float, float, float]
    r2: float  # of the force model against 1 s interval decelerations
    residual_rms_n: float  # same, N
    speed_residual_rms_mps: float  # of the integral (speed) fit
    samples: int
    speed_range_mps: tuple[float, float]
    # coefficients the free fit made negative, held at 0 (a resistance does not push)
    held_at_zero: tuple[str, ...] = ()

    def format(self) -> str:
        sa, sb, sc = self.stderr
        held = ", ".join(self.held_at_zero)
        held = f"; {held} held at 0 (fitted < 0)" if held else ""
        return (
            f"coastdown: A = {self.a_n:.2f} +/- {sa:.2f} N, B = {self.b_n_per_mps:.4f} +/- "
            f"{sb:.4f} N/(m/s), C = {self.c_n_per_mps2:.4f} +/- {sc:.4f} N/(m/s)^2; "
            f"R^2 = {self.r2:.4f}, residual RMS {self.residual_rms_n:.1f} N "
            f"(speed fit {self.speed_residual_rms_mps:.4f} m/s), {self.samples} samples, "
            f"{self.speed_range_mps[0]:.1f}-{self.speed_range_mps[1]:.1f} m/s{held}"
        )


def fit_coastdown(runs: Sequence[Run], mass_kg: float, *, interval_s: float = 1.0) -> CoastdownFit:
    """Least-squares A, B, C from coastdown runs in neutral (no brake) on a level road.

    Each is a resistance, so none is negative: where the free fit makes one negative (B of a
    car with little speed-proportional loss, within its error of 0), it is held at 0 and
    the others refitted (the most negative in standard errors first)."""
    runs = [r for r in runs if len(r.t_s) >= 10]
    if not runs:
        raise ValueError("no coastdown run with at least 10 speed samples")
    rows, ys = [], []
    for i, run in enumerate(runs):
        t = run.t_s - run.t_s[0]
        v = run.speed_mps
        intercept = np.zeros((len(t), len(runs)))
        intercept[:, i] = mass_kg
        # m v + int m g sin(theta) = m v0 - A t - B int v - C int v^2
        x = np.column_stack([intercept, -t, -_cumtrapz(t, v), -_cumtrapz(t, v * v)])
        rows.append(x)
        ys.append(mass_kg * v + _cumtrapz(t, _grade_force(run, mass_kg)))
    x_all, y_all = np.vstack(rows), np.concatenate(ys)
    n = len(runs)
    names = ("A", "B", "C")
    free = [0, 1, 2]
    while True:
        beta_f, se_f, rms = _lstsq(x_all[:, [*range(n), *(n + k for k in free)]], y_all)
        coef = dict(zip(free, beta_f[n:], strict=True))
        err = dict(zip(free, se_f[n:], strict=True))
        negative = [k for k in free if coef[k] < 0.0]
        if not negative or len(free) == 1:
            break
        free.remove(min(negative, key=lambda k: coef[k] / max(err[k], 1e-12)))
    beta = np.array([float(coef.get(k, 0.0)) for k in range(3)])
    se = np.array([float(err.get(k, 0.0)) for k in range(3)])
    a, b, c = (float(v) for v in beta)

    def force(run: Run) -> np.ndarray:
        v = run.speed_mps
        return a + b * v + c * v * v

    r2, rms_n, _ = _force_quality(runs, mass_kg, force, interval_s)
    speeds = np.concatenate([r.speed_mps for r in runs])
    return CoastdownFit(
        a,
        b,
        c,
        (float(se[0]), float(se[1]), float(se[2])),
        r2,
        rms_n,
        rms / mass_kg,
        len(speeds),
        (float(speeds.min()), float(speeds.max())),
        tuple(names[k] for k in range(3) if k not in free),
    )


@dataclass(frozen=True)
class BrakeFit:
    kb_n_per_bar: float
    stderr: float
    r2: float
    residual_rms_n: float
    samples: int
    decel_per_bar_mps2: float  # kb / m, the paper's 0.13 m/s^2 per bar

    def format(self) -> str:
        return (
            f"brakes: kb = {self.kb_n_per_bar:.1f} +/- {self.stderr:.1f} N/bar "
            f"({self.decel_per_bar_mps2:.4f} m/s^2 per bar); R^2 = {self.r2:.4f}, "
            f"residual RMS {self.residual_rms_n:.1f} N, {self.samples} samples"
        )


def fit_brake(runs: Sequence[Run], vehicle: VehicleParams, *, interval_s: float = 0.5) -> BrakeFit:
    """kb from braking runs, net of the coastdown resistance (and driveline force if given)."""
    runs = [r for r in runs if len(r.t_s) >= 10 and r.brake_bar is not None]
    if not runs:
        raise ValueError("no braking run with brake pressure and at least 10 samples")
    m = vehicle.mass_kg
    coeffs = (
        vehicle.coastdown_a_n,
        vehicle.coastdown_b_n_per_mps,
        vehicle.coastdown_c_n_per_mps2,
    )

    def known_force(run: Run) -> np.ndarray:
        v = np.abs(run.speed_mps)
        f = coeffs[0] + coeffs[1] * v + coeffs[2] * v * v + _grade_force(run, m)
        if run.drive_force_n is not None:
            f = f - run.drive_force_n
        return f

    rows, ys = [], []
    for i, run in enumerate(runs):
        t = run.t_s - run.t_s[0]
        bp = np.maximum(np.asarray(run.brake_bar, float), 0.0)
        intercept = np.zeros((len(t), len(runs)))
        intercept[:, i] = m
        rows.append(np.column_stack([intercept, -_cumtrapz(t, bp)]))
        ys.append(m * run.speed_mps + _cumtrapz(t, known_force(run)))
    x = np.vstack(rows)
    if not np.any(x[:, -1] != 0.0):
        raise ValueError("the braking runs carry no brake pressure")
    beta, se, _ = _lstsq(x, np.concatenate(ys))
    kb = float(beta[-1])

    def force(run: Run) -> np.ndarray:
        base = known_force(run) - _grade_force(run, m)
        return base + kb * np.maximum(np.asarray(run.brake_bar, float), 0.0)

    r2, rms_n, _ = _force_quality(runs, m, force, interval_s)
    n = sum(len(r.t_s) for r in runs)
    return BrakeFit(kb, float(se[-1]), r2, rms_n, n, kb / m)


# -- eta ---------------------------------------------------------------------------

_USABLE = (int(Status.VALID), int(Status.SHIFT_IN_PROGRESS), int(Status.OUTSIDE_ENVELOPE))


def eta_residuals(
    result: BatchResult,
    reference_grade_deg: np.ndarray,
    *,
    window_s: float,
    min_speed_mps: float = 8.0,
) -> tuple[np.ndarray, np.ndarray]:
    """(gear, residual) of rows usable for eta: a_flat(eta=0) - a_meas - g sin(theta_ref).

    `result` must come from a vehicle with eta = 0. A row is used when its filter
    window lies in one gear code (the gear has not changed for window_s) and the
    estimator had a prediction (not stale, missing, warming up, reverse or neutral):
    forward gears 1..N and the shifting code.
    """
    ref = np.asarray(reference_grade_deg, float)
    gear = result.gear
    t = result.t_s
    change = np.concatenate(([True], gear[1:] != gear[:-1])) if len(gear) else gear.astype(bool)
    t_change = np.maximum.accumulate(np.where(change, t, -np.inf)) if len(t) else t
    # first row of each gear run is itself inside the old gear's window: need window_s after
    pure = (t - t_change) >= window_s
    ok = (
        pure
        & np.isin(result.status, _USABLE)
        & ((gear >= 1) | (gear == int(Gear.SHIFTING)))
        & (result.speed_mps >= min_speed_mps)
        & np.isfinite(ref)
    )
    resid = (
        result.accel_flat_mps2 - result.accel_measured_mps2 - GRAVITY_MPS2 * np.sin(np.radians(ref))
    )
    return gear[ok], resid[ok]


def gear_label(code: int) -> str:
    """'gear 3', 'shifting', 'reverse', 'neutral' for a gear code."""
    if code >= 1:
        return f"gear {code}"
    return Gear(code).name.lower()


def previous_eta(vehicle: VehicleParams) -> dict[int, float]:
    """The vehicle's eta by the codes calibration fits (forward gears 1..N, shifting)."""
    return {c: vehicle.eta(c) for c in vehicle.eta_codes()}


def _eta_of_rows(gear: np.ndarray, eta: Mapping[int, float]) -> np.ndarray:
    out = np.zeros(len(gear))
    for code, value in eta.items():
        out[gear == code] = value
    return out


def ame_per_gear(
    gear: np.ndarray, resid: np.ndarray, eta: Mapping[int, float]
) -> dict[int, tuple[float, int]]:
    """Mean absolute error (4) per gear code: {code: (AME, samples)}."""
    out = {}
    for g in eta:
        r = resid[gear == g]
        if len(r):
            out[g] = (float(np.mean(np.abs(r - eta[g]))), len(r))
    return out


def _total_ame(gear: np.ndarray, resid: np.ndarray, eta: Mapping[int, float]) -> float:
    if not len(resid):
        return math.nan
    return float(np.mean(np.abs(resid - _eta_of_rows(gear, eta))))


@dataclass(frozen=True)
class EtaFit:
    eta_mps2: dict[int, float]  # by gear code (codes without data keep their old value)
    ame_mps2: float  # overall mean absolute error (4) with these eta
    ame_before_mps2: float  # with the eta the vehicle had
    per_gear: dict[int, tuple[float, int]]  # gear code -> (AME, samples)
    method: str

    def format(self) -> str:
        lines = [
            f"eta ({self.method}): AME {self.ame_mps2:.4f} m/s^2 "
            f"(was {self.ame_before_mps2:.4f} with the previous eta)"
        ]
        for g, eta in self.eta_mps2.items():
            if g in self.per_gear:
                ame, n = self.per_gear[g]
                lines.append(
                    f"  {gear_label(g)}: eta = {eta:.4f} m/s^2, AME {ame:.4f} m/s^2, {n} samples"
                )
            else:
                lines.append(f"  {gear_label(g)}: no data, eta kept at {eta:.4f}")
        return "\n".join(lines)


def fit_eta(gear: np.ndarray, resid: np.ndarray, previous: Mapping[int, float]) -> EtaFit:
    """The exact minimiser of the mean absolute error: per gear code, the median residual.

    previous: eta by every code to fit (e.g. `previous_eta(vehicle)`), kept where a code
    has no rows.
    """
    eta = dict(previous)
    for g in eta:
        r = resid[gear == g]
        if len(r):
            eta[g] = float(np.median(r))
    return EtaFit(
        eta,
        _total_ame(gear, resid, eta),
        _total_ame(gear, resid, previous),
        ame_per_gear(gear, resid, eta),
        "exact median",
    )


def fit_eta_ga(
    gear: np.ndarray,
    resid: np.ndarray,
    previous: Mapping[int, float],
    *,
    seed: int = 0,
    generations: int = 50,
    population: int = 40,
    repeats: int = 5,
    bits: int = 12,
    low: float = 0.0,
    high: float = 0.6,
    crossover: float = 0.8,
    mutation: float | None = None,
) -> EtaFit:
    """The paper's GA: binary-coded eta in [low, high] for each gear code of `previous`,
    fitness 1000 / (1 + AME), roulette selection with elitism, single-point crossover,
    bit-flip mutation; `repeats` independent runs of `generations`, the best kept. Seeded."""
    rng = np.random.default_rng(seed)
    codes = list(previous)
    n_genes = len(codes)
    length = n_genes * bits
    mutation = 1.0 / length if mutation is None else mutation
    weights = 2.0 ** np.arange(bits - 1, -1, -1)
    scale = (high - low) / (2**bits - 1)
    # AME for many candidates fast: sorted residuals + prefix sums per gear
    sorted_r = [np.sort(resid[gear == g]) for g in codes]
    prefix = [np.concatenate(([0.0], np.cumsum(r))) for r in sorted_r]
    total = len(resid)

    def ame(eta: np.ndarray) -> np.ndarray:  # eta: (pop, n_genes)
        acc = np.zeros(len(eta))
        for k in range(n_genes):
            r, p = sorted_r[k], prefix[k]
            if not len(r):
                continue
            e = eta[:, k]
            j = np.searchsorted(r, e)
            below = e * j - p[j]
            above = (p[-1] - p[j]) - e * (len(r) - j)
            acc += below + above
        return acc / max(total, 1)

    def decode(pop: np.ndarray) -> np.ndarray:
        genes = pop.reshape(len(pop), n_genes, bits)
        return low + scale * (genes @ weights)

    best_eta, best_ame = None, math.inf
    for _ in range(repeats):
        pop = rng.integers(0, 2, (population, length), dtype=np.int8)
        for _gen in range(generations):
            eta = decode(pop)
            fit = 1000.0 / (1.0 + ame(eta))
            elite = pop[np.argmax(fit)].copy()
            prob = fit / fit.sum()
            parents = pop[rng.choice(population, size=population, p=prob)]
            children = parents.copy()
            for i in range(0, population - 1, 2):
                if rng.random() < crossover:
                    cut = int(rng.integers(1, length))
                    children[i, cut:], children[i + 1, cut:] = (
                        parents[i + 1, cut:],
                        parents[i, cut:].copy(),
                    )
            flips = rng.random(children.shape) < mutation
            children = np.where(flips, 1 - children, children).astype(np.int8)
            children[0] = elite
            pop = children
        eta = decode(pop)
        scores = ame(eta)
        i = int(np.argmin(scores))
        if scores[i] < best_ame:
            best_ame, best_eta = float(scores[i]), eta[i]
    assert best_eta is not None
    out = dict(previous)
    for k, g in enumerate(codes):
        if np.any(gear == g):
            out[g] = float(best_eta[k])
    return EtaFit(
        out,
        _total_ame(gear, resid, out),
        _total_ame(gear, resid, previous),
        ame_per_gear(gear, resid, out),
        f"genetic algorithm, {repeats} x {generations} generations, seed {seed}",
    )


# -- the fits into the vehicle ------------------------------------------------------


def update_vehicle(
    vehicle: VehicleParams,
    *,
    coastdown: CoastdownFit | None = None,
    brake: BrakeFit | None = None,
    eta: EtaFit | None = None,
) -> VehicleParams:
    """The vehicle with fitted values in; f and cw re-derived from a new A and C."""
    changes: dict = {}
    if coastdown is not None:
        changes.update(
            coastdown_a_n=coastdown.a_n,
            coastdown_b_n_per_mps=coastdown.b_n_per_mps,
            coastdown_c_n_per_mps2=coastdown.c_n_per_mps2,
            rolling_resistance_f=coastdown.a_n / (vehicle.mass_kg * GRAVITY_MPS2),
            drag_coefficient_cw=2.0
            * coastdown.c_n_per_mps2
            / (vehicle.air_density_kg_per_m3 * vehicle.frontal_area_m2),
        )
    if brake is not None:
        changes["brake_coefficient_n_per_bar"] = brake.kb_n_per_bar
    out = dataclasses.replace(vehicle, **changes)
    return out.with_eta(eta.eta_mps2) if eta is not None else out
