"""What calibration can learn of the richer driveline (gradientd.model.driveline) from drives.

On a road of known gradient (a level test road, or a drive with the inclinometer
benchmark as reference) the force the wheels must have delivered is known:

    y = m a + m g sin(theta_ref) + kb bp + A + B v + C v^2

and the driveline model says it was

    y = eff_g F_ideal - loss_g - loss_v v - P_acc / v - dM_g a,   F_ideal = Te mu i_g i_d / r

which is linear in the unknowns (per forward gear: efficiency eff_g, constant loss
loss_g and rotating inertia dM_g, for every forward gear 1..N of the car; shared: spin
loss loss_v and accessory power P_acc).
One least-squares fit over all gears gives them (overrun rows, where the mesh losses
take torque from the wheels, enter as F_ideal / eff_g, solved by a fixed point).

The inertias are then fitted physically: dM_g = J_wheels / r^2 + J_in (i_g i_d / r)^2
(two numbers for N gears, so a gear with little acceleration in the data cannot
run away). What cannot be learned: J_in cannot be split into engine and turbine (they
always move together once coupled), and where a gear has too few rows or too little
acceleration its efficiency and loss keep the paper's defaults (the fit says so).

The inputs come from the shared front end (front_end_batch: gated, lag-matched
acceleration and flat-road prediction), so calibration sees what the estimator sees.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from gradientd.estimation import FrontBatch, front_end_batch
from gradientd.model.driveline import MIN_SPEED_FOR_POWER_LOSS_MPS, DrivelineParams
from gradientd.model.params import GRAVITY_MPS2, EstimatorSettings, VehicleParams
from gradientd.model.vehicle import (
    eta_table,
    gear_ratio_table,
    ideal_force_n,
    resistance_coefficients,
)
from gradientd.samples import Sample

__all__ = [
    "Design",
    "DrivelineFit",
    "DrivelineRows",
    "driveline_design_rows",
    "driveline_rows",
    "driveline_rows_from_front",
    "driveline_yaml",
    "fit_driveline",
    "gears_with_data",
    "insert_driveline",
]

MIN_ROWS_PER_GEAR = 200  # ~4 s of valid 50 Hz data
MIN_ACCEL_SPREAD_MPS2 = 0.15  # std of a in a gear needed to fit its inertia
# A gear's efficiency known no better than this (posterior one-sigma) is worth a warning:
# the robust and fusion methods learn the mass from the driveline force, so an efficiency
# 2 % off reads as a mass 2 % off in that gear.
EFF_STD_WARN = 0.02


@dataclass(frozen=True)
class DrivelineRows:
    """Aligned per-row arrays (valid estimator rows) of one or more drives."""

    speed_mps: np.ndarray
    accel_mps2: np.ndarray
    ideal_force_n: np.ndarray  # Te mu i_g i_d / r, lag-matched like the acceleration
    brake_bar: np.ndarray
    gear: np.ndarray
    grade_ref_rad: np.ndarray

    def __len__(self) -> int:
        return len(self.speed_mps)

    @staticmethod
    def concat(parts: Sequence[DrivelineRows]) -> DrivelineRows:
        return DrivelineRows(
            *(
                np.concatenate([getattr(p, f.name) for p in parts])
                for f in dataclasses.fields(DrivelineRows)
            )
        )


def driveline_rows(
    samples: Sequence[Sample],
    vehicle: VehicleParams,
    settings: EstimatorSettings,
    grade_ref_deg: np.ndarray | float = 0.0,
) -> DrivelineRows:
    """Rows for the fit from one drive; grade_ref_deg per speed row (or 0: a level road)."""
    return driveline_rows_from_front(front_end_batch(samples, vehicle, settings), vehicle,
                                     grade_ref_deg)  # fmt: skip


def driveline_rows_from_front(
    res: FrontBatch, vehicle: VehicleParams, grade_ref_deg: np.ndarray | float = 0.0
) -> DrivelineRows:
    """Rows for the fit from the front end's batch of one drive (valid rows in a forward
    gear with a reference), grade_ref_deg per row.

    F_ideal is recovered from the paper's lag-matched prediction (gradientd.model.vehicle.
    ideal_force_n): m0 (a_flat + eta_g) = F_ideal - kb bp - (A + B v + C v^2); res must be
    the front end of the coastdown model (eq. 2), as gradientd.calibration.car runs it.
    """
    assert res.brake_bar is not None  # front_end_batch fills it
    bp = np.maximum(res.brake_bar, 0.0)
    ref = np.broadcast_to(np.radians(np.asarray(grade_ref_deg, dtype=float)), res.t_s.shape)
    keep = res.valid & (res.gear >= 1) & np.isfinite(ref)
    v = res.speed_mps[keep]
    gear = res.gear[keep]
    eta = np.array(eta_table(vehicle))[gear]
    kb_bp = bp[keep] * vehicle.brake_coefficient_n_per_bar
    coeffs = resistance_coefficients(vehicle, "coastdown")
    ideal = ideal_force_n(res.accel_flat_mps2[keep], eta, kb_bp, v, vehicle.mass_kg, coeffs)
    return DrivelineRows(v, res.accel_measured_mps2[keep], ideal, bp[keep], gear, ref[keep])


@dataclass(frozen=True)
class DrivelineFit:
    """The fitted driveline and how well it explains the data."""

    params: DrivelineParams
    inertia_per_gear_kg: dict[int, float]  # the raw per-gear dM_g of the linear fit
    rows_per_gear: dict[int, int]
    accel_mae_before_mps2: float  # |a - a_model| with the paper's eta model
    accel_mae_after_mps2: float  # with the fitted driveline
    notes: tuple[str, ...]
    gears_fitted: tuple[int, ...] = ()  # the gears with enough data (the others: priors)
    # posterior one-sigma of each fitted gear's efficiency (noise model scaled by the
    # residuals: a lower bound where the model's form is wrong)
    efficiency_std: dict[int, float] = dataclasses.field(default_factory=dict)

    def format(self) -> str:
        """The fit report: the fitted values, rows per gear, the acceleration error."""
        p = self.params
        eff = ", ".join(f"{g}: {e:.3f}" for g, e in enumerate(p.efficiency, start=1))
        loss = ", ".join(f"{g}: {x:.0f}" for g, x in enumerate(p.loss_n, start=1))
        rows = ", ".join(f"{g}: {n}" for g, n in self.rows_per_gear.items())
        std = ", ".join(f"{g}: {e:.3f}" for g, e in self.efficiency_std.items())
        return "\n".join(
            [
                f"driveline: inertia engine side {p.engine_inertia_kgm2:.3f} kg m^2, wheels "
                f"{p.wheel_inertia_kgm2:.2f} kg m^2, accessories {p.accessory_power_w:.0f} W",
                f"  efficiency by gear {{{eff}}}; one-sigma of the fitted {{{std}}}",
                f"  loss by gear (N at the wheels) {{{loss}}}",
                f"  rows per gear {{{rows}}}; flat-road acceleration MAE "
                f"{self.accel_mae_before_mps2:.4f} m/s^2 with eta, "
                f"{self.accel_mae_after_mps2:.4f} with the driveline",
            ]
        )

    def as_dict(self) -> dict[str, object]:
        return {
            "params": dataclasses.asdict(self.params),
            "rows_per_gear": {str(g): n for g, n in self.rows_per_gear.items()},
            "gears_fitted": list(self.gears_fitted),
            "efficiency_std": {str(g): e for g, e in self.efficiency_std.items()},
            "accel_mae_before_mps2": self.accel_mae_before_mps2,
            "accel_mae_after_mps2": self.accel_mae_after_mps2,
            "notes": list(self.notes),
        }


# Priors (mean, one-sigma) that keep the fit physical where the data say little: a
# ridge regression towards them. Mesh efficiency of a gearbox ~0.93-0.97 per gear.
PRIOR_EFF = (0.95, 0.05)
PRIOR_LOSS_N = (0.0, 150.0)
PRIOR_POWER_W = (0.0, 1500.0)
PRIOR_TORQUE_OFFSET_NM = (0.0, 30.0)
# Typical rotating inertias of a large car with a 5-speed automatic (the prior for dM_g):
# four wheels with discs ~4 kg m^2, engine + converter + gearbox input ~0.25 kg m^2.
TYPICAL_WHEEL_INERTIA_KGM2 = 4.0
TYPICAL_INPUT_INERTIA_KGM2 = 0.25
PRIOR_INERTIA_SHARE = 0.5  # one-sigma of the prior, as a share of the typical value
ROW_FORCE_NOISE_N = 150.0  # one-sigma force error of one row ...
ROWS_PER_INDEPENDENT = 25  # ... correlated over the differentiator's window (0.5 s at 50 Hz)


def _design(rows: DrivelineRows, vehicle: VehicleParams, eff0: np.ndarray, gears: Sequence[int]):
    """Columns: per gear [eff_g, dM_g], then shared [loss, P_acc]; the target y."""
    m = vehicle.mass_kg
    v = rows.speed_mps
    a = rows.accel_mps2
    f = rows.ideal_force_n
    y = (
        m * a
        + m * GRAVITY_MPS2 * np.sin(rows.grade_ref_rad)
        + rows.brake_bar * vehicle.brake_coefficient_n_per_bar
        + vehicle.coastdown_a_n
        + vehicle.coastdown_b_n_per_mps * v
        + vehicle.coastdown_c_n_per_mps2 * v * v
    )
    pos = np.maximum(f, 0.0)
    neg = np.minimum(f, 0.0)
    cols = []
    e0 = eff0[rows.gear - 1]
    # F/e ~ 2 F/e0 - e F/e0^2 (tangent at e0): overrun rows enter the efficiency column too
    y = y - 2.0 * neg / e0
    for g in gears:
        on = (rows.gear == g).astype(float)
        cols += [on * (pos - neg / e0**2), -on * a]
    vv = np.maximum(v, MIN_SPEED_FOR_POWER_LOSS_MPS)
    # the estimator's DrivelineModel draws the accessories' power only in a gear with a
    # ratio in its table (not a CVT's measured drive): the fit models what it will apply
    geared = (_wheel_per_engine(vehicle)[rows.gear] > 0.0).astype(float)
    # an engine-side torque the ECU's figure includes but the engine does not deliver
    # (friction, accessories): at the wheels T_off i_g i_d / r, a loss that grows with the
    # gear ratio; left out, the fit folds it into the efficiencies (a few % too low), and
    # the robust method's mass, taught by force changes, then reads as many % too low
    cols += [-np.ones_like(v), -geared / vv, -_wheel_per_engine(vehicle)[rows.gear]]
    return np.column_stack(cols), y


def driveline_design_rows(
    rows: DrivelineRows, vehicle: VehicleParams, eff0: np.ndarray, gears: Sequence[int]
) -> tuple[np.ndarray, np.ndarray]:
    """The fit's design and target of `rows` (all in `gears`): the columns per gear
    [eff_g, dM_g], then [loss, P_acc, T_off]; overrun rows linearised at eff0."""
    return _design(rows, vehicle, eff0, gears)


def _wheel_per_engine(vehicle: VehicleParams) -> np.ndarray:
    """i_g i_d / r by gear code (gear_table layout): wheel force (N) per engine-side N m."""
    ratios = np.array(gear_ratio_table(vehicle))
    return ratios * vehicle.final_drive_ratio / vehicle.tyre_radius_m


def typical_inertia_kg(vehicle: VehicleParams, gear: int) -> float:
    """The prior's equivalent mass of the rotating parts in `gear` (typical inertias)."""
    r = vehicle.tyre_radius_m
    k = vehicle.gear_ratio(gear) * vehicle.final_drive_ratio / r
    return TYPICAL_WHEEL_INERTIA_KGM2 / r**2 + TYPICAL_INPUT_INERTIA_KGM2 * k * k


def _solve_with_priors(
    x: np.ndarray, y: np.ndarray, inertia_prior_kg: Sequence[float]
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted least squares with the priors above as extra rows (ridge regression);
    the coefficients and their posterior covariance (scaled up by the residuals where
    they are larger than ROW_FORCE_NOISE_N says)."""
    w_row = 1.0 / (ROW_FORCE_NOISE_N * np.sqrt(ROWS_PER_INDEPENDENT))
    prior_mean, prior_std = [], []
    for dm in inertia_prior_kg:
        prior_mean += [PRIOR_EFF[0], dm]
        prior_std += [PRIOR_EFF[1], PRIOR_INERTIA_SHARE * dm + 10.0]
    prior_mean += [PRIOR_LOSS_N[0], PRIOR_POWER_W[0], PRIOR_TORQUE_OFFSET_NM[0]]
    prior_std += [PRIOR_LOSS_N[1], PRIOR_POWER_W[1], PRIOR_TORQUE_OFFSET_NM[1]]
    k = x.shape[1]
    xa = np.vstack([x * w_row, np.diag(1.0 / np.array(prior_std))])
    ya = np.concatenate([y * w_row, np.array(prior_mean) / np.array(prior_std)])
    assert xa.shape[1] == k
    coef = np.linalg.lstsq(xa, ya, rcond=None)[0]
    # residuals in units of their assumed one-sigma (per independent row group)
    resid = (y - x @ coef) / ROW_FORCE_NOISE_N
    scale = max(1.0, float(np.mean(resid * resid))) if len(resid) else 1.0
    cov = np.linalg.pinv(xa.T @ xa) * scale
    return coef, cov


def gears_with_data(rows: DrivelineRows, vehicle: VehicleParams) -> list[int]:
    """The forward gears with enough rows and acceleration spread for a fit of their own."""
    return [
        g
        for g in range(1, vehicle.forward_gears + 1)
        if int(np.sum(rows.gear == g)) >= MIN_ROWS_PER_GEAR
        and float(np.std(rows.accel_mps2[rows.gear == g])) >= MIN_ACCEL_SPREAD_MPS2
    ]


# (efficiency per gear so far, the gears fitted) -> (design, target) of the least squares
Design = Callable[[np.ndarray, Sequence[int]], tuple[np.ndarray, np.ndarray]]


def fit_driveline(
    rows: DrivelineRows, vehicle: VehicleParams, design: Design | None = None
) -> DrivelineFit:
    """Least-squares fit of the driveline (see the module docstring).

    `design`: the least squares' rows other than `rows` themselves (`rows` then only
    count the gears' data and report the fit), e.g. the GNSS-referenced fit's bins
    (gradientd.calibration.gnss_fit), whose columns are `_design`'s smoothed over road
    distance."""
    notes: list[str] = []
    n_gears = vehicle.forward_gears
    counts = {g: int(np.sum(rows.gear == g)) for g in range(1, n_gears + 1)}
    gears = gears_with_data(rows, vehicle)
    for g in range(1, n_gears + 1):
        if g in gears:
            continue
        if counts[g] < MIN_ROWS_PER_GEAR:
            why = f"{counts[g]} rows (fewer than {MIN_ROWS_PER_GEAR})"
        else:
            spread = float(np.std(rows.accel_mps2[rows.gear == g]))
            why = f"acceleration spread {spread:.2f} m/s^2 (less than {MIN_ACCEL_SPREAD_MPS2})"
        notes.append(f"gear {g}: {why}: efficiency and inertia keep their priors")
    sel = np.isin(rows.gear, gears)
    r = DrivelineRows(*(getattr(rows, f.name)[sel] for f in dataclasses.fields(DrivelineRows)))
    eff = np.full(n_gears, PRIOR_EFF[0])
    coef = np.zeros(2 * len(gears) + 3)
    cov = np.zeros((coef.size, coef.size))  # (set by the first fit below)
    eff_std: dict[int, float] = {}
    if len(r):
        for _ in range(3):
            x, y = _design(r, vehicle, eff, gears) if design is None else design(eff, gears)
            coef, cov = _solve_with_priors(x, y, [typical_inertia_kg(vehicle, g) for g in gears])
            for k, g in enumerate(gears):
                eff[g - 1] = float(np.clip(coef[2 * k], 0.6, 1.0))
        eff_std = {g: float(np.sqrt(max(cov[2 * k, 2 * k], 0.0))) for k, g in enumerate(gears)}
    notes += _efficiency_notes(r, eff, eff_std)
    dm = {g: float(coef[2 * k + 1]) for k, g in enumerate(gears)}
    loss_const, power, t_off = float(coef[-3]), float(max(0.0, coef[-2])), float(coef[-1])
    # physical inertias from the per-gear equivalent masses
    rr = vehicle.tyre_radius_m
    k_gear = _wheel_per_engine(vehicle)
    k2 = k_gear[np.array(gears, dtype=int)] ** 2
    if len(gears) >= 2:
        w = np.array([counts[g] for g in gears], dtype=float) ** 0.5
        dmv = np.array([dm[g] for g in gears])
        phys = np.column_stack([np.ones(len(gears)), k2 * eff[np.array(gears) - 1]])
        c0, c1 = np.linalg.lstsq(phys * w[:, None], dmv * w, rcond=None)[0]
    else:
        c0, c1 = 0.0, 0.0
        notes.append("fewer than two gears fitted: no rotating inertia")
    j_wheels = float(max(0.0, c0) * rr * rr)
    j_in = float(max(0.0, c1))
    params = DrivelineParams(
        engine_inertia_kgm2=j_in,
        turbine_inertia_kgm2=0.0,
        wheel_inertia_kgm2=j_wheels,
        efficiency=tuple(float(e) for e in eff),
        loss_n=tuple(float(loss_const + t_off * k_gear[g]) for g in range(1, n_gears + 1)),
        loss_n_per_mps=0.0,
        accessory_power_w=power,
        calibrated=True,
    )
    before, after = _accel_errors(rows, vehicle, params)
    return DrivelineFit(params, dm, counts, before, after, tuple(notes), tuple(gears), eff_std)


def _efficiency_notes(rows: DrivelineRows, eff: np.ndarray, eff_std: dict[int, float]) -> list[str]:
    """A note per fitted gear whose efficiency the logs pin down worse than EFF_STD_WARN:
    its driveline force spanned too little to tell a share of it (efficiency) from a
    constant (loss) and from the inertia."""
    out = []
    for g, sd in eff_std.items():
        if sd <= EFF_STD_WARN:
            continue
        f = rows.ideal_force_n[rows.gear == g]
        lo, hi = np.percentile(f, [5.0, 95.0])
        out.append(
            f"gear {g}: efficiency {eff[g - 1]:.3f} +/- {sd:.3f}: its driveline force in "
            f"these logs spans only {lo:.0f}..{hi:.0f} N at the wheels (5-95 %), too little "
            "to tell the efficiency from the loss; the mass learned in this gear may be "
            f"off by ~{100.0 * sd / eff[g - 1]:.0f} % (drive it at light and at heavy load: "
            "gentle and hard acceleration, uphill, coasting)"
        )
    return out


def _accel_errors(
    rows: DrivelineRows, vehicle: VehicleParams, p: DrivelineParams
) -> tuple[float, float]:
    """Mean |a_meas - a_model| of the paper's eta model and of the fitted driveline."""
    from gradientd.model.driveline import equivalent_mass_kg, forward_values, wheel_force_n

    m = vehicle.mass_kg
    v = rows.speed_mps
    g = rows.gear
    road = (
        vehicle.coastdown_a_n
        + vehicle.coastdown_b_n_per_mps * v
        + vehicle.coastdown_c_n_per_mps2 * v * v
        + rows.brake_bar * vehicle.brake_coefficient_n_per_bar
        + m * GRAVITY_MPS2 * np.sin(rows.grade_ref_rad)
    )
    eta = np.array([vehicle.eta(int(x)) for x in g])
    a_paper = (rows.ideal_force_n - road) / m - eta
    n = vehicle.forward_gears
    eff = np.array(forward_values(p.efficiency, n, 1.0))[g - 1]
    loss = np.array(forward_values(p.loss_n, n, 0.0))[g - 1]
    ratio = np.array([vehicle.gear_ratio(int(x)) * vehicle.final_drive_ratio for x in g])
    meq = equivalent_mass_kg(m, ratio, vehicle.tyre_radius_m, eff, p, True)
    geared = _wheel_per_engine(vehicle)[g] > 0.0  # as in _design
    a_new = (wheel_force_n(rows.ideal_force_n, v, eff, loss, p, geared) - road) / meq
    a = rows.accel_mps2
    if not len(a):
        return float("nan"), float("nan")
    return float(np.mean(np.abs(a - a_paper))), float(np.mean(np.abs(a - a_new)))


def driveline_yaml(p: DrivelineParams) -> str:
    """The ``vehicle.driveline:`` block for a config file (2-space indented under vehicle)."""

    def gears(xs: Sequence[float], nd: int) -> str:
        return "{" + ", ".join(f"{g}: {x:.{nd}f}" for g, x in enumerate(xs, start=1)) + "}"

    return "\n".join(
        [
            "  driveline:  # fitted by gradientd calibrate from the calibration drives",
            f"    engine_inertia_kgm2: {p.engine_inertia_kgm2:.4f}  # engine + gear input",
            f"    turbine_inertia_kgm2: {p.turbine_inertia_kgm2:.4f}",
            f"    wheel_inertia_kgm2: {p.wheel_inertia_kgm2:.3f}",
            f"    efficiency: {gears(p.efficiency, 4)}",
            f"    loss_n: {gears(p.loss_n, 1)}",
            f"    loss_n_per_mps: {p.loss_n_per_mps:.3f}",
            f"    accessory_power_w: {p.accessory_power_w:.1f}",
            "    calibrated: true",
        ]
    )


def insert_driveline(config_text: str, block: str) -> str:
    """Config text with `block` as the last key of the top-level ``vehicle:`` section.

    An existing ``driveline:`` block under vehicle is replaced.
    """
    from gradientd.calibration.config_text import replace_subsection

    return replace_subsection(config_text, "vehicle", block)
