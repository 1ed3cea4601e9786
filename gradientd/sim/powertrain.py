"""The true powertrain: engine, torque converter with lock-up, stepped automatic gearbox.

Written independently of the estimator's vehicle model and deliberately richer:
speed-dependent engine torque and drag, a converter with a capacity factor and a
torque ratio that falls to 1 at the coupling point, shift schedules with hysteresis,
mesh efficiencies per gear, spin losses and accessory loads the ECU does not report.
The defaults are the XKR's (4.2 l V8, 5-speed automatic); other cars (gradientd.sim.cars)
give their own values, any number of forward gears.  The gearboxes as the loop steps
them are automatic.py, dct.py and cvt.py; the engine's ECU is engine.py.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Protocol

RPM = 60.0 / (2.0 * math.pi)  # rad/s -> rpm


@dataclass(frozen=True)
class EngineParams:
    """An engine: full-load curve, drag, lag, idle; defaults: a 4.2 l supercharged V8 in
    the manner of the XKR's (about 540 N*m)."""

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
    cylinders: int = 8  # firing frequency = cylinders / 2 per revolution (vibration)
    # the ECU adds the accessories' torque to the pedal's demand (read by the stepped
    # automatic's engine model, engine.AutomaticEngine: no on the XKR; the dual-clutch and
    # CVT cars' model, engine.Engine, always does)
    demand_includes_accessories: bool = False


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
    # lock-up on above these speeds (km/h) in gears lockup_from_gear, +1, ... (3, 4, 5 on
    # the XKR); off 6 km/h below
    lockup_kph: tuple[float, ...] = (55.0, 58.0, 62.0)
    lockup_max_pedal: float = 0.75
    lockup_from_gear: int = 3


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
    """Stepped automatic with a torque converter: ratios, final drive, shift behaviour.

    Defaults: the ZF-style 5-speed automatic of the XKR.  Gear codes inside the simulator:
    0 neutral, 1..N forward, N+1 reverse, N+2 shift in progress (the paper's codes for N=5).
    """

    ratios: tuple[float, ...] = (3.59, 2.19, 1.41, 1.00, 0.83)
    reverse_ratio: float = 3.16
    final_drive: float = 3.06
    mesh_eff: tuple[float, ...] = (0.955, 0.962, 0.968, 0.988, 0.966)
    reverse_eff: float = 0.95
    final_drive_eff: float = 0.975
    turbine_inertia_kgm2: float = 0.085  # turbine, input shaft, planetary sets
    input_drag_a_nm: float = 1.2  # clutch pack drag and churning at the input
    input_drag_b_nm_per_rads: float = 0.0045
    fill_s: float = 0.12  # shift: clutch fill, gear signal already 7, old ratio still engaged
    inertia_phase_s: float = 0.34  # speed change; +/- some with load
    upshift_torque_cut: float = 0.40  # ECU torque reduction during upshift inertia phase
    # upshift line n -> n+1 in km/h at zero and full pedal (N-1 lines); downshift below it
    upshift_kph: tuple[tuple[float, float], ...] = (
        (16.0, 58.0),
        (30.0, 95.0),
        (46.0, 140.0),
        (63.0, 185.0),
    )
    downshift_gap_kph: tuple[float, ...] = (9.0, 13.0, 16.0, 19.0)
    kickdown_pedal: float = 0.9
    min_dwell_s: float = 1.2  # no new shift within this of the last one
    skip_downshifts: bool = False  # braking hard: straight down to the gear the speed needs
    shift_pedal_exponent: float = 1.3  # shift lines between zero and full pedal: pedal ** this
    # > 0: downshift this share below the upshift line (with a floor per gear 2..N), instead
    # of the XKR's gaps in km/h
    downshift_hysteresis: float = 0.0
    downshift_floor_kph: tuple[float, ...] = ()

    @property
    def n_forward(self) -> int:
        return len(self.ratios)


def rpm_schedule(
    ratios: tuple[float, ...],
    final_drive: float,
    radius_m: float,
    light_rpm: float,
    full_rpm: float,
    floor_rpm: float = 1000.0,
) -> dict[str, tuple]:
    """Shift lines from engine speeds, as keyword arguments of a gearbox: leave gear n when
    the engine reaches `light_rpm` at zero pedal, `full_rpm` at full pedal; shift down
    when the speed falls a hysteresis below the line (downshift_hysteresis), but never
    let the engine drop below `floor_rpm` in the higher gear."""
    kph_per_rpm = [radius_m / (i * final_drive) * (2.0 * math.pi / 60.0) * 3.6 for i in ratios]
    lines = tuple((round(light_rpm * k, 1), round(full_rpm * k, 1)) for k in kph_per_rpm[:-1])
    return {
        "upshift_kph": lines,
        "downshift_gap_kph": tuple(round(0.25 * lo + 2.0, 1) for lo, _ in lines),
        "downshift_floor_kph": tuple(round(floor_rpm * k, 1) for k in kph_per_rpm[1:]),
    }


class ShiftSchedule(Protocol):
    """What the shift decision reads of a stepped gearbox (GearboxParams, DctParams)."""

    @property
    def ratios(self) -> tuple[float, ...]: ...
    @property
    def upshift_kph(self) -> tuple[tuple[float, float], ...]: ...
    @property
    def downshift_gap_kph(self) -> tuple[float, ...]: ...
    @property
    def downshift_floor_kph(self) -> tuple[float, ...]: ...
    @property
    def downshift_hysteresis(self) -> float: ...
    @property
    def shift_pedal_exponent(self) -> float: ...
    @property
    def kickdown_pedal(self) -> float: ...
    @property
    def skip_downshifts(self) -> bool: ...


def upshift_speed_kph(g: ShiftSchedule, gear: int, pedal: float) -> float:
    lo, hi = g.upshift_kph[gear - 1]
    return lo + (hi - lo) * min(1.0, max(0.0, pedal)) ** g.shift_pedal_exponent


def downshift_speed_kph(g: ShiftSchedule, gear: int, pedal: float) -> float:
    """Speed below which gear `gear` (2..N) shifts down to gear-1."""
    lo, hi = g.upshift_kph[gear - 2]
    up = lo + (hi - lo) * min(1.0, max(0.0, pedal)) ** g.shift_pedal_exponent
    if g.downshift_hysteresis > 0.0:
        # a share below the upshift line at this pedal, but not lugging the engine
        return max(g.downshift_floor_kph[gear - 2], (1.0 - g.downshift_hysteresis) * up)
    return max(lo - g.downshift_gap_kph[gear - 2] * 0.6, up - g.downshift_gap_kph[gear - 2])


def choose_gear(g: ShiftSchedule, gear: int, speed_kph: float, pedal: float) -> int:
    """The TCM's shift decision: the gear it wants now, one step at a time (any gearbox
    with `ratios`, `upshift_kph`, `downshift_gap_kph` and `kickdown_pedal`)."""
    if gear < len(g.ratios) and speed_kph > upshift_speed_kph(g, gear, pedal):
        return gear + 1
    if gear > 1:
        down = downshift_speed_kph(g, gear, pedal)
        if pedal >= g.kickdown_pedal:
            # kickdown: shift down early, but never into a gear the speed is already past
            # the upshift line of (the TCM would shift straight back up: it stays)
            down = min(down + 25.0, upshift_speed_kph(g, gear - 1, pedal) - 5.0)
        if speed_kph < down:
            if g.skip_downshifts:
                # as many gears down as the speed asks for at once (8-speed, DCT)
                want = gear - 1
                kick = 25.0 if pedal >= g.kickdown_pedal else 0.0
                while want > 1 and speed_kph < min(
                    downshift_speed_kph(g, want, pedal) + kick,
                    upshift_speed_kph(g, want - 1, pedal) - 5.0,
                ):
                    want -= 1
                return want
            return gear - 1
    return gear
