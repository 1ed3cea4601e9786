"""Drivers: a human following speed limits and stops, an ACC, and scripted test manoeuvres.

A drive is a list of legs (`Route`, `AccFollow`, `StopAndGo`, `Coastdown`, `BrakeTest`,
`Wait`, `Reverse`); each leg is a generator that receives the car's state every step and yields a
command: a desired acceleration (turned into pedal and brake by the driver's rough
inverse model of the car plus an integral correction) or direct pedal/brake values.
"""

from __future__ import annotations

import math
from collections.abc import Generator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

G = 9.80665


@dataclass
class Obs:
    t: float = 0.0
    s: float = 0.0
    v: float = 0.0
    a: float = 0.0
    theta: float = 0.0
    dt: float = 0.005


# a command: ("a", a_des, selector) or ("raw", pedal, brake_bar, selector)
Cmd = tuple[Any, ...]
LegGen = Generator[Cmd, Obs, None]


@dataclass(frozen=True)
class Style:
    """How the driver drives."""

    accel_mps2: float = 1.6  # comfortable acceleration at low speed
    decel_mps2: float = 1.8  # comfortable braking
    gain_per_s: float = 0.55  # speed error -> acceleration
    speed_factor: float = 1.0  # drives at this share of the limit
    noise_mps2: float = 0.06  # human unsteadiness (OU)
    noise_tau_s: float = 3.0
    smooth_s: float = 0.45  # desired-acceleration smoothing (jerk)


@dataclass(frozen=True)
class Route:
    """Drive along the road from the current position to `end_m` obeying limits and stops."""

    end_m: float
    limits: Sequence[tuple[float, float]]  # (from arc length m, limit m/s), increasing
    stops: Sequence[tuple[float, float, float]] = ()  # (arc length m, dwell s, decel m/s^2)
    bump_speed_mps: float = 4.5
    bumps_m: Sequence[float] = ()
    # the ESC's hill-start assist: pulling away from a stop on a slope, the brake holds
    # while the driver's pedal builds up (off on the XKR's original drives)
    hill_start_assist: bool = False
    # overtakes: (arc length m, seconds) at full throttle from there (kickdown: the
    # gearbox drops one or two gears, the converter's lock-up opens), at most
    # kickdown_over_mps above the limit; skipped with a stop within 250 m or below 10 m/s
    kickdowns: Sequence[tuple[float, float]] = ()
    kickdown_over_mps: float = 9.0


@dataclass(frozen=True)
class AccFollow:
    """Adaptive cruise control behind a lead car for `duration_s` (no braking unless forced)."""

    duration_s: float
    set_speed_mps: float
    lead_mean_mps: float
    lead_sigma_mps: float = 1.0
    lead_tau_s: float = 20.0
    time_gap_s: float = 1.6


@dataclass(frozen=True)
class StopAndGo:
    """A queue that stops and goes: follow a lead car that pulls away to a walking or
    cycling pace, rolls on, stops again and stands, for `duration_s`."""

    duration_s: float
    v_max_mps: tuple[float, float] = (2.0, 7.0)
    stand_s: tuple[float, float] = (3.0, 15.0)
    go_s: tuple[float, float] = (3.0, 12.0)
    time_gap_s: float = 1.2
    min_gap_m: float = 2.5


@dataclass(frozen=True)
class Coastdown:
    """Accelerate to v_high, select neutral, coast to v_low, stop; optionally turn round."""

    v_high_mps: float = 33.0
    v_low_mps: float = 5.0
    turn_round: bool = True


@dataclass(frozen=True)
class BrakeTest:
    """From v_high in neutral, hold a brake pressure until v_low."""

    pressure_bar: float
    v_high_mps: float = 25.0
    v_low_mps: float = 6.0
    neutral: bool = True


@dataclass(frozen=True)
class Wait:
    """Stand still on the brake; passengers may get in (mass change)."""

    duration_s: float
    mass_change_kg: float = 0.0


@dataclass(frozen=True)
class Reverse:
    """Reverse `distance_m` at walking pace, then select drive again."""

    distance_m: float = 8.0


@dataclass(frozen=True)
class DriverModel:
    """What the driver believes about the car (nominal values, not the truth); defaults:
    the XKR (each car in gradientd.sim.cars brings its own)."""

    mass_kg: float = 1950.0
    resist_a_n: float = 200.0
    resist_c: float = 0.55
    brake_n_per_bar: float = 250.0
    engine_peak_nm: float = 520.0
    idle_creep_n: float = 1500.0
    coast_a_nm: float = 20.0  # engine drag on a closed throttle, -(a + b rpm)
    coast_b_nm_per_rpm: float = 0.0065
    driveline_eff: float = 0.93
    launch_n_per_nm: float = 33.0  # wheel force per engine N*m pulling away (1st, converter)
    hill_start_assist: bool = False  # the car's ESC holds the brake pulling away on a slope


@dataclass
class Driver:
    legs: Sequence[object]
    rng: np.random.Generator
    style: Style = field(default_factory=Style)
    model: DriverModel = field(default_factory=DriverModel)
    initial_speed_mps: float = 0.0

    def __post_init__(self) -> None:
        self.heading = 1.0
        self.finished = False
        self._mass_change = 0.0
        self._obs = Obs()
        self._gen = self._run()
        self._noise = 0.0
        self._a_f = 0.0
        self._int = 0.0
        self._pedal: float = 0.0
        self._brake: float = 20.0
        self._sel: str = "D"
        self._started = False

    # -- interface used by car.simulate
    def set_step(self, dt_s: float) -> None:
        """The driver's own control period (it is called every dt_s)."""
        self._obs.dt = dt_s

    def take_mass_change(self) -> float:
        dm, self._mass_change = self._mass_change, 0.0
        return dm

    def step(self, t, s, v, a, theta, g_now, we) -> tuple[float, float, str]:
        o = self._obs
        o.t, o.s, o.v, o.a, o.theta = t, s, v, a, theta
        cmd: Cmd
        try:
            cmd = next(self._gen) if not self._started else self._gen.send(o)
            self._started = True
        except StopIteration:
            self.finished = True
            cmd = ("raw", 0.0, 25.0, self._sel)
        if cmd[0] == "raw":
            _, self._pedal, self._brake, self._sel = cmd
            self._int = 0.0
            self._a_f = a
            return self._pedal, self._brake, self._sel
        a_des, self._sel = cmd[1], cmd[2]
        may_brake = len(cmd) < 4 or cmd[3]
        if abs(g_now) < 1e-6 and self._sel != "N" and abs(v) > 0.5:
            # mid-shift: a driver keeps the pedal where it was
            return self._pedal, self._brake, self._sel
        dt = o.dt
        st = self.style
        self._noise += (-self._noise / st.noise_tau_s) * dt + st.noise_mps2 * math.sqrt(
            2 * dt / st.noise_tau_s
        ) * float(self.rng.standard_normal())
        self._a_f += (a_des + self._noise - self._a_f) * dt / st.smooth_s
        a_cmd = self._a_f
        # integral on acceleration error, bounded
        self._int = max(-1.5, min(1.5, self._int + 0.8 * (a_cmd - a) * dt))
        m = self.model
        sgn = 1.0 if v >= 0 else -1.0
        f_need = m.mass_kg * (a_cmd + self._int + G * math.sin(theta)) + sgn * (
            m.resist_a_n + m.resist_c * v * v
        )
        if abs(g_now) > 1e-6:
            # decide in engine-torque space (works for reverse, where g_now < 0)
            torque = f_need / g_now / m.driveline_eff
            coast_torque = -(m.coast_a_nm + m.coast_b_nm_per_rpm * we * 9.55)
            brake_n = (coast_torque - torque) * abs(g_now)
        else:
            # in neutral or mid-shift: a plausible pedal, brake only for real decelerations
            torque = f_need / 12.0
            coast_torque = -25.0
            brake_n = -200.0 - f_need * sgn
        if brake_n <= 50.0 or not may_brake:
            self._pedal = max(0.0, min(1.0, (torque - coast_torque) / (m.engine_peak_nm + 30.0)))
            self._brake = 0.0
        else:
            self._pedal = 0.0
            self._brake = max(0.0, min(120.0, brake_n / m.brake_n_per_bar))
        return self._pedal, self._brake, self._sel

    # -- leg scripts
    def _run(self) -> LegGen:
        if self.initial_speed_mps > 0:
            self._brake = 0.0
            o = yield ("raw", 0.15, 0.0, "D")
        else:
            o = yield ("raw", 0.0, 25.0, "D")
        for leg in self.legs:
            if isinstance(leg, Route):
                yield from self._route(leg)
            elif isinstance(leg, AccFollow):
                yield from self._acc(leg)
            elif isinstance(leg, StopAndGo):
                yield from self._stop_and_go(leg)
            elif isinstance(leg, Coastdown):
                yield from self._coastdown(leg)
            elif isinstance(leg, BrakeTest):
                yield from self._brake_test(leg)
            elif isinstance(leg, Wait):
                yield from self._wait(leg)
            elif isinstance(leg, Reverse):
                yield from self._reverse(leg)
            else:
                raise TypeError(f"unknown leg {leg!r}")
        del o

    def _accel_limit(self, v: float) -> float:
        return self.style.accel_mps2 * max(0.45, 1.0 - v / 45.0)

    def _target(self, v_ref: float, v: float) -> float:
        a = self.style.gain_per_s * (v_ref - v)
        return max(-self.style.decel_mps2, min(self._accel_limit(v), a))

    def _hold(self, seconds: float, sel: str = "D", brake: float = 22.0) -> LegGen:
        t_end = self._obs.t + seconds
        while self._obs.t < t_end:
            yield ("raw", 0.0, brake, sel)

    def _stop(self, decel: float, sel: str = "D") -> LegGen:
        o = self._obs
        while abs(o.v) > 0.02:
            yield ("a", -decel if abs(o.v) > 1.0 else -0.8, sel)

    def _route(self, leg: Route) -> LegGen:
        o = self._obs
        limits = list(leg.limits)
        stops = [list(x) for x in leg.stops]
        bumps = sorted(leg.bumps_m)
        kicks = sorted(leg.kickdowns)
        factor = self.style.speed_factor
        while o.s < leg.end_m:
            s, v = o.s, o.v
            lim = limits[0][1]
            for s0, vl in limits:
                if s0 <= s:
                    lim = vl
            v_ref = lim * factor
            if kicks and s >= kicks[0][0]:
                _, kick_s = kicks.pop(0)
                clear = not stops or stops[0][0] - s > 250.0
                if clear and v >= 10.0:
                    yield from self._kickdown(kick_s, v_ref + leg.kickdown_over_mps)
                    continue
            a_des = self._target(v_ref, v)
            b = self.style.decel_mps2
            # anticipate lower limits, bumps and stops ahead
            for s0, vl in limits:
                d = s0 - s
                if 0 < d < 400 and vl * factor < v:
                    need = (v * v - (vl * factor) ** 2) / (2 * max(d - 10.0, 1.0))
                    if need > 0.7 * b:
                        a_des = min(a_des, -need)
            for sb in bumps:
                d = sb - s
                if -4.0 < d < 150:
                    vb = leg.bump_speed_mps
                    if d <= 5.0:
                        a_des = min(a_des, self._target(vb, v))
                    elif v > vb:
                        need = (v * v - vb * vb) / (2 * max(d - 5.0, 1.0))
                        if need > 0.6 * b:
                            a_des = min(a_des, -need)
            if stops:
                s_stop, dwell, dec = stops[0]
                d = s_stop - s
                if d < 1.5 and v < 1.5:
                    yield from self._stop(1.2)
                    yield from self._hold(dwell)
                    if leg.hill_start_assist or self.model.hill_start_assist:
                        yield from self._hill_start()
                    stops.pop(0)
                    continue
                if d < 300:
                    need = v * v / (2 * max(d - 1.0, 0.5))
                    if need > 0.75 * dec:
                        a_des = min(a_des, -need)
                    elif d < 15 and v < 2.0:
                        a_des = min(a_des, self._target(1.5, v))
            yield ("a", a_des, "D")

    def _kickdown(self, seconds: float, v_max_mps: float) -> LegGen:
        """Floor it (an overtake) for `seconds` or up to `v_max_mps`."""
        o = self._obs
        t_end = o.t + seconds
        while o.t < t_end and o.v < v_max_mps:
            yield ("raw", 1.0, 0.0, "D")

    def _pedal_for(self, a_des: float) -> float:
        """The pedal this driver expects to give `a_des` from rest on the current slope."""
        m = self.model
        f_need = m.mass_kg * (a_des + G * math.sin(self._obs.theta)) + m.resist_a_n
        g_first = m.launch_n_per_nm
        return max(0.0, min(1.0, (f_need / g_first + m.coast_a_nm) / (m.engine_peak_nm + 30.0)))

    def _hill_start(self) -> LegGen:
        """Pull away on a slope with the hill-start assist: the ESC holds the brake
        pressure for 1 s after the driver's foot leaves the brake and lets it off over the
        next second, while the pedal rises to what the slope needs."""
        o = self._obs
        if abs(o.theta) < math.radians(2.0):
            return
        t0 = o.t
        hold = 22.0
        target = self._pedal_for(1.5)
        while o.t < t0 + 2.0:
            u = (o.t - t0) / 0.5
            brake = hold * min(1.0, max(0.0, t0 + 2.0 - o.t))
            yield ("raw", target * min(1.0, u), brake, "D")

    def _stop_and_go(self, leg: StopAndGo) -> LegGen:
        o = self._obs
        t_end = o.t + leg.duration_s
        rng = self.rng
        v_lead = 0.0
        gap = leg.min_gap_m + 1.0 + leg.time_gap_s * max(o.v, 0.0)
        phase, t_phase, v_top = "stand", o.t + float(rng.uniform(*leg.stand_s)), 0.0
        while o.t < t_end:
            dt = o.dt
            # the lead car: stand, pull away, roll, stop
            if phase == "stand" and o.t >= t_phase:
                phase, v_top = "go", float(rng.uniform(*leg.v_max_mps))
                t_phase = o.t + float(rng.uniform(*leg.go_s))
            elif phase == "go" and o.t >= t_phase:
                phase = "stop"
            if phase == "go":
                v_lead = min(v_top, v_lead + 1.0 * dt)
            elif phase == "stop":
                v_lead = max(0.0, v_lead - 1.3 * dt)
                if v_lead == 0.0:
                    phase, t_phase = "stand", o.t + float(rng.uniform(*leg.stand_s))
            gap += (v_lead - o.v) * dt
            gap_ref = leg.min_gap_m + leg.time_gap_s * max(o.v, 0.0)
            if v_lead == 0.0 and o.v < 0.3 and gap < gap_ref + 1.5:
                if o.v > 0.02:
                    yield ("a", -0.8, "D")
                else:
                    yield ("raw", 0.0, 18.0, "D")  # standing in the queue on the brake
                continue
            a_des = 0.25 * (gap - gap_ref) + 0.6 * (v_lead - o.v)
            yield ("a", max(-2.5, min(1.2, a_des)), "D")

    def _acc(self, leg: AccFollow) -> LegGen:
        o = self._obs
        t_end = o.t + leg.duration_s
        v_lead = max(o.v, 1.0)
        gap = leg.time_gap_s * max(o.v, 5.0) + 5.0
        lead_noise = 0.0
        saved = self.style
        # ACC: smooth, no human noise, gentle limits
        self.style = Style(noise_mps2=0.0, smooth_s=0.8, accel_mps2=1.0, decel_mps2=1.2)
        while o.t < t_end:
            dt = o.dt
            lead_noise += -lead_noise / leg.lead_tau_s * dt + leg.lead_sigma_mps * math.sqrt(
                2 * dt / leg.lead_tau_s
            ) * float(self.rng.standard_normal())
            target = leg.lead_mean_mps + lead_noise
            v_lead += max(-0.6, min(0.6, 0.2 * (target - v_lead))) * dt
            gap += (v_lead - o.v) * dt
            gap_ref = 5.0 + leg.time_gap_s * o.v
            a_des = 0.08 * (gap - gap_ref) + 0.35 * (v_lead - o.v)
            a_des = min(a_des, 0.5 * (leg.set_speed_mps - o.v))
            a_des = max(-1.0, min(0.7, a_des))
            # engine braking only, unless the gap closes fast (then the ACC brakes)
            yield ("a", a_des, "D", a_des < -0.9)
        self.style = saved

    def _accelerate_to(self, v_target: float, hold_s: float) -> LegGen:
        o = self._obs
        while o.v < v_target - 0.3:
            yield ("a", self._target(v_target + 1.0, o.v), "D")
        t_end = o.t + hold_s
        while o.t < t_end:
            yield ("a", self._target(v_target, o.v), "D")

    def _coastdown(self, leg: Coastdown) -> LegGen:
        o = self._obs
        yield from self._accelerate_to(leg.v_high_mps, 4.0)
        while o.v > leg.v_low_mps:
            yield ("raw", 0.0, 0.0, "N")
        yield from self._stop(1.5, "N")
        yield from self._hold(2.0, "N")
        yield from self._hold(2.0, "D")
        if leg.turn_round:
            self.heading = -self.heading

    def _brake_test(self, leg: BrakeTest) -> LegGen:
        o = self._obs
        yield from self._accelerate_to(leg.v_high_mps, 3.0)
        sel = "N" if leg.neutral else "D"
        t_end = o.t + 1.5
        while o.t < t_end:
            yield ("raw", 0.0, 0.0, sel)
        while o.v > leg.v_low_mps:
            yield ("raw", 0.0, leg.pressure_bar, sel)
        yield from self._stop(1.5, sel)
        yield from self._hold(2.0, sel)
        yield from self._hold(2.0, "D")

    def _wait(self, leg: Wait) -> LegGen:
        yield from self._stop(1.5)
        self._mass_change += leg.mass_change_kg
        yield from self._hold(leg.duration_s)
        if self.model.hill_start_assist:
            yield from self._hill_start()

    def _reverse(self, leg: Reverse) -> LegGen:
        o = self._obs
        yield from self._stop(1.5)
        yield from self._hold(1.5, "R")
        s0 = o.s
        while s0 - o.s < leg.distance_m:
            yield ("a", max(-0.6, 0.5 * (-1.5 - o.v)) if o.v > -1.5 else 0.3 * (-1.5 - o.v), "R")
        while o.v < -0.02:
            yield ("a", 1.0, "R")
        yield from self._hold(1.5, "R")
        yield from self._hold(1.0, "D")
