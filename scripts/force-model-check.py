#!/usr/bin/env python3
"""How far the calibrated driveline force model is from the simulator's true one, by gear.

    .venv/bin/python scripts/force-model-check.py [--config configs/sim-xkr-fusion.yaml]
        [--scenarios a_road,country,heavy_300kg,torque_plus5] [--seed 0]

The fusion and robust methods learn the mass as force / acceleration, so a driveline
force that is k times the true one reads as a mass k times the true one wherever the
mass learns. This prints, per scenario, gear and converter state (locked: slip at most
50 rpm, the robust method's learning limit), on the front end's valid rows with the
brakes off and no torque multiplication: the least-squares fit

    modelled force = k x true force + c

where the modelled force is the config's driveline (gradientd.model.driveline.wheel_force_n) of
the ideal Te mu i_g i_d / r minus the engine-side rotating mass times the measured acceleration
(what the methods use, without the wheels' own inertia), and the true force is the
simulator's driveline force at the wheels (Truth.wheel_torque_nm / r), averaged over the
front end's window and taken at its lag. k - 1 in % is the mass error that gear's force
teaches; c is a constant force error (the bias state takes it).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gradientd.config import load_config  # noqa: E402
from gradientd.estimation import front_end_batch  # noqa: E402
from gradientd.model.driveline import DrivelineModel, wheel_force_n  # noqa: E402
from gradientd.model.vehicle import FlatRoadModel, ideal_force_n  # noqa: E402
from gradientd.samples import Status  # noqa: E402

LOCKED_SLIP_RPM = 50.0
MAX_BRAKE_BAR = 0.3


def window_mean(t: np.ndarray, y: np.ndarray, at: np.ndarray, window_s: float) -> np.ndarray:
    """Mean of y(t) over [at - window_s, at] (trapezoid integral over the window)."""
    area = np.concatenate(([0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))))
    hi = np.interp(at, t, area)
    lo = np.interp(at - window_s, t, area)
    return (hi - lo) / window_s


def check(name: str, seed: int, cfg) -> list[tuple]:
    from gradientd.sim.scenarios import build_drive

    drive = build_drive(name, seed)
    veh = cfg.vehicle
    front = front_end_batch(cfg.signals.samples_from_drive(drive), veh, cfg.estimator)
    dl = DrivelineModel.build(veh)
    if not dl.params.calibrated:
        raise SystemExit(f"{name}: the config has no calibrated driveline")
    model = FlatRoadModel.build(veh, cfg.estimator.model)
    m0, r = veh.mass_kg, veh.tyre_radius_m
    wheel_kg = dl.params.wheel_inertia_kgm2 / (r * r)
    t, v, af = front.t_s, front.speed_mps, front.accel_flat_mps2
    am, g, brake, mu, slip = (
        front.accel_measured_mps2,
        front.model_gear,
        front.brake_bar,
        front.mu,
        front.slip_rpm,
    )
    if g is None or brake is None or mu is None or slip is None:
        raise SystemExit("the front end's batch gave no gear, brake, mu or slip columns")
    bp = np.maximum(brake, 0.0)
    rows = (front.status == int(Status.VALID)) & (g >= 0) & (bp <= MAX_BRAKE_BAR) & (mu <= 1.0)
    # the front end's rows describe its window (least squares over window_s): the truth
    # is averaged over the same span
    win = cfg.estimator.filter.window_s
    tr = drive.truth
    true_f = window_mean(tr.t_s, tr.wheel_torque_nm / r, t, win)
    out = []
    for gear in sorted(set(int(x) for x in g[rows])):
        for locked in (True, False):
            sel = rows & (g == gear) & ((np.abs(slip) <= LOCKED_SLIP_RPM) == locked)
            if sel.sum() < 50:
                continue
            # as the methods do (fusion._force, robust): F_ideal from the paper's
            # lag-matched prediction, m0 (a_flat + eta_g) = F_ideal - kb bp - (A + B v + C v^2)
            vs = v[sel]
            kb_bp = bp[sel] * veh.brake_coefficient_n_per_bar
            ideal = ideal_force_n(af[sel], model.etas[gear], kb_bp, vs, m0, model.coeffs)
            driveline_n = wheel_force_n(
                ideal, vs, dl.efficiency[gear], dl.loss_n[gear], dl.params, dl.ratio[gear] > 0.0
            )
            engine_side_kg = dl.extra_mass_kg(gear, True) - wheel_kg
            y = driveline_n - engine_side_kg * am[sel]
            x = true_f[sel]
            if np.ptp(x) < 100.0:  # too little spread of the force to fit a slope
                k = c = float("nan")
            else:
                k, c = np.linalg.lstsq(np.vstack([x, np.ones_like(x)]).T, y, rcond=None)[0]
            out.append((name, gear, locked, int(sel.sum()), float(np.mean(x)), float(np.ptp(x)),
                        k, c, float(np.mean(y - x)), float(np.std(y - x))))  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="configs/sim-xkr-fusion.yaml", help="the config")
    ap.add_argument("--scenarios", default="a_road,country,heavy_300kg,torque_plus5",
                    help="comma-separated scenario names (gradientd.sim.scenarios)")  # fmt: skip
    ap.add_argument("--seed", type=int, default=0, help="the drives' seed")
    args = ap.parse_args(argv)
    cfg = load_config(ROOT / args.config)
    print("| scenario | gear | converter | rows | mean true N | span N | k | k - 1 % | c N "
          "| mean error N | std error N |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name in args.scenarios.split(","):
        for s, gear, locked, n, mx, span, k, c, me, se in check(name, args.seed, cfg):
            state = "locked" if locked else "slipping"
            print(f"| {s} | {gear} | {state} | {n} | {mx:.0f} | {span:.0f} | {k:.3f} | "
                  f"{100 * (k - 1):+.1f} | {c:+.0f} | {me:+.0f} | {se:.0f} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
