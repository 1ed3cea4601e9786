"""The ESC's longitudinal accelerometer (ESC_DATA.LongitudinalAccel, issue #13).

A MEMS accelerometer in the ESC unit measures the specific force along its own x axis,
forward positive: on a car moving along the road at speed v with acceleration dv/dt, on
a gradient theta, with the body pitched by p (squat and dive, positive nose up) against
the road,

    f_x = dv/dt cos(p) + v dtheta/dt sin(p) + g sin(theta + p) - h d2p/dt2

(the second term is the centripetal acceleration over a vertical curve seen through the
pitch, the last the sensor's height h above the pitch axis).  The sensor's axis is tilted
by a mounting error d against the body, so it reads f_x cos(d) + f_z sin(d) with f_z the
specific force normal to the floor (about g cos(theta + p)).  On top: a bias with a slow
drift, a scale-factor error, vibration (road excitation rising with speed, engine firing
harmonics with torque), the sensor's low-pass, white noise; the ESC sends it every 20 ms,
quantised to 0.01 m/s^2, with a valid bit that drops in fault/self-test windows (the value
then reads 0, as ECUs send a substitute value) and when the sensor saturates.

At rest and at walking pace the kinematic relation holds as well as at speed: standing on
a slope it reads g sin(theta + p_static + d) + bias, which is what a low-speed gradient
estimate needs.
"""

from __future__ import annotations

import math

import numpy as np

from gradientd.sim.body import wheel_hop_noise
from gradientd.sim.powertrain import RPM
from gradientd.sim.types import CarParams, G, Record

SATURATION_MPS2 = 19.99
ROUGH_VIBRATION = 3.0  # road vibration x (1 + this) at ISO 8608 class C


def specific_force(a: dict[str, np.ndarray], dt_s: float, lever_m: float = 0.0) -> np.ndarray:
    """The true specific force along the body's x axis at the physics rate (m/s^2)."""
    acc = a["a_mps2"]
    v = a["v_mps"]
    theta = a["grade_rad"]
    p = np.radians(a["pitch_deg"])
    theta_dot = np.gradient(theta, dt_s)
    f = acc * np.cos(p) + v * theta_dot * np.sin(p) + G * np.sin(theta + p)
    if lever_m:
        f = f - lever_m * np.gradient(np.gradient(p, dt_s), dt_s)
    return f


def _lowpass_kernel(cutoff_hz: float, dt_s: float, taps: int = 13) -> np.ndarray:
    """A short causal windowed-sinc FIR: the sensor's anti-alias filter (unit DC gain)."""
    n = np.arange(taps) - (taps - 1) / 2
    fc = cutoff_hz * dt_s
    h = np.sinc(2 * fc * n) * np.hamming(taps)
    return h / h.sum()


def _vibration(
    a: dict[str, np.ndarray], car: CarParams, spec, rng: np.random.Generator, dt_s: float
) -> np.ndarray:
    """Road and engine vibration at the physics rate, before the sensor's filter."""
    n = a["t_s"].size
    v = np.abs(a["v_mps"])
    # road: white noise through a resonance near wheel hop (about 11 Hz), scaled so its
    # standard deviation is the spec's level at that speed
    road = wheel_hop_noise(rng, n, dt_s)
    road *= spec.accel_road_vib_mps2 + spec.accel_road_vib_per_mps * v
    if "roughness" in a:
        # a rough surface: the amplitude grows as the square root of its G_d(n0), class C
        # shaking four times as hard as the smooth asphalt (class A) of the other drives
        road *= 1.0 + ROUGH_VIBRATION * np.sqrt(a["roughness"])
    # engine: the firing frequency (cylinders / 2 per revolution) with torque-dependent
    # amplitude; above the physics rate's Nyquist it is left to the filter (dropped)
    f_fire = a["we_rads"] * RPM / 60.0 * car.engine.cylinders / 2.0
    phase = np.cumsum(2 * math.pi * f_fire * dt_s) + float(rng.uniform(0, 2 * math.pi))
    peak = max(t for _, t in car.engine.full_load)
    amp = spec.accel_engine_vib_mps2 * (0.3 + np.abs(a["te_net_nm"]) / peak)
    amp = np.where(f_fire < 0.45 / dt_s, amp, 0.0)
    return road + amp * np.sin(phase)


def accelerometer_signal(
    rec: Record, car: CarParams, spec, rng: np.random.Generator, dt_s: float,
    t_val: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(LongitudinalAccel, LongAccelValid) at the value times `t_val` (unquantised)."""
    a = rec.arrays
    n = a["t_s"].size
    duration = float(a["t_s"][-1])
    f_x = specific_force(a, dt_s, spec.accel_lever_m)
    theta = a["grade_rad"]
    p = np.radians(a["pitch_deg"])
    f_z = G * np.cos(theta + p)
    d = math.radians(spec.accel_mount_deg)
    f = f_x * math.cos(d) + f_z * math.sin(d) + _vibration(a, car, spec, rng, dt_s)
    # bias with a slow drift (first-order Gauss-Markov, ten-minute time constant)
    tau = 600.0
    m_drift = max(2, int(duration / 1.0) + 2)
    rho = math.exp(-1.0 / tau)
    w = rng.standard_normal(m_drift) * spec.accel_bias_drift_mps2 * math.sqrt(1 - rho * rho)
    drift = np.empty(m_drift)
    acc_d = float(rng.normal(0.0, spec.accel_bias_drift_mps2))
    for i in range(m_drift):  # one value a second: a short loop
        acc_d = acc_d * rho + w[i]
        drift[i] = acc_d
    bias = spec.accel_bias_mps2 + np.interp(a["t_s"], np.arange(m_drift) * 1.0, drift)
    f = f * (1.0 + spec.accel_gain_error) + bias
    h = _lowpass_kernel(spec.accel_bandwidth_hz, dt_s)
    f = np.convolve(f, h)[:n]  # causal: the filter's delay is the sensor's
    f[: h.size] = f[h.size]
    idx = np.clip((t_val / dt_s).astype(np.int64), 0, n - 1)
    out = f[idx] + rng.normal(0.0, spec.accel_noise_mps2, idx.size)
    valid = np.abs(out) < SATURATION_MPS2
    for _ in range(spec.accel_invalid_windows):
        t0 = float(rng.uniform(0.05, 0.95) * duration)
        valid &= ~((t_val >= t0) & (t_val < t0 + float(rng.uniform(0.5, 3.0))))
    out = np.where(valid, out, 0.0)
    return out, valid.astype(float)
