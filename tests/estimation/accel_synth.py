"""A synthetic ESC accelerometer on top of est_synth's drives (tests of the fusion method).

The sensor reads the specific force along the body's x axis, f = dv/dt + g sin(theta + p)
+ offset, p the body pitch (a damped second-order response to the acceleration, nose up
when accelerating), delayed by its filter, with white noise, quantised to 0.01 m/s^2 and
sent every 20 ms. `wheel_threshold` makes the wheel-speed signal read 0 below the ABS
sensors' threshold, as real ones do. Every random source is seeded.
"""

from __future__ import annotations

import math

import numpy as np
from est_synth import SynthDrive

from gradientd.model.params import GRAVITY_MPS2
from gradientd.samples import Sample, Signal

G = GRAVITY_MPS2


def pitch_deg(
    t_s: np.ndarray, accel: np.ndarray, gain_deg_per_mps2: float, freq_hz: float, damping: float
) -> np.ndarray:
    """Body pitch on an even time grid: p'' = wn^2 (k a - p) - 2 zeta wn p'."""
    dt = float(t_s[1] - t_s[0])
    wn = 2 * math.pi * freq_hz
    p = pd = 0.0
    out = np.empty(t_s.size)
    for i, a in enumerate(accel.tolist()):
        pd += (wn * wn * (gain_deg_per_mps2 * a - p) - 2 * damping * wn * pd) * dt
        p += pd * dt
        out[i] = p
    return out


def accel_samples(
    drive: SynthDrive,
    *,
    seed: int = 0,
    offset_mps2: float = 0.06,
    pitch_deg_per_mps2: float = 0.3,
    pitch_freq_hz: float = 1.4,
    pitch_damping: float = 0.45,
    delay_s: float = 0.03,
    noise_mps2: float = 0.03,
    period_s: float = 0.02,
    quantum_mps2: float = 0.01,
    until_s: float = math.inf,
) -> list[Sample]:
    """The accelerometer's samples (until until_s: it stops sending there)."""
    rng = np.random.default_rng(seed + 7919)
    tr = drive.truth
    # dv/dt of the speed (est_synth's acceleration column goes on being the force balance
    # while the speed is held at 0)
    accel = np.gradient(tr.speed_mps, tr.t_s)
    p = np.radians(pitch_deg(tr.t_s, accel, pitch_deg_per_mps2, pitch_freq_hz, pitch_damping))
    f = accel + G * np.sin(np.radians(tr.grade_deg) + p) + offset_mps2
    t_end = min(float(tr.t_s[-1]), until_s)
    ts = np.arange(rng.uniform(0, period_s), t_end, period_s)
    y = np.interp(ts - delay_s, tr.t_s, f) + rng.normal(0.0, noise_mps2, ts.size)
    y = np.round(y / quantum_mps2) * quantum_mps2
    return [
        Sample(float(a), Signal.LONGITUDINAL_ACCEL, float(b)) for a, b in zip(ts, y, strict=True)
    ]


def merged(*streams: list[Sample]) -> list[Sample]:
    """Several sample streams in one time order (stable: ties keep stream order)."""
    out = [s for stream in streams for s in stream]
    out.sort(key=lambda s: s.t_s)
    return out


def wheel_threshold(samples: list[Sample], threshold_mps: float = 0.33) -> list[Sample]:
    """vehicle_speed reads 0 below the ABS sensors' threshold (1.2 km/h here)."""
    return [
        Sample(s.t_s, s.signal, 0.0)
        if s.signal is Signal.VEHICLE_SPEED and s.value < threshold_mps
        else s
        for s in samples
    ]
