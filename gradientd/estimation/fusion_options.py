"""The fusion method's options (``estimator.fusion:``): `FusionOptions` and `parse_fusion`.

Every value has a default; the config may set any of them within the bounds of `_BOUNDS`
(validated once at config load, errors naming the key); ``fallback:`` takes the robust
method's keys (gradientd.estimation.robust). What each option means and why its default
is what it is: the comments below, and the physics in gradientd.estimation.fusion.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from gradientd.estimation.robust import RobustOptions, parse_robust
from gradientd.model.params import VehicleParams
from gradientd.validate import Section

__all__ = ["FusionOptions", "parse_fusion"]


@dataclass(frozen=True)
class FusionOptions:
    """Tuning of the fusion method (``estimator.fusion:``); every value has a default."""

    # the accelerometer: offset (mounting angle g sin(d) + bias) and its prior one-sigma
    accel_offset_mps2: float = 0.0
    accel_offset_std_mps2: float = 0.1  # ~0.6 deg: a mounting tolerance; 0.01-0.02 measured
    accel_offset_drift_mps2_per_sqrt_h: float = 0.01  # temperature drift of the bias
    # at a cold start the offset's one-sigma is at least this, whatever the config says:
    # the configured value was measured at another load and temperature, perhaps on a
    # floor that was not level (0.03 ~ 0.18 deg); 0: the config's one-sigma as it is
    accel_offset_floor_std_mps2: float = 0.03
    # body pitch against the road per m/s^2 of acceleration (squat / dive) and its dynamics
    pitch_deg_per_mps2: float = 0.2
    pitch_std_deg_per_mps2: float = 0.2
    pitch_freq_hz: float = 1.3
    pitch_damping: float = 0.4
    # the accelerometer's delay behind the wheel speeds (its filter, the ESC's scheduling)
    accel_delay_s: float = 0.02  # an accelerometer is filtered against vibration: ~10-30 ms
    accel_delay_std_s: float = 0.04
    # the tyres' longitudinal slip per m/s^2 of traction (m0 / slip stiffness of all four)
    tyre_slip_per_mps2: float = 0.004
    tyre_slip_std_per_mps2: float = 0.004
    # the wheel speeds are trusted at and above this (ABS sensors read 0 below 1-3 km/h)
    min_speed_mps: float = 1.0
    # standing still this long before the reading counts as at rest (the body's pitch
    # swings for about a second after a stop: 1 / (damping x 2 pi f) ~ 0.3 s decay)
    rest_settle_s: float = 1.0
    # at rest the reading is constant; leaving its mean by this means the car moves
    # below the wheel sensors' threshold (or the load changed)
    rest_tolerance_mps2: float = 0.05
    # harder acceleration or braking than this: ABS / traction control territory, where
    # wheel speed is not the car's speed; the kinematic path stops
    max_abs_accel_mps2: float = 6.0
    # the gradient is held where they are not, until its one-sigma reaches this
    hold_max_std_mps2: float = 0.06
    # mass (prior one-sigma at start and re-opened after a stop) and the resistance bias
    mass_std_kg: float = 300.0
    mass_drift_kg_per_sqrt_s: float = 0.2
    # what a stop of stop_s or longer may change (passengers, luggage): added to the
    # mass's variance, not a restart (the accelerometer re-learns it within a minute)
    mass_change_std_kg: float = 150.0
    # ... in full only once the car has stood mass_change_full_s beyond stop_s, in
    # proportion to the time before (the load as a random walk while standing: a red
    # light rarely changes it, people getting in take tens of seconds). Each re-opening
    # lets the next launch's driveline error, a few per cent, into the mass: re-opened
    # in full at every light, the mass wandered by 5-9 % on town drives. 0: all at stop_s
    mass_change_full_s: float = 60.0
    # at most this share of the mass per update (a larger step is taken as a less certain
    # measurement): the mass changes at stops, and is re-learned over many updates; one
    # big step is a model error (a hill start's converter, a shift, an accessory
    # switching), not information. 0.005 per 0.5 s still learns 15 % within 15 s of
    # excited driving; 0.02 let a single launch move the mass by 3-4 %
    max_mass_step: float = 0.005
    # the mass learns only from a large known force or a change of it (|phi| or |phi -
    # its running mean over mass_excitation_time_constant_s| at least this, m/s^2; 0:
    # always): under a small steady force th phi is one more constant, which a model
    # error of the same size (the converter's coupling range, light throttle after
    # overrun) would otherwise turn into mass (0.04 m/s^2 at phi 0.19 reads as 20 %).
    # (The change alone, as the robust method's, was worse on the A-road family.)
    mass_excitation_mps2: float = 0.3
    mass_excitation_time_constant_s: float = 1.0
    stop_s: float = 3.0
    stop_speed_mps: float = 0.3
    bias_std_mps2: float = 0.05  # b / m: 10 m/s of headwind on a saloon is ~0.1
    # the lasting part of beta (the road's surface, tyre temperature, a steady wind)
    # wanders slowly; what changes within seconds is apart, below (with this at 0.01
    # and no gust state, beta took every lasting offset and the accelerometer's none)
    bias_drift_mps2_per_sqrt_s: float = 0.002
    # gusts, the surface from metre to metre: a Gauss-Markov part of beta (~0.02 m/s^2
    # within seconds at speed; with 0.003 the filter read such a change under a steady
    # force as mass), mean zero: it takes nothing lasting
    bias_gust_std_mps2: float = 0.02
    bias_gust_time_constant_s: float = 5.0
    # its part growing with speed (a headwind w adds C (2 v w + w^2)): d beta / d v
    bias_speed_std_per_s: float = 0.005
    bias_speed_drift_per_s_sqrt_s: float = 0.0001
    # power drawn by accessories the torque signal leaves out (a force P / v at the
    # wheels, beyond the driveline's accessory_power_w): prior one-sigma and how fast it
    # changes (an A/C compressor of 2-3 kW clutches in and out within seconds)
    accessory_power_std_w: float = 1500.0
    accessory_power_drift_w_per_sqrt_s: float = 300.0
    # how fast the gradient changes along the road: g sin(theta) per sqrt(metre)
    grade_walk_mps2_per_sqrt_m: float = 0.02
    # one-sigma errors of the two lag-matched measurements
    accel_noise_mps2: float = 0.012
    accel_noise_per_mps: float = 0.0006  # road vibration grows with speed
    force_noise_mps2: float = 0.03
    # the kinematic side's noise beyond accel_noise_*: the spread of the two gradients'
    # difference around its running mean over this time (gradientd.estimation.fusion_noise:
    # a rough surface, patches, bumps pitch the body and shake the sensor); 0: off
    noise_time_constant_s: float = 3.0
    # ... learned at this speed and above with the converter not multiplying only: at a
    # launch the difference shakes with the converter and the take-up, not the road
    # (hill_starts, seeds 0-1: 0.254 deg MAE from 0 or 5 m/s, 0.226 from 10; rough_road
    # 0.154: scripts/fusion-ablation.py)
    noise_min_speed_mps: float = 10.0
    drive_force_error: float = 0.02  # share of the driveline force (efficiency per gear)
    brake_force_error: float = 0.15  # share of kb bp the brake model may be off by
    converter_force_error: float = 0.1  # share of the multiplied torque while slipping
    shift_settle_s: float = 1.0  # no force-balance update this long after a gear change
    # the output's fast part from a kinematic window this long (0: off): less lag on
    # sharp changes of the gradient (crests, dips), a little more noise
    short_window_s: float = 0.0
    short_window_threshold_mps2: float = 0.05
    # the output carried forward over the measurement's lag (window / 2 + the sensor's
    # delay) along the gradient's trend: its least-squares slope over the last
    # trend_window_s of kinematic output (0: off). Roads change their gradient at a
    # steady rate through a vertical curve (a parabola: d theta / ds constant), so over
    # a crest or a sag the lag's error is rate x lag; on an even road the slope is noise,
    # hence the dead band (soft threshold, ~0.3 deg/s). The lead is reported apart
    # (Estimate.lead_deg): a map built from the estimates (issue #16) looks back instead,
    # shifting the lag-matched estimate by the known lag (the prediction's extra noise
    # made its 10-drive map 0.058 -> 0.106 deg RMS)
    trend_window_s: float = 1.0
    trend_deadband_mps3: float = 0.05
    update_period_s: float = (
        0.5  # the filter's update interval: one window, one independent measurement
    )
    gate_sigma: float = 5.0  # innovations beyond this many sigma are outliers
    # the kinematic and the force-balance gradient more apart than this (~1.75 deg): the
    # accelerometer reads nonsense the sender does not flag; unused for disagreement_hold_s
    max_disagreement_mps2: float = 0.3
    disagreement_min_s: float = 0.5  # ... for at least this long
    # the same accelerometer value this long while moving: frozen, not used
    frozen_s: float = 1.0
    disagreement_hold_s: float = 2.0
    # a disagreement this long, steady while the driving force varied: the accelerometer's
    # offset (gradientd.estimation.fusion_checks: DisagreementCheck.isolated)
    disagreement_isolate_s: float = 20.0
    # the accelerometer's fast part against dv/dt's (gradientd.estimation.fusion_checks:
    # AccelGainCheck): high-pass, forgetting, the excitation it needs, the band of gain
    # and the least correlation of a sound accelerometer, its range, and how long a
    # failure holds it (and how long it must pass again). Thresholds measured on clean
    # drives: scripts/accel-gain-survey.py (a gain_min_excitation_mps2 no car reaches,
    # e.g. 100: the gain check off; the range check stays)
    gain_highpass_s: float = 2.0
    gain_time_constant_s: float = 3.0
    gain_min_excitation_mps2: float = 0.5
    gain_min: float = 0.25
    gain_max: float = 3.0
    gain_min_correlation: float = 0.5
    max_abs_fx_mps2: float = 13.0
    gain_hold_s: float = 2.0
    # GNSS altitude (where mapped, fix code > 0): the absolute reference that tells the
    # offset from the resistance bias (gradientd.estimation.fusion_gnss). The receiver's
    # slowly wandering error (one-sigma, time constant) and its white noise: a plain
    # automotive module without corrections, taken a little worse than typical
    gnss_altitude_std_m: float = 5.0
    gnss_altitude_tau_s: float = 200.0
    gnss_altitude_noise_m: float = 1.0
    gnss_gap_s: float = 2.0  # no altitude this long: the fix was lost (its error afresh)
    fallback: RobustOptions = field(default_factory=RobustOptions)


# bounds of each option: (low, high, low is exclusive)
_BOUNDS: dict[str, tuple[float, float, bool]] = {
    "accel_offset_mps2": (-3.0, 3.0, False),
    "accel_offset_std_mps2": (0.0, 3.0, True),
    "accel_offset_drift_mps2_per_sqrt_h": (0.0, 1.0, False),
    "accel_offset_floor_std_mps2": (0.0, 3.0, False),
    "pitch_deg_per_mps2": (-2.0, 2.0, False),
    "pitch_std_deg_per_mps2": (0.0, 2.0, True),
    "pitch_freq_hz": (0.2, 10.0, True),
    "pitch_damping": (0.05, 2.0, True),
    "accel_delay_s": (-0.2, 0.5, False),
    "accel_delay_std_s": (0.0, 0.5, True),
    "tyre_slip_per_mps2": (0.0, 0.1, False),
    "tyre_slip_std_per_mps2": (0.0, 0.1, True),
    "min_speed_mps": (0.0, 10.0, True),
    "rest_settle_s": (0.0, 60.0, False),
    "rest_tolerance_mps2": (0.0, 2.0, True),
    "max_abs_accel_mps2": (0.0, 20.0, True),
    "hold_max_std_mps2": (0.0, 1.0, False),
    "mass_std_kg": (0.0, 1e4, True),
    "mass_drift_kg_per_sqrt_s": (0.0, 100.0, False),
    "mass_change_std_kg": (0.0, 1e4, False),
    "mass_change_full_s": (0.0, 3600.0, False),
    "max_mass_step": (0.0, 1.0, True),
    "mass_excitation_mps2": (0.0, 10.0, False),
    "mass_excitation_time_constant_s": (0.0, 600.0, True),
    "stop_s": (0.0, 3600.0, True),
    "stop_speed_mps": (0.0, 5.0, True),
    "bias_std_mps2": (0.0, 3.0, True),
    "bias_drift_mps2_per_sqrt_s": (0.0, 1.0, False),
    "bias_gust_std_mps2": (0.0, 1.0, False),
    "bias_gust_time_constant_s": (0.0, 600.0, True),
    "bias_speed_std_per_s": (0.0, 1.0, True),
    "bias_speed_drift_per_s_sqrt_s": (0.0, 1.0, False),
    "accessory_power_std_w": (0.0, 20000.0, True),
    "accessory_power_drift_w_per_sqrt_s": (0.0, 10000.0, False),
    "grade_walk_mps2_per_sqrt_m": (0.0, 1.0, True),
    "accel_noise_mps2": (0.0, 2.0, True),
    "accel_noise_per_mps": (0.0, 0.1, False),
    "force_noise_mps2": (0.0, 2.0, True),
    "noise_time_constant_s": (0.0, 600.0, False),
    "noise_min_speed_mps": (0.0, 100.0, False),
    "drive_force_error": (0.0, 1.0, False),
    "brake_force_error": (0.0, 1.0, False),
    "converter_force_error": (0.0, 1.0, False),
    "shift_settle_s": (0.0, 60.0, False),
    "update_period_s": (0.0, 1.0, True),
    "short_window_s": (0.0, 10.0, False),
    "short_window_threshold_mps2": (0.0, 10.0, False),
    "trend_window_s": (0.0, 10.0, False),
    "trend_deadband_mps3": (0.0, 10.0, False),
    "gate_sigma": (1.0, 100.0, True),
    "max_disagreement_mps2": (0.0, 20.0, True),
    "disagreement_min_s": (0.0, 600.0, False),
    "frozen_s": (0.0, 600.0, True),
    "disagreement_hold_s": (0.0, 600.0, False),
    "disagreement_isolate_s": (0.0, 3600.0, False),
    "gain_highpass_s": (0.0, 60.0, True),
    "gain_time_constant_s": (0.0, 600.0, True),
    "gain_min_excitation_mps2": (0.0, 100.0, True),
    "gain_min": (-10.0, 10.0, False),
    "gain_max": (0.0, 10.0, True),
    "gain_min_correlation": (-1.0, 1.0, False),
    "max_abs_fx_mps2": (0.0, 1000.0, True),
    "gain_hold_s": (0.0, 600.0, False),
    "gnss_altitude_std_m": (0.0, 100.0, True),
    "gnss_altitude_tau_s": (0.0, 1e5, True),
    "gnss_altitude_noise_m": (0.0, 100.0, True),
    "gnss_gap_s": (0.0, 600.0, True),
}


def parse_fusion(section: Section, vehicle: VehicleParams) -> FusionOptions:
    """Parse ``estimator.fusion:`` (the caller finishes the section); ``fallback:`` takes
    the robust method's keys (gradientd.estimation.robust)."""
    d = FusionOptions()
    values: dict[str, object] = {}
    for name, (lo, hi, open_lo) in _BOUNDS.items():
        if open_lo:
            values[name] = section.number(name, getattr(d, name), gt=lo, le=hi)
        else:
            values[name] = section.number(name, getattr(d, name), ge=lo, le=hi)
    if values["mass_std_kg"] > vehicle.mass_kg:  # type: ignore[operator]
        raise section.error("mass_std_kg", f"expected at most the mass, {vehicle.mass_kg:g}")
    fb = section.section("fallback", None)
    values["fallback"] = parse_robust(fb, vehicle)
    fb.finish()
    return FusionOptions(**values)  # type: ignore[arg-type]
