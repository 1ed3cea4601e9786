"""CAN-side view of a simulated drive: ECU estimates and sensors at their DBC cycle times.

Each message has its own period, phase, clock drift and timestamp jitter; its values are
the sending ECU's last computed state (zero-order hold, with a processing latency),
carry that ECU's errors (biased torque estimate, wheel-speed radius errors and tyre
slip, pressure-sensor noise, an inclinometer that feels acceleration and pitch), and
are quantised to the DBC scale so that encoding into frames loses nothing.

The messages the XKR always had come from `make_messages`; the ones added later (the
CVT's ratio, the ESC accelerometer, GNSS) from `make_added_messages` with a random
stream of their own, so that adding them changed nothing in the old ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gradientd.sim.body import wheel_hop_noise
from gradientd.sim.drive import MessageTrace
from gradientd.sim.powertrain import RPM
from gradientd.sim.road import Road
from gradientd.sim.types import CarParams, CvtParams, G, Record


@dataclass(frozen=True)
class SignalSpec:
    scale: float
    minimum: float
    maximum: float


@dataclass(frozen=True)
class MessageSpec:
    period_s: float
    latency_s: float
    signals: dict[str, SignalSpec]


# Mirrors dbc/gradientd.dbc (a test checks they agree); the simulator does not read the DBC.
MESSAGES: dict[str, MessageSpec] = {
    "ENGINE_DATA": MessageSpec(
        0.010,
        0.004,
        {
            "EngineTorque": SignalSpec(0.1, -3276.8, 3276.7),
            "EngineSpeed": SignalSpec(0.25, 0.0, 16383.75),
            "AccelPedalPosition": SignalSpec(0.4, 0.0, 100.0),
        },
    ),
    "WHEEL_SPEEDS": MessageSpec(
        0.020,
        0.008,
        {f"WheelSpeed{w}": SignalSpec(0.01, 0.0, 655.35) for w in ("FL", "FR", "RL", "RR")},
    ),
    "TRANSMISSION_DATA": MessageSpec(
        0.020,
        0.006,
        {
            "GearPosition": SignalSpec(1.0, 0.0, 15.0),
            "TurbineSpeed": SignalSpec(0.25, 0.0, 16383.75),
            "TcSlip": SignalSpec(0.25, -8192.0, 8191.75),
            "GearEngaged": SignalSpec(1.0, 0.0, 15.0),
        },
    ),
    "BRAKE_DATA": MessageSpec(
        0.020,
        0.005,
        {"BrakePressure": SignalSpec(0.1, 0.0, 409.5), "BrakeSwitch": SignalSpec(1.0, 0.0, 1.0)},
    ),
    "INCLINOMETER": MessageSpec(
        0.010,
        0.003,
        {
            "InclinationAngle": SignalSpec(0.01, -90.0, 90.0),
            "InclinometerValid": SignalSpec(1.0, 0.0, 1.0),
        },
    ),
    # added for issues #12, #13, #16 (make_added_messages)
    "CVT_DATA": MessageSpec(0.020, 0.006, {"CvtRatio": SignalSpec(0.0001, 0.0, 6.5535)}),
    "ESC_DATA": MessageSpec(
        0.020,
        0.006,
        {
            "LongitudinalAccel": SignalSpec(0.01, -20.0, 20.0),
            "LongAccelValid": SignalSpec(1.0, 0.0, 1.0),
        },
    ),
    "GNSS_POSITION": MessageSpec(
        0.100,
        0.075,
        {
            "Latitude": SignalSpec(1e-07, -90.0, 90.0),
            "Longitude": SignalSpec(1e-07, -180.0, 180.0),
        },
    ),
    "GNSS_STATUS": MessageSpec(
        0.100,
        0.0753,
        {
            "Altitude": SignalSpec(0.1, -10000.0, 50000.0),
            "FixQuality": SignalSpec(1.0, 0.0, 15.0),
            "Satellites": SignalSpec(1.0, 0.0, 63.0),
            "HorizontalAccuracy": SignalSpec(0.01, 0.0, 655.35),
            "VerticalAccuracy": SignalSpec(0.01, 0.0, 655.35),
        },
    ),
}
# the messages added later (make_added_messages), in their order; "bursts" names the
# random stream of their burst dropouts
ADDED_MESSAGES = ("bursts", "CVT_DATA", "ESC_DATA", "GNSS_POSITION", "GNSS_STATUS")
# the XKR's original messages, in their order (make_messages)
ORIGINAL_MESSAGES = (
    "ENGINE_DATA",
    "WHEEL_SPEEDS",
    "TRANSMISSION_DATA",
    "BRAKE_DATA",
    "INCLINOMETER",
)
# GearEngaged codes (dbc/gradientd.dbc VAL_)
GEAR_ENGAGED_REVERSE = 13
GEAR_ENGAGED_SHIFTING = 14
GEAR_ENGAGED_INVALID = 15


@dataclass(frozen=True)
class SensorSpec:
    """Errors of the CAN signals for one drive (defaults: a healthy production car)."""

    inclinometer: bool = True
    torque_gain_bias: float = 0.03  # this ECU's torque model reads 3 % high ...
    torque_offset_nm: float = -4.0  # ... with an offset
    torque_rpm_error: float = 0.015  # operating-point dependent error, share of torque
    torque_noise_nm: float = 1.2
    torque_noise_share: float = 0.006
    torque_lead_s: float = 0.03  # the ECU's torque model runs ahead of the real torque
    wheel_noise_kph: float = 0.025
    wheel_runout: float = 0.0008  # tone-wheel runout, once per revolution
    wheel_zero_below_kph: float = 1.2
    rpm_noise: float = 1.5
    brake_noise_bar: float = 0.05
    brake_offset_bar: float = 0.0
    incl_offset_deg: float = 0.25  # mounting error
    incl_vibration_mps2: float = 0.04
    incl_vibration_per_mps: float = 0.010
    incl_noise_deg: float = 0.03
    jitter_s: float = 0.00012
    late_prob: float = 0.03  # frames delayed by bus arbitration
    late_mean_s: float = 0.0006
    dropout_rate: float = 0.0  # independent frame loss
    dropout_bursts: int = 0  # gaps of 0.2-1 s in one message
    # ESC accelerometer (ESC_DATA, issue #13); mounting and bias are the car's (cars.py)
    accelerometer: bool = True
    accel_mount_deg: float = 0.35  # pitch of the sensor's axis against the body, nose up
    accel_bias_mps2: float = 0.02
    accel_bias_drift_mps2: float = 0.005  # slow random walk-like drift (temperature)
    accel_gain_error: float = 0.004
    accel_lever_m: float = 0.12  # sensor above the body's pitch axis
    accel_noise_mps2: float = 0.012
    accel_road_vib_mps2: float = 0.02  # road vibration, rising with speed ...
    accel_road_vib_per_mps: float = 0.004
    accel_engine_vib_mps2: float = 0.03  # engine firing vibration at full torque
    accel_bandwidth_hz: float = 20.0  # the sensor's internal low-pass
    accel_invalid_windows: int = 0  # windows of LongAccelValid = 0 (self-test, ESC fault)
    # GNSS receiver (GNSS_POSITION, GNSS_STATUS, issue #16)
    gnss: bool = True
    gnss_sigma_m: float = 1.6  # correlated horizontal error, per axis (one sigma)
    gnss_tau_s: float = 90.0
    gnss_white_m: float = 0.35
    gnss_alt_sigma_m: float = 4.0
    gnss_alt_tau_s: float = 150.0
    gnss_alt_white_m: float = 0.8
    gnss_outages_per_h: float = 3.0  # loss of fix (bridges, trees, tunnels)
    gnss_outage_s: tuple[float, float] = (2.0, 25.0)


def gear_engaged_codes(gear_code: np.ndarray) -> np.ndarray:
    """GearEngaged values from the simulator's shared gear codes (-2 shifting, -1 reverse,
    0 neutral, 1..N): 0 NEUTRAL_PARK, 1..10 gears, 13 REVERSE, 14 SHIFT_IN_PROGRESS."""
    g = np.asarray(gear_code, dtype=float)
    out = np.where(g == -1, GEAR_ENGAGED_REVERSE, g)
    out = np.where(g == -2, GEAR_ENGAGED_SHIFTING, out)
    return np.where((out < 0) | (out > 15), GEAR_ENGAGED_INVALID, out).astype(float)


def quantise(x: np.ndarray, spec: SignalSpec) -> np.ndarray:
    """Round to the DBC scale exactly as a decoder computes raw * scale."""
    raw = np.round(np.clip(x, spec.minimum, spec.maximum) / spec.scale)
    return raw * spec.scale if spec.scale != 1.0 else raw


def _schedule(
    rng: np.random.Generator, spec: MessageSpec, duration_s: float, s: SensorSpec
) -> tuple[np.ndarray, np.ndarray]:
    """(send times, value times): nominal task times with drift and phase, then jitter."""
    drift = 1.0 + float(rng.normal(0.0, 30e-6))
    phase = float(rng.uniform(0.0, spec.period_s))
    nominal = (
        phase + np.arange(0.0, duration_s / (spec.period_s * drift) + 1) * spec.period_s * drift
    )
    nominal = nominal[nominal <= duration_s]
    jitter = np.clip(rng.normal(0.0, s.jitter_s, nominal.size), -3 * s.jitter_s, 3 * s.jitter_s)
    late = (rng.random(nominal.size) < s.late_prob) * rng.exponential(s.late_mean_s, nominal.size)
    t_send = nominal + spec.latency_s + jitter + late
    # a CAN controller sends one frame of a message after the other: keep them increasing
    t_send = np.maximum.accumulate(t_send)
    t_send = t_send + np.arange(t_send.size) * 1e-9
    return t_send, nominal


def _keep_mask(
    rng: np.random.Generator, t: np.ndarray, s: SensorSpec, duration_s: float
) -> np.ndarray:
    keep = np.ones(t.size, dtype=bool)
    if s.dropout_rate > 0:
        keep &= rng.random(t.size) >= s.dropout_rate
    return keep


def _ar1(rng: np.random.Generator, n: int, sigma: float, rho: float) -> np.ndarray:
    """Correlated noise with standard deviation sigma (vectorised AR(1) via a short filter)."""
    w = rng.standard_normal(n) * sigma * math.sqrt(1 - rho * rho)
    if rho <= 0:
        return w / math.sqrt(1 - rho * rho) if rho else w
    # truncated impulse response is exact enough for rho <= 0.95
    k = math.ceil(math.log(1e-4) / math.log(rho))
    h = rho ** np.arange(k)
    return np.convolve(w, h)[:n]


# a rough surface's wheel-speed ripple, relative one-sigma at ISO 8608 class C (the
# rolling radius breathing with the dynamic load, the tyre's fore-aft give over bumps);
# it grows as the square root of the class's G_d(n0)
ROUGH_WHEEL_RIPPLE = 0.0015


def make_messages(
    rec: Record,
    car: CarParams,
    spec: SensorSpec,
    rng: np.random.Generator,
    dt_s: float,
    rough_rng: np.random.Generator | None = None,
) -> dict[str, MessageTrace]:
    """All CAN message traces for one simulated drive; `rough_rng` draws the wheel-speed
    ripple of a rough road (the record's "roughness"), apart from every other stream."""
    a = rec.arrays
    n = a["t_s"].size
    duration = float(a["t_s"][-1])
    out: dict[str, MessageTrace] = {}
    ripple: list[np.ndarray] = []
    if rough_rng is not None and "roughness" in a:
        amp = ROUGH_WHEEL_RIPPLE * np.sqrt(a["roughness"])
        ripple = [amp * wheel_hop_noise(rough_rng, n, dt_s) for _ in range(4)]

    # burst dropouts: pick messages and windows up front
    bursts: list[tuple[str, float, float]] = []
    names = [m for m in ORIGINAL_MESSAGES if m != "INCLINOMETER" or spec.inclinometer]
    for _ in range(spec.dropout_bursts):
        bursts.append(
            (str(rng.choice(names)), float(rng.uniform(0, duration)), float(rng.uniform(0.2, 1.0)))
        )

    for name in names:
        mspec = MESSAGES[name]
        t_send, t_val = _schedule(rng, mspec, duration, spec)
        idx = np.clip((t_val / dt_s).astype(np.int64), 0, n - 1)
        m = idx.size
        sig: dict[str, np.ndarray] = {}
        if name == "ENGINE_DATA":
            # the ECU computes torque from air charge and spark before the cylinders
            # deliver it: its estimate leads the real torque through transients
            lead = round(spec.torque_lead_s / dt_s)
            te = a["te_gross_nm"][np.clip(idx + lead, 0, n - 1)]
            rpm = a["we_rads"][idx] * RPM
            model_err = spec.torque_rpm_error * np.sin(rpm / 900.0) * np.abs(te)
            noise = _ar1(rng, m, 1.0, 0.6) * (
                spec.torque_noise_nm + spec.torque_noise_share * np.abs(te)
            )
            sig["EngineTorque"] = (
                te * (1 + spec.torque_gain_bias) + spec.torque_offset_nm + model_err + noise
            )
            sig["EngineSpeed"] = rpm + rng.normal(0.0, spec.rpm_noise, m)
            sig["AccelPedalPosition"] = a["pedal"][idx] * 100.0
        elif name == "WHEEL_SPEEDS":
            v = np.abs(a["v_mps"][idx])
            s_m = np.abs(a["s_m"][idx])
            f_dl = a["drive_force_n"][idx]
            f_b = a["brake_force_n"][idx]
            c2 = 2.0 * car.tyre_slip_stiffness_n
            if car.driven_axle == "front":
                slip_front = (f_dl - f_b * car.brake_front_share) / c2
                slip_rear = -f_b * (1 - car.brake_front_share) / c2
            else:
                slip_front = -f_b * car.brake_front_share / c2
                slip_rear = (f_dl - f_b * (1 - car.brake_front_share)) / c2
            for j, w in enumerate(("FL", "FR", "RL", "RR")):
                r_i = car.rolling_radius_m * (1.0 + car.wheel_radius_dev[j])
                slip = slip_front if j < 2 else slip_rear
                phase = float(rng.uniform(0, 2 * math.pi))
                runout = 1.0 + spec.wheel_runout * np.sin(s_m / r_i + phase)
                kph = v * 3.6 * car.abs_radius_m / r_i * (1.0 + slip) * runout
                if ripple:
                    kph = kph * (1.0 + ripple[j][idx])
                kph = kph + rng.normal(0.0, spec.wheel_noise_kph, m)
                kph = np.where(v * 3.6 < spec.wheel_zero_below_kph, 0.0, kph)
                sig[f"WheelSpeed{w}"] = kph
        elif name == "TRANSMISSION_DATA":
            # TurbineSpeed is the gearbox input speed (turbine, clutch shaft, primary pulley);
            # TcSlip is engine minus turbine (converter) or minus clutch shaft (dual clutch)
            rpm_e = a["we_rads"][idx] * RPM + rng.normal(0.0, spec.rpm_noise, m)
            noise_t = rng.normal(0.0, spec.rpm_noise, m)
            rpm_t = np.maximum(np.abs(a["input_rads"][idx]) * RPM + noise_t, 0.0)
            rpm_turbine = np.maximum(np.abs(a["wt_rads"][idx]) * RPM + noise_t, 0.0)
            if car.paper_gear_position:
                sig["GearPosition"] = a["gear_sig"][idx]
            else:
                sig["GearPosition"] = np.full(m, float(GEAR_ENGAGED_INVALID))
            sig["TurbineSpeed"] = rpm_t
            sig["TcSlip"] = rpm_e - rpm_turbine
            sig["GearEngaged"] = gear_engaged_codes(a["gear_code"][idx])
        elif name == "BRAKE_DATA":
            p = a["brake_bar"][idx]
            sig["BrakePressure"] = (
                p + spec.brake_offset_bar + rng.normal(0.0, spec.brake_noise_bar, m)
            )
            sig["BrakeSwitch"] = (p > 0.5).astype(float)
        elif name == "INCLINOMETER":
            v = np.abs(a["v_mps"][idx])
            theta = a["grade_rad"][idx]
            pitch = np.radians(a["pitch_deg"][idx])
            vib = rng.standard_normal(m) * (
                spec.incl_vibration_mps2 + spec.incl_vibration_per_mps * v
            )
            f_x = a["a_mps2"][idx] + G * np.sin(theta + pitch) + vib
            ang = np.degrees(np.arcsin(np.clip(f_x / G, -1.0, 1.0)))
            sig["InclinationAngle"] = (
                ang + spec.incl_offset_deg + rng.normal(0.0, spec.incl_noise_deg, m)
            )
            sig["InclinometerValid"] = np.ones(m)
        keep = _keep_mask(rng, t_send, spec, duration)
        for b_name, t0, dur in bursts:
            if b_name == name:
                keep &= ~((t_send >= t0) & (t_send < t0 + dur))
        qs = {k: quantise(vals, mspec.signals[k])[keep] for k, vals in sig.items()}
        out[name] = MessageTrace(name, t_send[keep], qs)
    return out


def make_added_messages(
    rec: Record,
    car: CarParams,
    spec: SensorSpec,
    seed: np.random.SeedSequence,
    dt_s: float,
    road: Road,
) -> dict[str, MessageTrace]:
    """The messages added after the XKR's first five: CVT_DATA (CVT cars), ESC_DATA (the
    accelerometer) and GNSS_POSITION / GNSS_STATUS (when the road has a geographic trace),
    each from a random stream of its own (children of `seed`), so that switching one off
    or adding another changes nothing in the rest.  Dropouts as the scenario has them:
    frames lost at `dropout_rate`, and `dropout_bursts` gaps drawn over all messages, old
    and new, of which those that fall on a new message are applied here."""
    from gradientd.sim.accelerometer import accelerometer_signal
    from gradientd.sim.gnss import gnss_signals

    a = rec.arrays
    n = a["t_s"].size
    duration = float(a["t_s"][-1])
    names = []
    if isinstance(car.gearbox, CvtParams):
        names.append("CVT_DATA")
    if spec.accelerometer:
        names.append("ESC_DATA")
    if spec.gnss and road.geo is not None:
        names += ["GNSS_POSITION", "GNSS_STATUS"]
    streams = dict(zip(ADDED_MESSAGES, seed.spawn(len(ADDED_MESSAGES)), strict=True))
    rng_b = np.random.default_rng(streams["bursts"])
    everything = [*ORIGINAL_MESSAGES, *ADDED_MESSAGES[1:]]
    bursts = []
    for _ in range(spec.dropout_bursts):
        b_name = str(rng_b.choice(everything))
        bursts.append((b_name, float(rng_b.uniform(0, duration)), float(rng_b.uniform(0.2, 1))))
    raw: dict[str, tuple[np.ndarray, dict[str, np.ndarray]]] = {}
    rngs = {name: np.random.default_rng(streams[name]) for name in names}
    for name in names:
        mspec = MESSAGES[name]
        if name == "GNSS_STATUS":
            continue  # made with GNSS_POSITION: the same epochs, sent just after it
        rng = rngs[name]
        t_send, t_val = _schedule(rng, mspec, duration, spec)
        idx = np.clip((t_val / dt_s).astype(np.int64), 0, n - 1)
        if name == "CVT_DATA":
            # the TCM's ratio from its pulley speed sensors (primary / secondary)
            ratio = a["ratio"][idx] * (1.0 + rng.normal(0.0, 4e-4, idx.size))
            raw[name] = (t_send, {"CvtRatio": ratio})
        elif name == "ESC_DATA":
            f, ok = accelerometer_signal(rec, car, spec, rng, dt_s, t_val)
            raw[name] = (t_send, {"LongitudinalAccel": f, "LongAccelValid": ok})
        elif name == "GNSS_POSITION":
            # GNSS epochs are on GNSS time: no drift, the value is the epoch's
            s_m = np.interp(t_val, a["t_s"], a["s_m"])
            assert road.geo is not None  # GNSS messages only where the road has a trace
            position, status = gnss_signals(s_m, road, road.geo, spec, rng, t_val, duration)
            raw[name] = (t_send, position)
            lag = MESSAGES["GNSS_STATUS"].latency_s - mspec.latency_s
            raw["GNSS_STATUS"] = (t_send + lag, status)
    out: dict[str, MessageTrace] = {}
    for name, (t_send, sig) in raw.items():
        mspec = MESSAGES[name]
        keep = _keep_mask(rngs[name], t_send, spec, duration)
        for b_name, t0, dur in bursts:
            if b_name == name:
                keep &= ~((t_send >= t0) & (t_send < t0 + dur))
        qs = {k: quantise(vals, mspec.signals[k])[keep] for k, vals in sig.items()}
        out[name] = MessageTrace(name, t_send[keep], qs)
    return out
