"""The true powertrain: engine, torque converter with lock-up, 5-speed automatic.

Written independently of the estimator's vehicle model and deliberately richer:
speed-dependent engine torque and drag, a converter with a capacity factor and a
torque ratio that falls to 1 at the coupling point, shift schedules with hysteresis,
mesh efficiencies per gear, spin losses and accessory loads the ECU does not report.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

RPM = 60.0 / (2.0 * math.pi)  # rad/s -> rpm


@dataclass(frozen=True)
class EngineParams:
    """A 4.2 l supercharged V8 in the manner of the XKR's (about 540 N*m)."""

    inertia_kgm2: float = 0.21  # crank, flywheel, converter pump
    idle_rpm: float = 720.0
    max_rpm: float = 6250.0
    torque_lag_s: float = 0.09  # manifold/boost filling
    # full-load torque curve (rpm, N*m)
    full_load: tuple[tuple[float, float], ...] = (
        (600.0, 300.0),
        (1000.0, 390.0),
        (2000.0, 500.0),
        (3000.0, 535.0),
        (4000.0, 540.0),
        (5000.0, 510.0),
        (6250.0, 440.0),
    )
    # closed-throttle (overrun, fuel cut) drag: T = -(a + b rpm)
    drag_a_nm: float = 18.0
    drag_b_nm_per_rpm: float = 0.0065
    # accessories the ECU torque does not include
    alternator_w: float = 900.0
    alternator_eff: float = 0.55
    ac_w: float = 2600.0  # compressor when clutched in
    trans_pump_a_nm: float = 3.0  # transmission oil pump on the engine shaft
    trans_pump_b_nm_per_rads: float = 0.012


def full_load_torque(p: EngineParams, rpm: float) -> float:
    pts = p.full_load
    if rpm <= pts[0][0]:
        return pts[0][1]
    for (r0, t0), (r1, t1) in itertools.pairwise(pts):
        if rpm <= r1:
            return t0 + (t1 - t0) * (rpm - r0) / (r1 - r0)
    # past the rev limit the engine management cuts fuel
    return 0.0


def drag_torque(p: EngineParams, rpm: float) -> float:
    return -(p.drag_a_nm + p.drag_b_nm_per_rpm * rpm)


@dataclass(frozen=True)
class ConverterParams:
    """Torque converter: pump torque c(SR) w_e^2, torque ratio mu(SR), lock-up clutch."""

    k_stall: float = 0.0073  # N*m/(rad/s)^2 at SR = 0 (stall about 2400 rpm at 450 N*m)
    mu_stall: float = 1.95
    coupling_sr: float = 0.86  # above this the converter is a fluid coupling (mu = 1)
    mu_exponent: float = 1.15  # shape of mu(SR) between stall and coupling
    lockup_capacity_nm: float = 900.0
    lockup_ramp_s: float = 0.8  # lock-up clutch pressure ramp
    # lock-up on above these speeds (km/h) in gears 3, 4, 5; off 6 km/h below
    lockup_kph: tuple[float, float, float] = (55.0, 58.0, 62.0)
    lockup_max_pedal: float = 0.75


def converter_mu(c: ConverterParams, sr: float) -> float:
    """Torque multiplication at speed ratio sr (turbine/pump)."""
    if sr >= c.coupling_sr:
        return 1.0
    if sr <= 0.0:
        return c.mu_stall
    return 1.0 + (c.mu_stall - 1.0) * (1.0 - sr / c.coupling_sr) ** c.mu_exponent


def converter_torques(c: ConverterParams, we: float, wt: float) -> tuple[float, float]:
    """Pump torque (load on the engine) and turbine torque, both N*m, for speeds in rad/s.

    Drive (w_t < w_e): T_p = k w_e^2 (1 - SR^4), T_t = mu T_p.  Overrun (w_t > w_e): the
    coupling is driven backwards, T_p = T_t = -k w_t^2 (1 - (w_e/w_t)^4).  Both vanish at
    SR = 1; losses T_p w_e - T_t w_t are never negative because mu SR <= 1.
    """
    if we <= 0.0 and wt <= 0.0:
        return 0.0, 0.0
    if wt <= we:
        sr = wt / we if we > 0 else 0.0
        tp = c.k_stall * we * we * (1.0 - sr**4)
        return tp, converter_mu(c, sr) * tp
    q = we / wt
    tp = -c.k_stall * wt * wt * (1.0 - q**4)
    return tp, tp


@dataclass(frozen=True)
class GearboxParams:
    """ZF-style 5-speed automatic of the XKR, final drive and shift behaviour."""

    ratios: tuple[float, float, float, float, float] = (3.59, 2.19, 1.41, 1.00, 0.83)
    reverse_ratio: float = 3.16
    final_drive: float = 3.06
    mesh_eff: tuple[float, float, float, float, float] = (0.955, 0.962, 0.968, 0.988, 0.966)
    reverse_eff: float = 0.95
    final_drive_eff: float = 0.975
    turbine_inertia_kgm2: float = 0.085  # turbine, input shaft, planetary sets
    input_drag_a_nm: float = 1.2  # clutch pack drag and churning at the input
    input_drag_b_nm_per_rads: float = 0.0045
    fill_s: float = 0.12  # shift: clutch fill, gear signal already 7, old ratio still engaged
    inertia_phase_s: float = 0.34  # speed change; +/- some with load
    upshift_torque_cut: float = 0.40  # ECU torque reduction during upshift inertia phase
    # upshift line n -> n+1 in km/h at zero and full pedal; downshift lines below it
    upshift_kph: tuple[tuple[float, float], ...] = (
        (16.0, 58.0),
        (30.0, 95.0),
        (46.0, 140.0),
        (63.0, 185.0),
    )
    downshift_gap_kph: tuple[float, ...] = (9.0, 13.0, 16.0, 19.0)
    kickdown_pedal: float = 0.9
    min_dwell_s: float = 1.2  # no new shift within this of the last one


def upshift_speed_kph(g: GearboxParams, gear: int, pedal: float) -> float:
    lo, hi = g.upshift_kph[gear - 1]
    return lo + (hi - lo) * min(1.0, max(0.0, pedal)) ** 1.3


def downshift_speed_kph(g: GearboxParams, gear: int, pedal: float) -> float:
    """Speed below which gear `gear` (2..5) shifts down to gear-1."""
    lo, hi = g.upshift_kph[gear - 2]
    up = lo + (hi - lo) * min(1.0, max(0.0, pedal)) ** 1.3
    return max(lo - g.downshift_gap_kph[gear - 2] * 0.6, up - g.downshift_gap_kph[gear - 2])


def choose_gear(g: GearboxParams, gear: int, speed_kph: float, pedal: float) -> int:
    """The TCM's shift decision: the gear it wants now, one step at a time."""
    if gear < 5 and speed_kph > upshift_speed_kph(g, gear, pedal):
        return gear + 1
    if gear > 1:
        down = downshift_speed_kph(g, gear, pedal)
        if pedal >= g.kickdown_pedal:
            down += 25.0
        if speed_kph < down:
            return gear - 1
    return gear
