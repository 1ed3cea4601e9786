"""The fusion method (``method: fusion``, issue #13): force balance + the ESC accelerometer.

Two relations hold between the road gradient theta and what the bus carries:

- kinematics: the ESC accelerometer measures specific force along the body's x axis,

      f_x = dv/dt + g sin(theta) + o + g p(t) - ...,

  o the mounting angle (g sin d) plus the sensor's bias, p the body pitch against the
  road (squat under drive, dive under braking; a damped second-order response to the
  acceleration, ~1-1.5 Hz), and the sensor's filter delay. It does not care about mass,
  wind, rolling resistance or torque errors;
- the force balance (the paper's eq. (2) with the driveline of gradientd.model.driveline),

      (m + dM) dv/dt + m g sin(theta) = F - A m / m0 - b,

  with F the known forces (driveline, brake, B v + C v^2) and b what the model does not
  know (headwind, rolling resistance, torque bias). It does not care about pitch,
  vibration or mounting. b is learned in three shapes over speed: a constant, a part
  growing with v (a headwind's 2 C v w) and a power P, a force P / v (accessories the
  torque signal leaves out, an A/C compressor, the alternator's load; what the driveline
  model gets wrong at low engine speed). The last is large at low speed, where the
  launches teach the mass, and small at cruise, where the constant is learned: as part
  of the constant, the difference was read as mass (7 % on the simulator's long mixed
  drive). It does not follow a compressor clutching in and out within seconds.

Dividing the second by m and subtracting the first removes the gradient: the accelerometer
reads the non-gravitational force per unit mass, f_x = (F - dM a - A m/m0 - b)/m + o + g p,
so the mass becomes observable from ordinary driving (any change of F, not only rare clean
transients) and b from the rest. A Kalman filter (`gradientd.estimation.kalman`) over

    x = [s = g sin(theta), o, beta = b / m, th = m0 / m, kappa (pitch), tau (delay),
         eps (tyre slip), beta1 (bias per m/s), P (accessory power)]

takes two lag-matched measurements per update: the kinematic one
z_k = slope(integral f_x) - slope(v) = s + o + kappa P - tau J and the force balance
a_meas = th phi - A/m0 - beta - s, phi = (F - dM a_meas) / m0. Both sides of each go
through the same least-squares window (gradientd.estimation.filters: lag ~window/2), so every
term carries the same lag and none of them reads a transient as gradient; P is the
pitch filter driven by the lag-matched acceleration (a linear filter commutes with the
window), J = d z_k/dt the regressor of the accelerometer's delay against the wheel
speeds. The states other than s are random walks with small noise; the gradient's is
a random walk in distance (roads change per metre, not per second: at rest it stays).

What the signals cannot tell apart stays a prior: o and beta enter only as o - beta
(a constant force per unit mass and a constant accelerometer offset are the same
reading), so o comes from the config (``accel_offset_mps2``, measured standing on a
level floor or by ``gradientd calibrate``) with its one-sigma, and what is learned
online is kept across restarts (gradientd.service.state). Torque scale and mass are one
product in every force the torque makes: a torque signal k % high reads as a mass
k % high (it is the mass that makes the gradient right with that torque).

Output, every vehicle_speed row: with a fresh, valid accelerometer the gradient is the
kinematic one with the learned offset, pitch and delay, blended with the force balance
by their noise (source FUSED; KINEMATIC where the force balance is not valid: below the
speed gate, at rest, during shifts, braking hard...); without it (missing, stale,
flagged invalid: NaN) the sensorless force balance (source FORCE_BALANCE): the robust
method (gradientd.estimation.robust) when it knows the mass better, else the force
balance with the mass and bias learned while the accelerometer was there. The one-sigma
is the filter's own (parameter covariance and measurement noise), checked against the
truth by scripts/compare-methods.py.

Lag: the lag-matched window describes the road of ~window/2 + the sensor's delay ago
(~0.3 s). Roads change their gradient at a steady rate through vertical curves (parabolic
crests and sags, d theta/ds constant), so the kinematic output is carried forward over
that lag along its own trend (its least-squares slope over trend_window_s, less a dead
band that keeps an even road's noise out): zero lag through a curve, the window's lag
where the gradient does not change. The lead is reported apart (Estimate.lead_deg), so
grade_deg - lead_deg is the lag-matched estimate, what a map places where the car was
(gradientd.fleet.mapmatch). The force-balance fallback has no such lead (it is the
robust method's output).

Its parts: gradientd.estimation.fusion_options (``estimator.fusion:``), fusion_state
(the state vector and what is kept across restarts), fusion_filter (one filter update:
the two measurements, their models and noise), fusion_checks (the accelerometer frozen
or disagreeing with the force balance), fusion_batch (the batch twin).
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque

from gradientd.estimation.filters import rate_exceeded
from gradientd.estimation.frontend import Estimator, FrontRow
from gradientd.estimation.fusion_checks import AccelGainCheck, DisagreementCheck, FrozenCheck
from gradientd.estimation.fusion_filter import FusionFilter
from gradientd.estimation.fusion_gnss import GnssAltitude
from gradientd.estimation.fusion_noise import RoadNoise
from gradientd.estimation.fusion_options import FusionOptions, parse_fusion
from gradientd.estimation.fusion_state import (
    _BH,
    _EPS,
    _H,
    _K,
    _O,
    _TAU,
    _TH,
)
from gradientd.estimation.kinematics import KinematicPath, LineSums
from gradientd.estimation.robust import RobustMethod
from gradientd.estimation.standstill import StopClock
from gradientd.model.driveline import MIN_SPEED_FOR_POWER_LOSS_MPS, DrivelineModel
from gradientd.model.params import GRAVITY_MPS2, EstimatorSettings, VehicleParams
from gradientd.model.vehicle import FlatRoadModel, ideal_force_n
from gradientd.samples import Estimate, Gear, Signal, Status

__all__ = [
    "FORCE_BALANCE",
    "FUSED",
    "KINEMATIC",
    "FusionMethod",
    "FusionOptions",
    "fusion_estimator",
    "parse_fusion",
]

_G = GRAVITY_MPS2
_DEG = math.pi / 180.0
_ACCEL = Signal.LONGITUDINAL_ACCEL
_ALT = Signal.ALTITUDE
_FIX = Signal.GNSS_FIX
_NAN = math.nan
_VALID = Status.VALID
_IMPLAUSIBLE = Status.IMPLAUSIBLE_INPUT
_DISAGREEMENT = "accel_force_balance"  # the reason of an IMPLAUSIBLE_INPUT: the two disagree
_REVERSE = int(Gear.REVERSE)
# the front end's plausibility reasons that make the wheel speed itself suspect: the
# kinematic side differentiates it, so it is not used either (a speed unit confused, a
# frozen or saturated sensor show as the wheels against the engine through the ratio).
# Not cvt_ratio: a CVT's ratio leaves its configured range on clean drives (the Civic's
# motorway and kickdown: 10-31 coverage points; scripts/clean-compare.py).
_SPEED_REASONS = frozenset({"wheel_speeds", "gear_ratio"})

# Estimate.source (GradientSource in dbc/gradientd.dbc): where a valid gradient came from.
FORCE_BALANCE = 0  # the sensorless force balance (paper, robust; fusion's fallback)
FUSED = 1  # accelerometer and force balance
KINEMATIC = 2  # accelerometer and wheel speeds only (force balance not valid here)


class FusionMethod(FusionFilter):
    """``method: fusion``: the gradient from the accelerometer and the force balance."""

    __slots__ = (
        "_a0",
        "_bp_prev",
        "_ca",
        "_coeffs",
        "_disagree",
        "_dist",
        "_dl",
        "_etas",
        "_fd_r",
        "_front",
        "_frozen",
        "_gain",
        "_gear_prev",
        "_gnss",
        "_gust_tau",
        "_k_env_hold",
        "_kb",
        "_kin",
        "_kp",
        "_lead_last",
        "_m0",
        "_max_accel",
        "_max_s",
        "_named",
        "_noise",
        "_opt",
        "_prior",
        "_q",
        "_r_corr",
        "_ratios",
        "_robust",
        "_s_last",
        "_seen_accel",
        "_stale_a",
        "_stops",
        "_t_bp",
        "_t_brake_rate",
        "_t_env_k",
        "_t_gear",
        "_t_prev",
        "_tr",
        "_tr_sums",
        "_var_last",
        "_window_s",
        "level_road",
    )

    def __init__(self, vehicle: VehicleParams, settings: EstimatorSettings) -> None:
        opt = settings.options if isinstance(settings.options, FusionOptions) else FusionOptions()
        self._opt = opt
        self._stops = StopClock(opt.stop_s, opt.stop_speed_mps, opt.mass_change_full_s)
        self._m0 = vehicle.mass_kg
        self._dl = DrivelineModel.build(vehicle)
        model = FlatRoadModel.build(vehicle, settings.model)
        self._coeffs = model.coeffs
        self._ca = model.coeffs[0]
        self._a0 = self._ca / vehicle.mass_kg
        self._etas = model.etas
        self._ratios = model.ratios
        self._fd_r = vehicle.final_drive_ratio / vehicle.tyre_radius_m
        self._kb = vehicle.brake_coefficient_n_per_bar
        self._robust = RobustMethod(vehicle, dataclasses.replace(settings, options=opt.fallback))
        flt = settings.filter
        self._window_s = flt.window_s
        self._kin = KinematicPath(
            flt.window_s,
            flt.max_samples,
            max(settings.warmup_s, 0.5 * flt.window_s),
            settings.staleness(Signal.VEHICLE_SPEED),
            opt.min_speed_mps,
            opt.rest_settle_s,
            opt.rest_tolerance_mps2,
            opt.pitch_freq_hz,
            opt.pitch_damping,
        )
        self._kin.set_short_window(opt.short_window_s)
        # the trend's window of kinematic output rows (t, s, 0, 0) and their line's sums
        self._tr: deque[tuple[float, float, float, float]] = deque()
        self._tr_sums = LineSums()
        self._stale_a = settings.staleness(_ACCEL)
        self._max_accel = opt.max_abs_accel_mps2
        self._k_env_hold = settings.envelope.holdoff_s
        # the front end's envelope on the gradient holds for the kinematic side too
        self._max_s = _G * math.sin(math.radians(settings.envelope.max_abs_grade_deg))
        self._frozen = FrozenCheck(opt.frozen_s, opt.min_speed_mps)
        self._gain = AccelGainCheck(
            opt.gain_highpass_s,
            opt.gain_time_constant_s,
            opt.gain_min_excitation_mps2,
            opt.gain_min,
            opt.gain_max,
            opt.gain_min_correlation,
            opt.max_abs_fx_mps2,
            opt.gain_hold_s,
        )
        self._disagree = DisagreementCheck(
            opt.max_disagreement_mps2,
            opt.disagreement_min_s,
            opt.disagreement_hold_s,
            opt.disagreement_isolate_s,
        )
        # the lag-matched measurements' errors are correlated over the window: count one
        # window, not every update, as an independent observation
        self._r_corr = max(1.0, flt.window_s / opt.update_period_s)
        k0 = _G * _DEG * opt.pitch_deg_per_mps2
        sk = _G * _DEG * opt.pitch_std_deg_per_mps2
        o_std = max(opt.accel_offset_std_mps2, opt.accel_offset_floor_std_mps2)
        self._prior: tuple[tuple[float, float], ...] = (
            (0.0, 1.0),  # s: up to ~6 deg; set from the first measurement
            (opt.accel_offset_mps2, o_std * o_std),
            (0.0, opt.bias_std_mps2**2),
            (1.0, (opt.mass_std_kg / vehicle.mass_kg) ** 2),
            (k0, sk * sk),
            (opt.accel_delay_s, opt.accel_delay_std_s**2),
            (opt.tyre_slip_per_mps2, opt.tyre_slip_std_per_mps2**2),
            (0.0, opt.bias_speed_std_per_s**2),
            (0.0, opt.accessory_power_std_w**2),
            (0.0, opt.bias_gust_std_mps2**2),
        )
        # GNSS altitude where mapped: the offset's absolute reference (fusion_gnss)
        self._gnss: GnssAltitude | None = None
        if _ALT in settings.mapped_signals:
            self._gnss = GnssAltitude(
                _H, _BH, opt.gnss_altitude_std_m, opt.gnss_altitude_tau_s,
                opt.gnss_altitude_noise_m, opt.gnss_gap_s,
            )  # fmt: skip
            self._prior += self._gnss.prior()
        self._gust_tau = opt.bias_gust_time_constant_s
        self._noise = RoadNoise(opt.noise_time_constant_s)
        # random-walk noise per second (the gradient's is per metre)
        self._q = (
            0.0,
            (opt.accel_offset_drift_mps2_per_sqrt_h**2) / 3600.0,
            opt.bias_drift_mps2_per_sqrt_s**2,
            (opt.mass_drift_kg_per_sqrt_s / vehicle.mass_kg) ** 2,
            0.0,
            0.0,
            0.0,
            opt.bias_speed_drift_per_s_sqrt_s**2,
            opt.accessory_power_drift_w_per_sqrt_s**2,
            0.0,  # the gusts: a Gauss-Markov state (decayed in _update)
        )
        self._front: Estimator | None = None
        # calibration only (gradientd.calibration.fusion): the road is level
        self.level_road = False
        self.reset()

    # -- the Method interface ---------------------------------------------------
    def bind(self, front: Estimator) -> None:
        # (the fallback is not bound: its own envelope hold-off would feed back into the
        # front end's statuses, which the batch twin's precomputed front end cannot)
        self._front = front

    def reset(self) -> None:
        self._robust.reset()
        self._kin.reset()
        self._new_filter()
        self._t_prev = -math.inf
        self._t_upd = -math.inf
        self._t_env_k = -math.inf
        self._t_gear = -math.inf
        self._t_bp = self._t_brake_rate = -math.inf
        self._bp_prev = 0.0
        self._phi_lp = 0.0
        self._t_phi = -math.inf
        self._phi_excited = False
        self._gear_prev: int | None = None
        self._dist = 0.0
        self._dist_kf = 0.0
        self._dist_h = 0.0
        self._s_last = 0.0
        self._lead_last = 0.0
        self._var_last = math.inf
        self._stops.reset()
        self._kp = 0.0
        self._seen_accel = False
        self._named: Signal | None = None  # Estimate.suspect of the latest row
        self.k_updates = 0
        self.f_updates = 0
        self._disagree.reset()
        self._frozen.reset()
        self._gain.reset()
        self._noise.reset()
        self._tr.clear()
        self._tr_sums.resum(())

    @property
    def disagreements(self) -> int:
        """How often the accelerometer disagreed with the force balance (each time once)."""
        return self._disagree.count

    @property
    def accel_gain_check(self) -> AccelGainCheck:
        """The accelerometer's range and fast-part check (its failures, latest gain)."""
        return self._gain

    # -- per row ------------------------------------------------------------------
    def step(self, row: FrontRow) -> Estimate:
        front = self._front
        if front is None:
            return self.step_with_accel(row, math.nan, -math.inf)
        # flagged invalid by the sender (LongAccelValid = 0 -> NaN): as if absent
        f_x = math.nan if front.invalid(_ACCEL) else front.value(_ACCEL)
        if self._gnss is None:
            return self.step_with_accel(row, f_x, front.updated_s(_ACCEL))
        t_alt = front.updated_s(_ALT)
        alt = fix = _NAN
        if t_alt > self._gnss.t_s:  # a new altitude (else only its age counts)
            t_fix = front.updated_s(_FIX)
            # the fix code: NaN where not mapped (the altitude alone), 0 where flagged invalid
            if t_fix != -math.inf:
                fix = 0.0 if front.invalid(_FIX) else front.value(_FIX)
            alt = _NAN if front.invalid(_ALT) else front.value(_ALT)
        return self.step_with_accel(row, f_x, front.updated_s(_ACCEL), alt, t_alt, fix)

    def _traction(self, row: FrontRow, f_x: float, fresh: bool) -> float:
        """The tyres' longitudinal force per unit mass, for their slip: what the
        accelerometer reads is the non-gravitational force per unit mass, (F_tyres - air
        and rolling resistance) / m, so F_tyres / m = f_x + (A + B v + C v^2) / m0, in
        step with the wheels (the torque signal leads them, and is a model: at a
        kickdown's lift-off that read as a degree); without it, the driveline's force
        less the brakes'."""
        if fresh:
            v = row.speed_mps
            c = self._coeffs
            return f_x + (c[0] + c[1] * v + c[2] * v * v) / self._m0
        drive = row.torque_nm * row.mu * row.ratio * self._fd_r if row.model_gear >= 0 else 0.0
        bp = row.brake_bar if row.brake_bar > 0.0 else 0.0
        return (drive - bp * self._kb) / self._m0

    def _force(self, row: FrontRow) -> tuple[float, float]:
        """(phi, its variance): the known force per unit mass m0, F - dM a, of a valid row;
        sets self._kp, d phi / d P of the accessory power the torque signal leaves out."""
        m0 = self._m0
        g = row.model_gear
        v = row.speed_mps
        am = row.accel_measured_mps2
        bp = row.brake_bar if row.brake_bar > 0.0 else 0.0
        kb_bp = bp * self._kb
        dl = self._dl
        opt = self._opt
        af = row.accel_flat_mps2
        if dl.params.calibrated:
            ideal = ideal_force_n(af, self._etas[g], kb_bp, v, m0, self._coeffs)
            force = dl.net_force(ideal, v, g, kb_bp, self._coeffs)
            extra = dl.extra_mass_kg(g, True)
        else:
            force = m0 * af + self._ca
            ideal = force + kb_bp
            extra = 0.0
        # an accessory's power P, taken from the engine while geared: -P / v at the wheels
        # (capped at low speed as the driveline's own accessory_power_w)
        self._kp = -1.0 / (m0 * max(abs(v), MIN_SPEED_FOR_POWER_LOSS_MPS)) if dl.ratio[g] else 0.0
        sig = opt.force_noise_mps2
        eb = opt.brake_force_error * kb_bp / m0
        # the driveline's efficiency per gear is known to a few per cent
        ed = opt.drive_force_error * abs(ideal - kb_bp) / m0
        var = sig * sig + eb * eb + ed * ed
        if row.mu > 1.0:
            ec = opt.converter_force_error * (row.mu - 1.0) / row.mu * abs(ideal) / m0
            var += ec * ec
        return (force - extra * am) / m0, var

    def step_with_accel(
        self,
        row: FrontRow,
        f_x: float,
        f_x_t_s: float,
        alt_m: float = _NAN,
        alt_t_s: float = -math.inf,
        fix: float = _NAN,
    ) -> Estimate:
        """`step` with the accelerometer's (and GNSS altitude's and fix's) held value and
        time given (the batch twin's); the estimate names the input no longer trusted."""
        est = self._step_row(row, f_x, f_x_t_s, alt_m, alt_t_s, fix)
        named = self._named
        if named is not est.suspect:
            return dataclasses.replace(est, suspect=named)
        return est

    def _step_row(
        self, row: FrontRow, f_x: float, f_x_t_s: float, alt_m: float, alt_t_s: float, fix: float
    ) -> Estimate:
        opt = self._opt
        t, v = row.t_s, row.speed_mps
        dt = t - self._t_prev
        self._t_prev = t
        if self._gnss is not None:
            self._gnss.observe(t, alt_m, alt_t_s, fix)
        fresh = math.isfinite(f_x) and t - f_x_t_s <= self._stale_a
        # a frozen reading (a substitute value, a hung sensor) while the car moves: road
        # and engine vibration make a live accelerometer change from sample to sample
        fresh = self._frozen.fresh(t, f_x, fresh, v)
        if fresh:
            self._seen_accel = True
            self._gain.reading(t, f_x)
        hint = row.accel_measured_mps2 if row.have_slopes else 0.0
        traction = self._traction(row, f_x, fresh)
        kin = self._kin.advance(t, v, f_x, fresh, traction, hint, fresh)
        kf = self._kf
        x = kf.x
        if 0.0 < dt <= 1.0:
            step_m = abs(v) * dt
            self._dist += step_m
            self._dist_kf += step_m
            self._dist_h += -step_m if row.gear == _REVERSE else step_m
        # a stop long enough for people to get in re-opens the mass, by its length
        due = self._stops.advance(t, v)
        if due > 0.0:
            kf.add_noise(_TH, (opt.mass_change_std_kg / self._m0) ** 2 * due)
        if row.gear != self._gear_prev:
            self._gear_prev = row.gear
            self._t_gear = t
        # the kinematic measurement z = s + o + kappa P - tau J - eps Q
        k_ok = False
        speed_bad = row.status is _IMPLAUSIBLE and row.reason in _SPEED_REASONS
        if speed_bad:
            self._t_env_k = t
            self._gain.gap()
        elif kin.moving and row.gear != _REVERSE and t - self._t_gear >= opt.shift_settle_s:
            # the accelerometer's fast part against dv/dt's, both lag-matched (reversing,
            # the unsigned wheel speed's dv/dt has the opposite sign: the gain reads -1; a
            # shift shakes the driveline, and the wheels' dv/dt with it, for a moment)
            self._gain.step(t, kin.accel_mps2, kin.z + kin.accel_mps2)
        else:
            self._gain.gap()
        accel_bad = self._gain.holding(t)
        if kin.valid:
            if abs(kin.accel_mps2) > self._max_accel:
                self._t_env_k = t
            k_ok = t - self._t_env_k >= self._k_env_hold and not (
                kin.moving and row.gear == _REVERSE
            )
        # the force balance a_meas = th phi - A/m0 - beta - s, where the front end says valid
        f_ok = (
            row.status is _VALID
            and row.model_gear >= 0
            and t - self._t_gear >= opt.shift_settle_s
            and not self._brake_moving(t, row.brake_bar)
        )
        phi = var_f = 0.0
        if f_ok:
            phi, var_f = self._force(row)
            self._excite(t, phi)
        zk = kin.z
        h_k = ((_O, 1.0), (_K, kin.pitch_reg), (_TAU, -kin.delay_reg), (_EPS, -kin.slip_reg))
        r_km = self._r_k_model(v)
        var_hk = s_f = _NAN  # (computed once a row where both sides are valid)
        apart = False
        if k_ok and f_ok and self._kf_ready:
            # an accelerometer the sender does not flag but that reads nonsense (stuck, a
            # substitute value, a fault): the two gradients disagree, for a while, by far
            # more than their one-sigmas allow; then it is not used for a while
            x = self._kf.x
            kf = self._kf
            s_k = zk - x[_O] - kin.pitch_reg * x[_K] + kin.slip_reg * x[_EPS]
            phi_p = self._phi_p(phi)
            s_f = self._force_pred(phi_p, v) - row.accel_measured_mps2
            # the road's noise: how much the two gradients' difference shakes beyond
            # what their noise models allow (gradientd.estimation.fusion_noise)
            if row.mu <= 1.0 and v >= opt.noise_min_speed_mps:
                self._noise.step(t, s_k - s_f, r_km + var_f)
            else:  # a launch, the converter multiplying: not the road's noise
                self._noise.idle(t)
            # (the modelled noise only: a sensor fault's step would read as road noise
            # and widen the check's own threshold until it never trips)
            var_hk = kf.variance(h_k)
            spread = var_hk + r_km + var_f
            spread += kf.variance(self._h_bias(phi_p, v))
            self._disagree.step(t, s_k, s_f, spread, phi_p)
            apart = self._disagree.apart
        else:
            self._noise.idle(t)
        # not believed now: failed its own checks, or disagreed with the force balance
        disagreeing = self._disagree.holding()
        accel_held = accel_bad or disagreeing
        # the input named (Estimate.suspect): the front end's failed check where it names
        # one, else the accelerometer where its own checks set it aside or a lasting
        # disagreement isolated its offset (a plain disagreement names neither side)
        named = row.suspect
        if named is None and (
            accel_bad or self._frozen.stuck or (disagreeing and self._disagree.isolated(t))
        ):
            named = _ACCEL
        self._named = named
        k_ok = k_ok and not accel_held
        if disagreeing and not accel_bad and not self._disagree.isolated(t):
            # Two views of one gradient contradict each other and neither failed a check
            # of its own: an accelerometer that tracks dv/dt (its gain, sign and delay
            # checked) against a force balance whose torque, brake or mass may be the
            # wrong one. Two witnesses cannot say which one lies, so neither is believed
            # until they agree again, or the disagreement isolates the accelerometer's
            # offset: invalid, not the force balance alone (issue #25: a flipped or
            # frozen torque was published VALID from the force balance).
            return self._disputed(t, v, row)
        if apart and not disagreeing and not accel_bad:
            # apart, not latched yet (disagreement_min_s), the accelerometer not set aside
            # by its own checks: neither side is believed for now; the grade from before
            # they parted is held where it can be (right whichever side went wrong).
            # Fused, a brake stuck on (it enters the force balance when its pressure
            # settles, ~2 m/s^2 off) was published VALID for the half second before the
            # latch; the kinematic side alone follows a noisy or sign-flipped
            # accelerometer before its gain check trips.
            held = self._held(t, v, row.accel_measured_mps2, row.accel_flat_mps2)
            return held if held is not None else self._disputed(t, v, row)
        if k_ok and t - self._t_upd >= opt.update_period_s:
            # the window already delays the wheel speeds by the current tau: the filter
            # sees z - tau J, the model's z without that correction
            zk_tau = zk - self._kin.delay_s * kin.delay_reg
            # the mass learns only where the converter is not multiplying or slipping much
            # (its chart and the engine's spin-up are outside the model there)
            f_learn = f_ok and row.mu <= 1.0
            self._update(t, zk_tau, h_k, f_learn, phi, var_f, row.accel_measured_mps2, v)
            x = self._kf.x
            var_hk = s_f = _NAN  # the filter moved
        am_f = row.accel_measured_mps2
        af = row.accel_flat_mps2
        if k_ok and self._kf_ready:
            # (the delay is matched in the window itself, not by a noisy -tau J term)
            s = zk - x[_O] - kin.pitch_reg * x[_K] + kin.slip_reg * x[_EPS]
            r_k = r_km + self._noise.excess
            var = (self._kf.variance(h_k) if var_hk != var_hk else var_hk) + r_k
            source = KINEMATIC
            # the kinematic side describes the instant the window's lag plus the
            # accelerometer's delay ago (the wheel speeds are delayed to match it)
            lag = kin.lag_s + self._kin.delay_s
            w = 0.0
            if f_ok:
                if s_f != s_f:
                    s_f = self._force_pred(self._phi_p(phi), v) - am_f
                w = r_k / (r_k + var_f)
                s += w * (s_f - s)
                var *= 1.0 - w
                source = FUSED
                lag -= w * self._kin.delay_s  # the force balance is not delayed
            if self._noise.excess > 0.0:
                # a rough road: what still shakes the output is smoothed over distance
                walk = opt.grade_walk_mps2_per_sqrt_m
                ds = abs(v) * dt if 0.0 < dt <= 0.2 else 0.0
                s = self._noise.smooth(t, s, ds, 1.0 - w, walk * walk, self._window_s)
            if opt.short_window_s > 0.0:
                # the slow part fused, the fast part from the short kinematic window where
                # it stands out of its noise (soft threshold: a sharp dip or crest, not
                # vibration)
                dz = kin.z_short - zk
                thr = opt.short_window_threshold_mps2
                s += dz - thr if dz > thr else (dz + thr if dz < -thr else 0.0)
            lead = lag * self._trend(t, s) if opt.trend_window_s > 0.0 else 0.0
            s += lead
            if abs(s) <= self._max_s:
                self._s_last, self._var_last, self._lead_last = s, var, lead
                self._dist = 0.0
                return self._estimate(t, v, am_f, af, s, var, source, lead)
            # a gradient no road has: the kinematic side is not used for the hold-off
            self._t_env_k = t
        if self._tr:
            self._tr.clear()
            self._tr_sums.resum(())
        if fresh and not speed_bad and not accel_held and self._var_last < math.inf:
            # the gradient held across the few metres where the wheel speeds are no good
            held = self._held(t, v, am_f, af)
            if held is not None:
                return held
        if f_ok and self._seen_accel:
            # the force balance with what the accelerometer taught (mass, bias) while that
            # is better known than the sensorless method's mass and its unlearned bias
            # (the learned bias drifts while the accelerometer is away)
            th = x[_TH]
            phi_p = self._phi_p(phi)
            s_f = self._force_pred(phi_p, v) - am_f
            var_p = self._kf.variance(self._h_bias(phi_p, v))
            lrn = self._robust.learner
            rob_var = (th * phi * self._m0 / lrn.m) ** 2 * lrn.p_m / (lrn.m * lrn.m)
            if var_p < rob_var + self._bias_prior_var(v):
                return self._estimate(t, v, am_f, af, s_f, var_p + var_f, FORCE_BALANCE)
        # the sensorless method (it learns only on the rows it sees: those without the
        # accelerometer, where it is the answer); the mass it reports is the better known
        rob = self._robust.step(row)
        if self._seen_accel and self._mass_var_kg2() < self._robust.learner.p_m:
            return dataclasses.replace(rob, mass_kg=self.mass_kg)
        return rob

    def _held(self, t: float, v: float, am: float, af: float) -> Estimate | None:
        """The last gradient held, its variance grown by the grade's random walk over the
        distance since (None once beyond hold_max_std_mps2)."""
        opt = self._opt
        walk = opt.grade_walk_mps2_per_sqrt_m
        var = self._var_last + walk * walk * self._dist
        if var <= opt.hold_max_std_mps2**2:
            return self._estimate(t, v, am, af, self._s_last, var, KINEMATIC, self._lead_last)
        return None

    def _disputed(self, t: float, v: float, row: FrontRow) -> Estimate:
        """No VALID: the accelerometer and the force balance disagree (neither named)."""
        return Estimate(
            t, 0.0, False, _IMPLAUSIBLE, v, row.accel_measured_mps2,
            row.accel_flat_mps2, 0.0, self.mass_kg, None, _DISAGREEMENT,
        )  # fmt: skip

    def _trend(self, t: float, s: float) -> float:
        """ds/dt of the kinematic output (before its own lead), over the last
        trend_window_s of consecutive kinematic rows, shrunk by the dead band: 0 on an even
        road, the rate through a vertical curve less the band (m/s^3)."""
        opt = self._opt
        rows, sums = self._tr, self._tr_sums
        row = (t, s, 0.0, 0.0)
        rows.append(row)
        sums.add(*row)
        win = opt.trend_window_s
        cut = t - win
        while rows[0][0] < cut:
            sums.drop(*rows.popleft())
        if len(rows) < 3 or t - rows[0][0] < 0.5 * win:
            return 0.0
        if sums.stale():
            sums.resum(rows)
        rate = sums.slopes()[1]
        band = opt.trend_deadband_mps3
        return rate - band if rate > band else (rate + band if rate < -band else 0.0)

    def _brake_moving(self, t: float, brake_bar: float) -> bool:
        """Brake pressure moving faster than max_brake_rate_bar_per_s (or within one window
        of it): the pressure held here is not in step with the force at the wheels (master
        cylinder, not calipers; held up to one message cycle), the robust method's gate."""
        rate = self._opt.fallback.max_brake_rate_bar_per_s
        if rate > 0.0:
            fast, self._t_bp, self._bp_prev = rate_exceeded(
                t, brake_bar, self._t_bp, self._bp_prev, rate
            )
            if fast:
                self._t_brake_rate = t
        return t - self._t_brake_rate < self._window_s


def fusion_estimator(vehicle: VehicleParams, settings: EstimatorSettings) -> Estimator:
    """The streaming estimator of the fusion method."""
    return Estimator(vehicle, settings, FusionMethod(vehicle, settings))
