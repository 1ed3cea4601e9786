#!/usr/bin/env python3
"""Stop-gap calibration of configs/sim-xkr-calibrated.yaml from the simulator's calibration
drives, for as long as `gradientd calibrate` (issue #2) is not available.

    .venv/bin/python scripts/sim-calibrate-fallback.py DIR   # DIR from gradientd simulate

Reads only what a user would have: the CAN logs in DIR (cal_coastdown.log, cal_braking.log,
cal_level_mixed.log, cal_mixed_hilly.log, cal_mixed_urban.log), decoded through the config's
DBC and signal map, plus datasheet values (mass as weighed, gear ratios, the converter
manufacturer's chart). Never the truth files. Fits, in the paper's order:
  1. coastdown A, B, C: least squares of -m a on [1, v, v^2] in neutral, brakes off;
  2. kb: least squares of the braking force left after A + B v + C v^2, in neutral;
  3. the inclinometer benchmark (gain and zero) on the level drive, as the paper does;
  4. eta per gear: median of (a_flat - a_measured - g sin theta_benchmark) on the mixed
     drives (the exact minimiser of the paper's mean absolute error, per gear).
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gradientd.config import load_config  # noqa: E402
from gradientd.estimator import estimate_batch  # noqa: E402
from gradientd.replay import load_samples  # noqa: E402
from gradientd.samples import Signal, Status  # noqa: E402

G = 9.80665
BASE = ROOT / "configs" / "jaguar-xkr.yaml"
OUT = ROOT / "configs" / "sim-xkr-calibrated.yaml"
# The converter manufacturer's chart of the simulated car (a datasheet, like the ratios).
CHART_SR = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.86]
CHART_MU = [1.95, 1.824, 1.701, 1.58, 1.463, 1.349, 1.24, 1.137, 1.044, 1.0]


def held(samples, signal, t):
    """The last value of `signal` at each time t (NaN before the first)."""
    ts = np.array([s.t_s for s in samples if s.signal == signal])
    vs = np.array([s.value for s in samples if s.signal == signal])
    if ts.size == 0:
        return np.full(len(t), np.nan)
    i = np.searchsorted(ts, t, side="right") - 1
    return np.where(i >= 0, vs[np.clip(i, 0, None)], np.nan)


def trailing_mean(samples, signal, t, window_s):
    """Mean of `signal` over (t - window, t]: the same lag as the differentiator's."""
    ts = np.array([s.t_s for s in samples if s.signal == signal])
    vs = np.array([s.value for s in samples if s.signal == signal])
    c = np.concatenate([[0.0], np.cumsum(vs)])
    hi = np.searchsorted(ts, t, side="right")
    lo = np.searchsorted(ts, t - window_s, side="right")
    n = hi - lo
    return np.where(n > 0, (c[hi] - c[lo]) / np.maximum(n, 1), np.nan)


def run(config, samples):
    r = estimate_batch(samples, config.vehicle, config.estimator)
    brake = held(samples, Signal.BRAKE_PRESSURE, r.t_s)
    return r, brake


def write_config(text: str, values: dict) -> str:
    def sub(key, val):
        nonlocal text
        text, n = re.subn(rf"^(  {key}:).*$", rf"\g<1> {val}", text, count=1, flags=re.M)
        assert n == 1, key

    for k, v in values.items():
        if k not in ("eta", "chart"):
            sub(k, v)
    eta = values["eta"]
    text, n = re.subn(
        r"^  eta_mps2: \{[^}]*\}",
        "  eta_mps2: {" + ", ".join(f"{g}: {eta[g - 1]:.4f}" for g in range(1, 8)) + "}",
        text,
        flags=re.M,
    )
    assert n == 1
    sr, mu = values["chart"]
    text, n = re.subn(
        r"^  torque_converter:\n(    .*\n)+",
        "  torque_converter:  # the converter manufacturer's chart\n"
        f"    speed_ratio:  [{', '.join(f'{x:g}' for x in sr)}]\n"
        f"    torque_ratio: [{', '.join(f'{x:g}' for x in mu)}]\n"
        f"    coupling_speed_ratio: {sr[-1]:g}\n",
        text,
        flags=re.M,
    )
    assert n == 1
    text = re.sub(r"^  # Representative converter chart.*\n", "", text, flags=re.M)
    return re.sub(
        r"^  # Representative values; re-fit.*$",
        "  # Fitted per gear from the calibration drives (gears without data: representative).",
        text,
        flags=re.M,
    )


def main(argv: list[str]) -> int:
    logs = Path(argv[1] if len(argv) > 1 else "build/sim-calibration")
    base_text = BASE.read_text()
    # start from the datasheet values with the manufacturer's converter chart; gears the
    # drives cannot calibrate (no valid rows) keep the base config's representative eta
    eta0 = list(load_config(BASE).vehicle.eta_mps2)
    OUT.write_text(write_config(base_text, {"eta": eta0, "chart": (CHART_SR, CHART_MU)}))
    cfg = load_config(OUT)
    m = cfg.vehicle.mass_kg

    # 1. coastdown
    s_cd = load_samples([logs / "cal_coastdown.log"], cfg)
    r, bp = run(cfg, s_cd)
    k = (r.gear == 0) & (r.speed_mps > 6.0) & (r.speed_mps < 32.0) & (bp < 0.2)
    v, a = r.speed_mps[k], r.accel_measured_mps2[k]
    x = np.column_stack([np.ones_like(v), v, v * v])
    (ca, cb, cc), *_ = np.linalg.lstsq(x, -m * a, rcond=None)
    res = -m * a - x @ np.array([ca, cb, cc])
    print(f"coastdown: A={ca:.1f} N B={cb:.4f} N/(m/s) C={cc:.4f} N/(m/s)^2 "
          f"(rows {k.sum()}, residual rms {np.sqrt(np.mean(res**2)):.1f} N)")  # fmt: skip

    # 2. brake coefficient
    s_br = load_samples([logs / "cal_braking.log"], cfg)
    r, bp = run(cfg, s_br)
    bp_lag = trailing_mean(s_br, Signal.BRAKE_PRESSURE, r.t_s, cfg.estimator.filter.window_s)
    steady = np.abs(bp - bp_lag) < 0.3
    k = (r.gear == 0) & (r.speed_mps > 6.0) & (bp_lag > 3.0) & steady
    v = r.speed_mps[k]
    y = -m * r.accel_measured_mps2[k] - (ca + cb * v + cc * v * v)
    kb = float(np.sum(y * bp_lag[k]) / np.sum(bp_lag[k] ** 2))
    print(f"brakes: kb={kb:.1f} N/bar (rows {k.sum()}, "
          f"residual rms {np.sqrt(np.mean((y - kb * bp_lag[k]) ** 2)):.1f} N)")  # fmt: skip

    values = {
        "coastdown_a_n": f"{ca:.2f}",
        "coastdown_b_n_per_mps": f"{cb:.4f}",
        "coastdown_c_n_per_mps2": f"{cc:.4f}",
        "rolling_resistance_f": f"{ca / (m * G):.5f}",
        "drag_coefficient_cw": f"{2 * cc / (cfg.vehicle.air_density_kg_per_m3 * 2.2):.4f}",
        "brake_coefficient_n_per_bar": f"{kb:.1f}",
        "eta": eta0,
        "chart": (CHART_SR, CHART_MU),
    }
    OUT.write_text(write_config(base_text, values))
    cfg = load_config(OUT)
    win = cfg.estimator.filter.window_s

    # 3. benchmark on the level drive: inclinometer = zero + gain * a (gain absorbs pitch)
    s_lv = load_samples([logs / "cal_level_mixed.log"], cfg)
    r, bp = run(cfg, s_lv)
    inc = trailing_mean(s_lv, Signal.INCLINOMETER, r.t_s, win)
    k = (r.speed_mps > 3.0) & np.isfinite(inc) & np.isfinite(r.accel_measured_mps2)
    (zero, gain), *_ = np.linalg.lstsq(
        np.column_stack([np.ones(k.sum()), r.accel_measured_mps2[k]]), inc[k], rcond=None
    )
    print(f"benchmark: zero {zero:+.3f} deg, gain {gain:.3f} deg per m/s^2")

    # 4. eta per gear on the mixed drives, against the benchmark
    resid: dict[int, list[np.ndarray]] = {g: [] for g in range(1, 8)}
    for name in ("cal_level_mixed", "cal_mixed_hilly", "cal_mixed_urban"):
        s = load_samples([logs / f"{name}.log"], cfg)
        r, bp = run(cfg, s)
        inc = trailing_mean(s, Signal.INCLINOMETER, r.t_s, win)
        theta = np.radians(inc - zero - gain * r.accel_measured_mps2)
        ok = (r.status == int(Status.VALID)) & np.isfinite(theta)
        rr = r.accel_flat_mps2 - r.accel_measured_mps2 - G * np.sin(theta)
        for g in range(1, 8):
            resid[g].append(rr[ok & (r.gear == g)])
    eta = list(cfg.vehicle.eta_mps2)
    for g in range(1, 8):
        x = np.concatenate(resid[g])
        if x.size >= 200:
            eta[g - 1] += float(np.median(x))
            ame = float(np.mean(np.abs(x - np.median(x))))
            print(f"eta[{g}] = {eta[g - 1]:+.4f} m/s^2 (rows {x.size}, AME {ame:.4f} m/s^2)")
        else:
            print(f"eta[{g}]: only {x.size} rows, kept {eta[g - 1]:+.4f}")
    values["eta"] = eta
    header = (
        "# Calibrated from the simulator's calibration drives (scripts/sim-calibrate.sh):\n"
        "# coastdown A/B/C, kb and eta fitted from the CAN logs only; mass, ratios, tyre and\n"
        "# the converter chart are datasheet values. Generated - do not edit by hand.\n"
    )
    OUT.write_text(header + write_config(base_text, values))
    load_config(OUT)
    print(f"wrote {OUT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
