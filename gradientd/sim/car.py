"""The true car: the one loop that integrates body, wheels, driveline and engine in time.

Every step: the road's gradient, the driver (or ACC) every 20 ms, the brake pressure, the
gearbox's control (selector, shifts, lock-up), the engine, the forces on the body, the
gearbox's driveline solve, the energy booked, body pitch, one recorded row.  What differs
between gearboxes is a `Transmission` (automatic.py, dct.py, cvt.py), chosen by the type
of `CarParams.gearbox` in `TRANSMISSIONS`: adding a gearbox is one class and one entry.
Explicit integration at a fixed step (5 ms by default); every power flow is booked so
tests can check the energy balance.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from gradientd.sim.automatic import SteppedAutomatic
from gradientd.sim.body import COLUMNS, Pitch, Surroundings, rough_road_pitch_deg
from gradientd.sim.cvt import Cvt
from gradientd.sim.dct import DualClutch
from gradientd.sim.powertrain import EngineParams, GearboxParams
from gradientd.sim.road import Road
from gradientd.sim.types import CarParams, CvtParams, DctParams, Environment, Record


class EngineModel(Protocol):
    """The engine as the loop steps it (engine.py)."""

    idle_w: float
    te: float  # the crank torque the ECU is making (after its lag), N*m

    def __init__(
        self, eng: EngineParams, env: Environment, sur: Surroundings, dt_s: float
    ) -> None: ...

    def step(
        self, k: int, t: float, pedal: float, we: float, floor_nm: float, cut: float
    ) -> tuple[float, float, float]:
        """(ECU-side torque, net crank torque, share of the torque a shift cut left)."""
        ...


class Transmission(Protocol):
    """A gearbox between engine and wheels, as the loop drives it, in this order per step:
    `driver_gain` (when the driver acts), `body_mass`, `control`, `drive`, `record`.  It
    keeps its own state (gear, clutches, turbine...) and energy ledger."""

    # how the drives of this gearbox were pinned: the engine model, the noise's scaling
    @property
    def engine_model(self) -> type[EngineModel]: ...
    @property
    def stepwise_noise(self) -> bool: ...

    def __init__(self, car: CarParams, dt_s: float) -> None: ...

    def start(self, v_mps: float, idle_w: float) -> float:
        """Set the state for a start at `v_mps` (0: at rest, selector in D); the engine's
        speed (rad/s)."""
        ...

    def driver_gain(self) -> float:
        """Engine rad/s per m/s as the driver feels it (0 while nothing is engaged)."""
        ...

    def body_mass(self, mass_kg: float) -> float:
        """The body's equivalent mass: `mass_kg` plus what turns with the wheels."""
        ...

    def kinetic_j(self, m_body: float, v: float, we: float) -> float:
        """Kinetic energy of body and rotating parts."""
        ...

    def control(
        self, t: float, sel: str, v: float, speed_kph: float, pedal: float, we: float
    ) -> tuple[float, float]:
        """Selector, shift and clutch decisions for this step; (floor_nm, cut) for the
        engine (a rev-matching demand floor, a shift torque cut as a share)."""
        ...

    def drive(
        self, t: float, v: float, we: float, pedal: float, brake_cmd: float, te_net: float,
        f_other: float, f_fric: float, m_body: float,
    ) -> tuple[float, float, float, float]:  # fmt: skip
        """Solve the driveline: (body acceleration, v and engine speed after the step,
        drive force at the wheels); books its energy, keeps its own next state."""
        ...

    def record(self, v: float) -> tuple[float, float, float, float, float, float, float, float]:
        """This step's wt_rads, gear_sig, lockup, gear_engaged, gear_code, input_rads,
        ratio, clutch (body.COLUMNS; `v`: the speed at the step's start); then the state
        moves on to what `drive` computed for the next step."""
        ...

    def energy(self) -> dict[str, float]:
        """The ledger: engine_j and the driveline's losses (J), snap_j last."""
        ...


TRANSMISSIONS: dict[type, type[Transmission]] = {
    GearboxParams: SteppedAutomatic,
    DctParams: DualClutch,
    CvtParams: Cvt,
}


def simulate(
    car: CarParams,
    road: Road,
    driver,
    env: Environment,
    duration_s: float,
    rng: np.random.Generator,
    dt_s: float = 0.005,
    initial_speed_mps: float = 0.0,
) -> Record:
    """Integrate the car along `road` under `driver` for `duration_s`; one row per step.

    Every gearbox records the same columns (body.COLUMNS); `rng` gives the gusts and the
    A/C load (body.Surroundings), drawn up front.
    """
    box = TRANSMISSIONS[type(car.gearbox)](car, dt_s)
    n = round(duration_s / dt_s) + 1
    sur = Surroundings(car, road, env, rng, n, dt_s, box.stepwise_noise)
    engine = box.engine_model(car.engine, env, sur, dt_s)
    pitch = Pitch(car)
    out = {c: np.empty(n) for c in COLUMNS}
    rec = [out[c] for c in COLUMNS]

    s = 0.0
    v = 0.0
    mass = car.mass_kg
    p_brake = 20.0
    we = box.start(initial_speed_mps, engine.idle_w)
    if initial_speed_mps > 0.0:
        # start cruising (the paper's ACC and motorway runs), off the brake, at light load
        v = initial_speed_mps
        p_brake = 0.0
        engine.te = 60.0
    pedal = brake_cmd = 0.0
    sel = "D"
    heading = 1.0
    a_prev = 0.0
    driver_every = max(1, round(0.02 / dt_s))
    driver.set_step(driver_every * dt_s)
    e_brake = e_res = 0.0
    e0 = None
    theta_at, forces, engine_step, pitch_step = sur.theta, sur.forces, engine.step, pitch.step
    control, drive, record = box.control, box.drive, box.record
    brake_lag, mech_drag = car.brake_lag_s, car.mech_drag_n

    for k in range(n):
        t = k * dt_s
        theta = theta_at(s)
        sin_t = math.sin(theta)
        cos_t = math.cos(theta)
        if k % driver_every == 0:
            # the driver (or ACC) acts every 20 ms; pedal and brake hold in between
            pedal, brake_cmd, sel = driver.step(t, s, v, a_prev, theta, box.driver_gain(), we)
            dm = driver.take_mass_change()
            if dm:
                mass += dm
            heading = driver.heading
        m_body = box.body_mass(mass)
        if e0 is None:
            e0 = box.kinetic_j(m_body, v, we)
        p_brake += (brake_cmd - p_brake) * dt_s / brake_lag
        floor_nm, cut = control(t, sel, v, abs(v) * 3.6, pedal, we)
        te_gross, te_net, kept = engine_step(k, t, pedal, we, floor_nm, cut)
        f_other, f_fric, f_brake, f_aero, f_roll, f_visc, wind = forces(
            k, v, sin_t, cos_t, heading, mass, p_brake
        )
        acc, v_new, we_new, f_dl = drive(
            t, v, we, pedal, brake_cmd, te_net, f_other, f_fric, m_body
        )
        # friction and air work on the body (gravity is booked as potential energy)
        e_res += (f_aero + f_visc) * v * dt_s + (f_roll + mech_drag) * abs(v) * dt_s
        e_brake += f_brake * abs(v) * dt_s
        pitch_deg = pitch_step(acc, dt_s)
        # record the state at t (before the update)
        wt, gear_sig, lockup, engaged, code, w_in, ratio, clutch = record(v)
        rec[0][k] = t
        rec[1][k] = v
        rec[2][k] = acc
        rec[3][k] = s
        rec[4][k] = we
        rec[5][k] = wt
        rec[6][k] = te_gross
        rec[7][k] = te_net
        rec[8][k] = gear_sig
        rec[9][k] = pedal
        rec[10][k] = p_brake
        rec[11][k] = f_brake
        rec[12][k] = f_dl
        rec[13][k] = wind
        rec[14][k] = mass
        rec[15][k] = pitch_deg
        rec[16][k] = lockup
        rec[17][k] = engaged
        rec[18][k] = theta
        rec[19][k] = kept
        rec[20][k] = code
        rec[21][k] = w_in
        rec[22][k] = ratio
        rec[23][k] = clutch
        # advance
        s += v_new * dt_s
        v = v_new
        we = max(we_new, 0.0)
        a_prev = acc

    if car.load_pitch_deg or road.roughness_m is not None:
        # the body's attitude beyond squat and dive (recorded only: it does not act back)
        out["pitch_deg"] += car.load_pitch_deg + rough_road_pitch_deg(car, road, out["s_m"], dt_s)
    if road.roughness_m is not None and road.roughness_class is not None:
        # how rough the surface under the car is (sensors.py, accelerometer.py shake with it)
        grid = np.arange(road.roughness_class.size) * road.step_m
        out["roughness"] = np.interp(out["s_m"], grid, road.roughness_class)
    ledger = box.energy()
    e_snap = ledger.pop("snap_j")
    energy = {
        "kinetic_start_j": float(e0 or 0.0),
        "kinetic_end_j": box.kinetic_j(box.body_mass(mass), v, we),
        **ledger,
        "brake_j": e_brake,
        "resistance_j": e_res,
        "snap_j": e_snap,
        "final_s_m": s,
    }
    return Record(out, energy)
