"""A robust gradient estimator (``method: robust``): gradient jointly with mass and a force bias.

The paper's method fixes the mass and the resistances at their calibrated values; a
loaded car, a headwind or a biased ECU torque then reads as gradient. Here the force
balance of the paper's eq. (2), with the driveline of `gradientd.model.driveline`,

    (m + dM_gear) a = F - A m / m0 - b - m g sin(theta),   F = F_wheel - kb bp - B v - C v^2

is solved with m and b learned online, on two time scales as in Vahidi, Stefanopoulou
& Peng (2005)'s recursive least squares with multiple forgetting:

- mass, fast dynamics: over a second or so the gradient hardly changes while a
  throttle step or lift-off moves a and F a lot. High-passing both sides (x - its
  running mean over `excitation_time_constant_s`) removes the gradient, A and b:
  HP(F - dM a) = m HP(a). A scalar recursive least squares learns m from that, only
  while |HP(a)| shows excitation, no brake is applied (kb is uncertain), the converter
  is locked (slipping, the engine spins up at its own rate) and no gear change lies
  within `shift_settle_s` (the shift's inertia phase is outside the model); otherwise
  m and its variance are held (no forgetting without information). A stop of
  `stop_s` or longer re-opens the variance: passengers get in only when the car
  stands still.
- force bias b (headwind, rolling resistance, torque bias), slow: the only thing that
  separates a lasting force from a lasting gradient is that roads do not climb forever.
  With `bias_time_constant_s` > 0, b is the running mean of the force residual over
  that time, i.e. the gradient is high-passed at that time scale; 0 (the default)
  leaves b = 0, because a long climb would otherwise be learned as a headwind.

The gradient is the paper's direct inversion with the learned m and b,

    sin(theta) = (F - b - A m / m0 - (m + dM) a) / (m g)

so it keeps the paper's lag (that of the filters, documented in gradientd.estimation.filters), and
with m = m0, b = 0 and no driveline calibration it equals the paper's gradient exactly.
The gating, the inputs and the lag-matched filters are the shared front end's
(gradientd.estimation.frontend), so validity is decided as for the paper's method.
What is learned (m with its variance, b) is handed out and taken back as plain numbers
(`learned` / `restore`), which the daemon keeps across restarts (gradientd.service.state).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from gradientd.estimation.filters import rate_exceeded
from gradientd.estimation.frontend import Estimator, FrontRow
from gradientd.estimation.frontend_batch import MethodBatchResult, front_end_batch, walk_rows
from gradientd.estimation.standstill import StopClock
from gradientd.model.driveline import DrivelineModel
from gradientd.model.params import GRAVITY_MPS2, EstimatorSettings, VehicleParams
from gradientd.model.vehicle import FlatRoadModel, ideal_force_n
from gradientd.samples import MAX_FORWARD_GEARS, Estimate, Sample, Status
from gradientd.validate import Section

__all__ = [
    "MassLearner",
    "RobustBatchResult",
    "RobustMethod",
    "RobustOptions",
    "estimate_batch_robust",
    "parse_robust",
    "robust_estimator",
]

_G = GRAVITY_MPS2


@dataclass(frozen=True)
class RobustOptions:
    """Tuning of the robust method (``estimator.robust:``); every value has a default."""

    mass_std_kg: float = 300.0  # prior one-sigma of the mass, at start and after a stop
    mass_drift_kg_per_sqrt_s: float = 0.2  # fuel burn and the like, while excited
    stop_s: float = 3.0  # standstill this long re-opens the mass (people get in or out)
    stop_speed_mps: float = 0.3
    force_noise_n: float = 100.0  # one-sigma error of the high-passed force balance
    excitation_mps2: float = 0.2  # |HP(a)| and |HP(F)|/m needed (same sign) to learn mass
    excitation_time_constant_s: float = 1.0  # the running means (the high-pass)
    max_slip_change_rpm: float = 100.0  # converter slip moving more (engine inertia): no learning
    max_slip_for_learning_rpm: float = 50.0  # converter slipping more: no learning (see step)
    gap_reset_s: float = 2.0  # a longer gap in valid estimates restarts the running means
    shift_settle_s: float = 1.5  # no mass learning this long after a shift ends
    min_learning_gear: int = 1  # gears below this do not teach the mass (large, uncertain dM)
    max_brake_for_learning_bar: float = 0.3  # brake applied: no learning (kb, pushout, lag)
    brake_holdoff_s: float = 2.0  # ... nor this long after (the high-pass remembers it)
    bias_time_constant_s: float = 0.0  # 0: off (b = 0); else the slow running mean of b
    grade_noise_deg: float = 0.3  # one-sigma floor of the gradient (model and sensors)
    max_brake_rate_bar_per_s: float = 40.0  # brake pressure moving faster: invalid; 0: off


def parse_robust(section: Section, vehicle: VehicleParams) -> RobustOptions:
    """Parse ``estimator.robust:`` (the caller finishes the section)."""
    d = RobustOptions()
    n = section.number
    return RobustOptions(
        mass_std_kg=n("mass_std_kg", d.mass_std_kg, gt=0.0, le=vehicle.mass_kg),
        mass_drift_kg_per_sqrt_s=n(
            "mass_drift_kg_per_sqrt_s", d.mass_drift_kg_per_sqrt_s, ge=0.0, le=100.0
        ),
        stop_s=n("stop_s", d.stop_s, gt=0.0, le=3600.0),
        stop_speed_mps=n("stop_speed_mps", d.stop_speed_mps, gt=0.0, le=5.0),
        force_noise_n=n("force_noise_n", d.force_noise_n, gt=0.0, le=1e5),
        excitation_mps2=n("excitation_mps2", d.excitation_mps2, ge=0.0, le=10.0),
        excitation_time_constant_s=n(
            "excitation_time_constant_s", d.excitation_time_constant_s, gt=0.0, le=600.0
        ),
        max_slip_change_rpm=n("max_slip_change_rpm", d.max_slip_change_rpm, gt=0.0, le=1e4),
        max_slip_for_learning_rpm=n(
            "max_slip_for_learning_rpm", d.max_slip_for_learning_rpm, gt=0.0, le=1e4
        ),
        gap_reset_s=n("gap_reset_s", d.gap_reset_s, gt=0.0, le=600.0),
        shift_settle_s=n("shift_settle_s", d.shift_settle_s, ge=0.0, le=60.0),
        min_learning_gear=section.integer(
            "min_learning_gear", d.min_learning_gear, ge=1, le=MAX_FORWARD_GEARS
        ),
        max_brake_for_learning_bar=n(
            "max_brake_for_learning_bar", d.max_brake_for_learning_bar, ge=0.0
        ),
        brake_holdoff_s=n("brake_holdoff_s", d.brake_holdoff_s, ge=0.0, le=600.0),
        bias_time_constant_s=n("bias_time_constant_s", d.bias_time_constant_s, ge=0.0, le=1e6),
        grade_noise_deg=n("grade_noise_deg", d.grade_noise_deg, ge=0.0, le=10.0),
        max_brake_rate_bar_per_s=n(
            "max_brake_rate_bar_per_s", d.max_brake_rate_bar_per_s, ge=0.0, le=1e4
        ),
    )


class MassLearner:
    """Scalar RLS for the mass on high-passed force and acceleration, plus the slow bias."""

    __slots__ = (
        "_a_lp",
        "_f_lp",
        "_r",
        "_s_lp",
        "_t_last",
        "b",
        "m",
        "m0",
        "opt",
        "p_b",
        "p_m",
        "updates",
    )

    def __init__(self, m0: float, opt: RobustOptions, window_s: float, dt_s: float) -> None:
        self.opt = opt
        self.m0 = m0
        # The filtered signals' errors are correlated over the differentiator's window:
        # count one window, not every sample, as an independent observation.
        self._r = opt.force_noise_n**2 * max(1.0, window_s / max(dt_s, 1e-3))
        self.updates = 0
        self.reset()

    def reset(self) -> None:
        self.m = self.m0
        self.p_m = self.opt.mass_std_kg**2
        self.b = 0.0
        self.p_b = 0.0
        self._t_last = -math.inf
        self._a_lp = self._f_lp = self._s_lp = 0.0

    def reopen(self) -> None:
        """After a stop: the mass may have changed by up to mass_std_kg."""
        self.p_m = max(self.p_m, self.opt.mass_std_kg**2)

    def step(
        self,
        t_s: float,
        accel: float,
        force_n: float,
        extra_kg: float,
        may_learn: bool,
        slip_rpm: float = 0.0,
        shift_age_s: float = math.inf,
        brake_age_s: float = math.inf,
    ) -> None:
        """One valid sample: filtered acceleration, known force F (N), converter slip,
        time since the last gear change ended (the end of gear position 7) and since the
        brake was last applied."""
        opt = self.opt
        dt = t_s - self._t_last
        self._t_last = t_s
        # The gear's rotating mass moves to the known side before the high-pass,
        # z = F - dM a = m a + m g sin(theta) + ...: high-passing F and a apart and
        # subtracting the current gear's dM afterwards would mix the old gear's dM into
        # the running means across a shift.
        z = force_n - extra_kg * accel
        # A gear change restarts the means, and keeps restarting them for shift_settle_s:
        # the shift's inertia phase moves the wheel torque where the ECU's torque figure
        # does not show it, and the differentiator's window (and so the lag-matched
        # accelerations) still holds that phase for a while after the shift. (Comparing
        # settled pre- and post-shift samples instead, the ratio step as excitation, was
        # tried: it biased the mass by 10-50 %, the per-gear losses and inertias are not
        # known well enough for that.)
        # The brake likewise: its force (kb p, known to ~15 %) must not stay in the means
        # the first rows after the brake hold-off high-pass against (with the means
        # carried through, a stop after an overtake read 2250 kg as 1700).
        if (
            not dt <= opt.gap_reset_s
            or shift_age_s < opt.shift_settle_s
            or brake_age_s < opt.brake_holdoff_s
        ):
            self._a_lp, self._f_lp, self._s_lp = accel, z, slip_rpm
            return
        w = dt / opt.excitation_time_constant_s
        w = 1.0 if w > 1.0 else w
        self._a_lp += w * (accel - self._a_lp)
        self._f_lp += w * (z - self._f_lp)
        self._s_lp += w * (slip_rpm - self._s_lp)
        # a changing slip means the engine speeds up or slows down against the turbine:
        # its inertia takes or gives torque the ECU figure does not show
        if abs(slip_rpm - self._s_lp) > opt.max_slip_change_rpm:
            may_learn = False
        # An open converter past its coupling point still slips a few hundred rpm and
        # its engine then spins up at its own rate, not the wheels': learn only when it
        # is (nearly) locked, where engine, turbine and wheels move together as dM says.
        if abs(slip_rpm) > opt.max_slip_for_learning_rpm:
            may_learn = False
        ha = accel - self._a_lp
        hf = z - self._f_lp
        ex = opt.excitation_mps2
        # Information about m: the force changed AND the acceleration followed, the same
        # way. An acceleration change without a force change is a gradient change (or a
        # gust); a force change the acceleration does not follow is a driver or cruise
        # controller holding speed against one. Neither teaches the mass.
        if may_learn and abs(ha) >= ex and abs(hf) >= ex * self.m and (ha > 0.0) == (hf > 0.0):
            # HP(F - dM a) = m HP(a) + e
            y = hf
            p = self.p_m
            sv = ha * ha * p + self._r
            nu = y - self.m * ha
            if nu * nu <= 25.0 * sv:  # a 5-sigma outlier teaches nothing
                k = p * ha / sv
                self.m += k * nu
                self.p_m = p - k * ha * p + opt.mass_drift_kg_per_sqrt_s**2 * dt
                self.updates += 1
        m = self.m
        lo, hi = 0.6 * self.m0, 1.8 * self.m0
        self.m = lo if m < lo else (hi if m > hi else (m if m == m else self.m0))
        if self.p_m < 1.0 or self.p_m != self.p_m:
            self.p_m = 1.0

    def learn_bias(self, dt_s: float, residual_n: float) -> None:
        """b <- running mean of the force residual over bias_time_constant_s."""
        tau = self.opt.bias_time_constant_s
        if tau <= 0.0 or not 0.0 < dt_s <= self.opt.gap_reset_s:
            return
        w = dt_s / tau
        w = 1.0 if w > 1.0 else w
        self.b += w * (residual_n - self.b)
        if self.b != self.b:
            self.b = 0.0


class RobustMethod:
    """``method: robust``: the paper's gradient with mass and force bias learned online."""

    __slots__ = (
        "_bp_prev",
        "_brake_coef",
        "_coeffs",
        "_dl",
        "_etas",
        "_front",
        "_grade_floor2",
        "_grade_max",
        "_hold_brake_rate_s",
        "_learn",
        "_m0",
        "_opt",
        "_shift_gear",
        "_stops",
        "_t_bp",
        "_t_brake",
        "_t_brake_rate",
        "_t_shift",
        "_t_valid",
    )

    def __init__(self, vehicle: VehicleParams, settings: EstimatorSettings) -> None:
        opt = settings.options if isinstance(settings.options, RobustOptions) else RobustOptions()
        self._opt = opt
        self._stops = StopClock(opt.stop_s, opt.stop_speed_mps)
        self._m0 = vehicle.mass_kg
        self._dl = DrivelineModel.build(vehicle)
        model = FlatRoadModel.build(vehicle, settings.model)
        self._coeffs = model.coeffs
        self._etas = model.etas
        self._brake_coef = vehicle.brake_coefficient_n_per_bar
        self._grade_max = settings.envelope.max_abs_grade_deg
        # speed samples arrive at about 50 Hz on the bundled DBC (20 ms cycle)
        self._learn = MassLearner(vehicle.mass_kg, opt, settings.filter.window_s, 0.02)
        self._grade_floor2 = math.radians(opt.grade_noise_deg) ** 2
        self._hold_brake_rate_s = settings.filter.window_s  # the window's memory of it
        self._front: Estimator | None = None
        self.reset()

    def bind(self, front: Estimator) -> None:
        self._front = front

    def reset(self) -> None:
        self._learn.reset()
        self._t_valid = -math.inf
        self._t_brake = -math.inf
        self._t_shift = -math.inf
        self._t_bp = self._t_brake_rate = -math.inf
        self._bp_prev = 0.0
        self._shift_gear = -1
        self._stops.reset()

    # -- what was learned (gradientd.service.state keeps it across restarts) -------------
    def learned(self) -> dict[str, float]:
        """The learned mass (with its variance) and force bias, as plain numbers for
        gradientd.service.state: the mass relative to the config's, the bias per unit of it
        (b / m0, m/s^2), and how long the car had been standing (a stop that goes on
        across the restart still re-opens the mass)."""
        lrn = self._learn
        return {
            "mass_ratio": lrn.m / self._m0,
            "mass_var_kg2": lrn.p_m,
            "bias_mps2": lrn.b / self._m0,
            "standing_s": self._stops.standing_s(),
        }

    def restore(self, values: Mapping[str, float], *, reset_load: bool = False) -> None:
        """Start from saved values (gradientd.service.state checked them). reset_load: the car
        stood long enough to be loaded, or to be driven elsewhere (another wind, another
        road): mass and bias stay at their priors (the config's mass with mass_std_kg, no
        bias), which is all this method learns."""
        if reset_load:
            return
        lrn = self._learn
        m0 = self._m0
        if "mass_ratio" in values and "mass_var_kg2" in values:
            # within the learner's own bounds (it never leaves them while learning)
            lrn.m = min(max(values["mass_ratio"] * m0, 0.6 * m0), 1.8 * m0)
            lrn.p_m = max(values["mass_var_kg2"], 1.0)
        if "bias_mps2" in values and self._opt.bias_time_constant_s > 0.0:
            lrn.b = values["bias_mps2"] * m0  # (bias learning off: b stays 0)
        self._stops.restore(values.get("standing_s", 0.0))

    @property
    def mass_kg(self) -> float:
        """The current mass estimate, kg."""
        return self._learn.m

    @property
    def bias_n(self) -> float:
        """The current lumped force bias, N (0 unless bias learning is on)."""
        return self._learn.b

    @property
    def learner(self) -> MassLearner:
        """The mass and bias learner (its updates, variance)."""
        return self._learn

    def _force_and_learn(self, row: FrontRow, gear: int) -> tuple[float, float]:
        """The known force F and rotating mass dM of this row; one mass-learning step."""
        lrn = self._learn
        opt = self._opt
        t, v = row.t_s, row.speed_mps
        # 1. the known force from the paper's lag-matched flat-road acceleration:
        #    m0 (a_flat + eta) = F_ideal - kb bp - (A + B v + C v^2), see gradientd.model.vehicle
        m0 = self._m0
        dl = self._dl
        ca = self._coeffs[0]
        am = row.accel_measured_mps2
        brake = row.brake_bar
        bp = brake if brake > 0.0 else 0.0
        # lock-up assumed (no engine speed mapped) gives mu = 1: coupled
        coupled = row.mu <= 1.0
        if dl.params.calibrated:
            kb_bp = bp * self._brake_coef
            ideal = ideal_force_n(row.accel_flat_mps2, self._etas[gear], kb_bp, v, m0, self._coeffs)
            force = dl.net_force(ideal, v, gear, kb_bp, self._coeffs)
            extra = dl.extra_mass_kg(gear, True)  # fluid coupling keeps the engine near-tied
        else:
            # the paper's losses (m0 eta as a force), no rotating inertia
            force = m0 * row.accel_flat_mps2 + ca
            extra = 0.0
        # 2. learn
        may_learn = (
            coupled and t - self._t_brake >= opt.brake_holdoff_s and gear >= opt.min_learning_gear
        )
        lrn.step(t, am, force, extra, may_learn, row.slip_rpm, t - self._t_shift, t - self._t_brake)
        return force, extra

    def step(self, row: FrontRow) -> Estimate:
        """The learning step on the front end's (gated, lag-matched) row."""
        lrn = self._learn
        opt = self._opt
        t, v = row.t_s, row.speed_mps
        brake = row.brake_bar
        gear = row.gear
        # a stop long enough for people to get in re-opens the mass (all at once)
        if self._stops.advance(t, v) > 0.0:
            lrn.reopen()
        if brake > opt.max_brake_for_learning_bar:
            self._t_brake = t
        if gear != self._shift_gear:  # every row sees the gear, shifting (7) or not
            self._shift_gear = gear
            self._t_shift = t
        # Brake pressure moving fast: the pressure held here is not in step with the force
        # at the wheels (master cylinder, not calipers; held up to one message cycle), and
        # the lag-matched window then holds a brake force the wheels did not see.
        rate = opt.max_brake_rate_bar_per_s
        if rate > 0.0:
            fast, self._t_bp, self._bp_prev = rate_exceeded(
                t, brake, self._t_bp, self._bp_prev, rate
            )
            if fast:
                self._t_brake_rate = t
        status = row.status
        if status == Status.VALID and t - self._t_brake_rate < self._hold_brake_rate_s:
            status = Status.OUTSIDE_ENVELOPE
        am = row.accel_measured_mps2
        af = row.accel_flat_mps2
        if status != Status.VALID:
            return Estimate(
                t, 0.0, False, status, v, am, af, 0.0, lrn.m, row.stale_signal, row.reason, 0,
                0.0, row.suspect,
            )  # fmt: skip
        force, extra = self._force_and_learn(row, gear)
        m0 = self._m0
        ca = self._coeffs[0]
        m = lrn.m
        resid = force - ca * m / m0 - (m + extra) * am  # = m g sin(theta) + b
        lrn.learn_bias(t - self._t_valid, resid)
        self._t_valid = t
        # 3. the output: the paper's direct inversion with the learned m and b
        x = (resid - lrn.b) / (m * _G)
        x = 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)
        grade_rad = math.asin(x)
        grade = math.degrees(grade_rad)
        # one-sigma: the mass's uncertainty propagated, plus the model's noise floor
        dsm = (ca / m0 + am + _G * x) / (m * _G)
        var = self._grade_floor2 + dsm * dsm * lrn.p_m
        cos = math.cos(grade_rad)
        std = math.degrees(math.sqrt(var) / (cos if cos > 1e-3 else 1e-3))
        if not (math.isfinite(grade) and math.isfinite(std)) or abs(grade) > self._grade_max:
            if self._front is not None:
                self._front.mark_envelope(t)
            return Estimate(t, 0.0, False, Status.OUTSIDE_ENVELOPE, v, am, af, 0.0, m, None)
        return Estimate(t, grade, True, Status.VALID, v, am, af, std, m, None)


def robust_estimator(vehicle: VehicleParams, settings: EstimatorSettings) -> Estimator:
    """The streaming estimator of the robust method."""
    return Estimator(vehicle, settings, RobustMethod(vehicle, settings))


RobustBatchResult = MethodBatchResult  # the robust method's batch result (source 0)


def estimate_batch_robust(
    samples: Sequence[Sample], vehicle: VehicleParams, settings: EstimatorSettings
) -> RobustBatchResult:
    """Batch twin: the numpy front end, then the same recursion over its rows.

    The recursion is sequential by nature (each step depends on the last), so it runs
    row by row over the front end's arrays. Agrees with streaming to the front end's
    batch/streaming agreement (the method's own envelope hold-off is not fed back into
    the batch front end: it only follows a gradient beyond max_abs_grade_deg).
    """
    front = front_end_batch(samples, vehicle, settings)
    step = RobustMethod(vehicle, settings).step
    return walk_rows(front, lambda _i, row: step(row))
