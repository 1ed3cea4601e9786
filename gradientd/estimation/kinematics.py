"""The kinematic side of the fusion method: the accelerometer against the wheel speeds.

`KinematicPath.advance` takes, at every vehicle_speed row, the wheel speed v, the held
accelerometer reading f_x and the traction force per unit mass, and returns the
lag-matched kinematic measurement and its regressors:

    z = slope(integral f_x) - slope(v) = s + o + kappa P - tau J - eps Q

- both slopes come from one least-squares window over the same rows, with the weights
  of gradientd.estimation.filters.SlopeWindow (the front end's), so z carries the front end's lag
  and no acceleration transient reads as gradient; f_x is integrated with the trapezoid
  rule at the row times, exactly as the front end integrates its flat-road prediction;
- P: body pitch, a damped second-order response (squat and dive) to the lag-matched
  acceleration, in m/s^2 (the pitch filter commutes with the window);
- J = d slope(integral f_x)/dt: the accelerometer's delay tau behind the wheel speeds
  reads as -tau J (its anti-alias filter, the ESC's task timing);
- Q = slope(v F_traction / m0): the tyres' longitudinal slip grows with the traction
  force, so the wheels turn faster than the car moves by v F / C; differentiated, the
  wheel speed's acceleration holds eps d(v F)/dt, eps = m0 / C the slip compliance.

Validity: the wheel speeds are no good near zero (ABS sensors read 0 below 1-3 km/h, so
a stop or a start steps the speed), so z is valid only while every wheel-speed row in
the window is at or above min_speed_mps (moving) or all of them read exactly zero
(standing for rest_settle_s: dv/dt = 0, f_x = g sin(theta) + o, once the body's pitch
has stopped swinging from the stop). In between, the gradient is held by the
caller (it changes per metre travelled, and a start moves the car a metre or two).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable

from gradientd.estimation.filters import MIN_SPAN_S

__all__ = ["KinematicPath", "KinematicRow"]

_REST_CONFIRM_S = 0.25
_MAX_DELAY_S = 0.3


class LineSums:
    """Running sums of a least-squares line fit of three channels v, u, q against t over a
    sliding window: `add` and `drop` samples in O(1), `slopes` in O(1). The sums are of
    the samples less a reference sample (the window's oldest when last re-summed), so
    they stay well conditioned with epoch times and growing integrals; `stale` asks for a
    fresh sum from the samples once enough have come and gone that rounding could tell."""

    __slots__ = ("_moves", "n", "q", "ref", "t", "tq", "tt", "tu", "tv", "u", "v")

    def __init__(self) -> None:
        self.ref = (0.0, 0.0, 0.0, 0.0)
        self._zero()

    def _zero(self) -> None:
        self.n = 0
        self.t = self.tt = self.v = self.tv = self.u = self.tu = self.q = self.tq = 0.0
        self._moves = 0

    def add(self, t: float, v: float, u: float, q: float) -> None:
        if self.n == 0:  # the first sample of an empty window: the reference
            self._zero()
            self.ref = (t, v, u, q)
        t0, v0, u0, q0 = self.ref
        dt, dv, du, dq = t - t0, v - v0, u - u0, q - q0
        self.n += 1
        self.t += dt
        self.tt += dt * dt
        self.v += dv
        self.tv += dt * dv
        self.u += du
        self.tu += dt * du
        self.q += dq
        self.tq += dt * dq
        self._moves += 1

    def drop(self, t: float, v: float, u: float, q: float) -> None:
        t0, v0, u0, q0 = self.ref
        dt, dv, du, dq = t - t0, v - v0, u - u0, q - q0
        self.n -= 1
        self.t -= dt
        self.tt -= dt * dt
        self.v -= dv
        self.tv -= dt * dv
        self.u -= du
        self.tu -= dt * du
        self.q -= dq
        self.tq -= dt * dq
        self._moves += 1

    def stale(self) -> bool:
        return self._moves > 256

    def resum(self, rows: Iterable[tuple[float, float, float, float]]) -> None:
        """Sum afresh from the window's samples, the oldest the new reference."""
        self._zero()
        for row in rows:
            self.add(*row)
        self._moves = 0

    def slopes(self) -> tuple[float, float, float, float, float]:
        """(sum of squared time deviations, slope of v, of u, of q, mean time)."""
        n = self.n
        mt = self.t / n
        ss = self.tt - self.t * mt
        return (
            ss,
            (self.tv - mt * self.v) / ss,
            (self.tu - mt * self.u) / ss,
            (self.tq - mt * self.q) / ss,
            self.ref[0] + mt,
        )


def _short_slope(w: deque[tuple[float, float, float, float]], t: float, short_s: float) -> float:
    """slope(u) - slope(v) over the newest short_s of the window (NaN: too few rows),
    from the newest rows back (the short window holds a few of them)."""
    cut = t - short_s
    m = 0
    sd = sdd = su = sdu = sv = sdv = 0.0
    for r in reversed(w):
        if r[0] <= cut:
            break
        d = r[0] - t
        m += 1
        sd += d
        sdd += d * d
        su += r[2]
        sdu += d * r[2]
        sv += r[1]
        sdv += d * r[1]
    if m < 3:
        return math.nan
    mean = sd / m
    return ((sdu - mean * su) - (sdv - mean * sv)) / (sdd - mean * sd)


class KinematicRow:
    """The kinematic measurement of one row (reused; read it at once)."""

    __slots__ = (
        "accel_mps2",
        "accel_rate",
        "delay_reg",
        "lag_s",
        "moving",
        "pitch_rate",
        "pitch_reg",
        "slip_reg",
        "valid",
        "z",
        "z_short",
    )

    def __init__(self) -> None:
        self.valid = False  # z usable (window warm, speeds trustworthy)
        self.moving = False  # valid and moving (else valid at rest)
        self.z = 0.0  # slope(integral f_x) - slope(v), m/s^2
        self.z_short = 0.0  # the same over the newest short_window_s (less lag)
        self.accel_mps2 = 0.0  # slope(v): the lag-matched acceleration
        self.pitch_reg = 0.0  # P: pitch filter output, m/s^2 of acceleration
        self.delay_reg = 0.0  # J: d slope(integral f_x) / dt, m/s^3
        self.slip_reg = 0.0  # Q: slope(v F / m0), m^2/s^3
        self.accel_rate = 0.0  # d slope(v) / dt, m/s^3
        self.pitch_rate = 0.0  # dP/dt, m/s^3
        self.lag_s = 0.0  # the window's lag: newest row time minus the rows' mean time


class KinematicPath:
    """The accelerometer's window, pitch filter and validity (see the module docstring)."""

    __slots__ = (
        "_a",
        "_ak",
        "_delay",
        "_hist",
        "_max_n",
        "_min_v",
        "_pd",
        "_pitch",
        "_rest",
        "_rest_n",
        "_rest_pend",
        "_rest_sum",
        "_rest_tol",
        "_rest_z",
        "_row",
        "_seg",
        "_short",
        "_stale_v",
        "_sums",
        "_t_below",
        "_t_moving",
        "_t_prev",
        "_u",
        "_vh",
        "_w",
        "_warmup",
        "_win",
        "_wn",
        "_ya_prev",
        "_zeta",
    )

    def __init__(
        self,
        window_s: float,
        max_samples: int,
        warmup_s: float,
        speed_stale_s: float,
        min_speed_mps: float,
        rest_settle_s: float,
        rest_tolerance_mps2: float,
        pitch_freq_hz: float,
        pitch_damping: float,
    ) -> None:
        self._win = window_s
        self._max_n = max_samples
        self._warmup = warmup_s
        self._stale_v = speed_stale_s
        self._min_v = min_speed_mps
        self._rest = rest_settle_s
        self._rest_tol = rest_tolerance_mps2
        self._wn = 2.0 * math.pi * pitch_freq_hz
        self._zeta = pitch_damping
        self._w: deque[tuple[float, float, float, float]] = deque()  # (t, v, u, v F / m0)
        self._sums = LineSums()
        self._hist: deque[tuple[float, float, float]] = deque()
        self._rest_z: deque[tuple[float, float]] = deque()
        self._rest_pend: deque[tuple[float, float]] = deque()
        self._vh: deque[tuple[float, float, float]] = deque()
        self._delay = 0.0
        self._short = 0.0
        self._row = KinematicRow()
        self.reset()

    def reset(self) -> None:
        self._clear()
        self._t_prev = -math.inf
        self._t_below = -math.inf
        self._t_moving = -math.inf
        self._pitch = self._pd = 0.0
        self._a = 0.0
        self._rest_n = 0
        self._rest_sum = 0.0
        self._rest_z.clear()
        self._rest_pend.clear()

    def set_short_window(self, short_s: float) -> None:
        self._short = short_s

    @property
    def delay_s(self) -> float:
        """The delay applied to the wheel-speed side."""
        return self._delay

    def set_delay(self, delay_s: float) -> None:
        """The accelerometer's delay behind the wheel speeds (0 .. _MAX_DELAY_S)."""
        self._delay = (
            0.0 if delay_s < 0.0 else (_MAX_DELAY_S if delay_s > _MAX_DELAY_S else delay_s)
        )

    def _clear(self) -> None:
        self._w.clear()
        self._sums.resum(self._w)
        self._hist.clear()
        self._vh.clear()
        self._seg = math.inf
        self._u = 0.0
        self._ak = 0.0
        self._ya_prev = 0.0

    def advance(
        self,
        t: float,
        v: float,
        f_x: float,
        fresh: bool,
        traction_mps2: float,
        accel_hint: float,
        measured_traction: bool = False,
    ) -> KinematicRow:
        """One row: wheel speed v, accelerometer f_x (fresh: valid and not stale), the
        traction force per unit mass (measured_traction: from the accelerometer, in its
        time, else a model's in the wheels' time), and an acceleration for the pitch
        filter when the window has none (the front end's)."""
        out = self._row
        dt = t - self._t_prev
        self._t_prev = t
        # the speed's trust: how long since it was below min_speed (or not zero)
        if v < self._min_v:
            self._t_below = t
        if v != 0.0 or self._t_moving == -math.inf:
            self._t_moving = t
        if not fresh or not dt <= self._stale_v:
            if self._w:
                self._clear()
            if not fresh:
                self._pitch_step(accel_hint, dt)
                out.valid = out.moving = False
                return out
        if self._seg == math.inf:
            self._seg = t
        else:
            self._u += 0.5 * (self._ya_prev + f_x) * dt
        self._ya_prev = f_x
        # the wheel-speed side delayed by the accelerometer's delay behind it, so both
        # sides of z describe the same instant (interpolated between rows)
        vq = v * traction_mps2
        vh = self._vh
        vh.append((t, v, vq))
        while len(vh) > 2 and vh[1][0] <= t - _MAX_DELAY_S:
            vh.popleft()
        delay = self._delay
        if delay > 0.0:
            td = t - delay
            k = len(vh) - 1
            while k > 0 and vh[k - 1][0] > td:
                k -= 1
            if k > 0:
                t0, v0, q0 = vh[k - 1]
                t1, v1, q1 = vh[k]
                w = (td - t0) / (t1 - t0) if t1 > t0 else 1.0
                w = 1.0 if w > 1.0 else (0.0 if w < 0.0 else w)
                v = v0 + w * (v1 - v0)
                vq = q0 + w * (q1 - q0)
            else:
                v, vq = vh[0][1], vh[0][2]
        if measured_traction:
            # the tyres' force from the accelerometer is in its own time already
            vq = v * traction_mps2
        w_ = self._w
        win = self._sums
        if len(w_) >= self._max_n:  # as many samples as the window holds: the oldest goes
            win.drop(*w_.popleft())
        row = (t, v, self._u, vq)
        w_.append(row)
        win.add(*row)
        cut = t - self._win
        while len(w_) > 1 and w_[0][0] <= cut:
            win.drop(*w_.popleft())
        n = len(w_)
        if n < 2 or not t - w_[0][0] >= MIN_SPAN_S:
            self._pitch_step(accel_hint, dt)
            out.valid = out.moving = False
            return out
        # least-squares slopes, the weights of gradientd.estimation.filters.SlopeWindow,
        # from running sums (O(1) a row; re-summed from the samples now and then)
        if win.stale():
            win.resum(w_)
        _, am, ak, sq, mean_t = win.slopes()
        # the same slopes over the newest short_window_s only: less lag, more noise
        zs = 0.0
        short = self._short
        if short > 0.0:
            zs = _short_slope(w_, t, short)
        self._pitch_step(am, dt)
        hist = self._hist
        hist.append((t, ak, am))
        while len(hist) > 2 and t - hist[1][0] >= 0.1:
            hist.popleft()
        t0, a0, m0 = hist[0]
        if t - t0 > 0.02:
            out.delay_reg = (ak - a0) / (t - t0)
            out.accel_rate = (am - m0) / (t - t0)
        else:
            out.delay_reg = out.accel_rate = 0.0
        out.pitch_rate = self._pd
        out.lag_s = t - mean_t
        out.z = ak - am
        out.z_short = zs if short > 0.0 and zs == zs else out.z
        out.accel_mps2 = am
        out.pitch_reg = self._pitch
        out.slip_reg = sq
        warm = t - self._seg >= self._warmup
        window = self._win
        moving = warm and t - self._t_below >= window
        resting = warm and v == 0.0 and t - self._t_moving >= self._rest
        if resting:
            resting = self._at_rest(t, out)
        elif self._rest_n or self._rest_z or self._rest_pend:
            self._rest_n = 0
            self._rest_sum = 0.0
            self._rest_z.clear()
            self._rest_pend.clear()
        out.moving = moving
        out.valid = moving or resting
        return out

    def _at_rest(self, t: float, out: KinematicRow) -> bool:
        """Standing still: the reading must be steady (its spread over one window within
        rest_tolerance_mps2) and stay at its mean, which is then the measurement. A reading
        that leaves it means the car moves below the wheel sensors' threshold (creeping,
        starting, rolling back) or the load changed: not at rest until the wheels have
        turned or it stood still for rest_settle_s again. A row joins the mean only once
        _REST_CONFIRM_S later rows agreed with it, so the first tenths of a second of a
        start (within the tolerance, before it shows) are not in the held value."""
        z = out.z
        hist = self._rest_z
        hist.append((t, z))
        while t - hist[0][0] > self._win:
            hist.popleft()
        tol = self._rest_tol
        pend = self._rest_pend
        n = self._rest_n
        if n:
            ref = self._rest_sum / n
        elif pend:
            ref = sum(x for _, x in pend) / len(pend)
        else:
            if t - hist[0][0] < 0.8 * self._win:
                return False
            if max(x for _, x in hist) - min(x for _, x in hist) > tol:
                return False
            ref = z
        if abs(z - ref) > tol:
            self._rest_n = 0
            self._rest_sum = 0.0
            pend.clear()
            hist.clear()
            self._t_moving = t
            return False
        pend.append((t, z))
        cut = t - _REST_CONFIRM_S
        while pend and pend[0][0] <= cut:
            self._rest_sum += pend.popleft()[1]
            self._rest_n += 1
        if not self._rest_n:
            return False
        out.z = self._rest_sum / self._rest_n
        return True

    def _pitch_step(self, accel: float, dt: float) -> None:
        """p'' = wn^2 (a - p) - 2 zeta wn p' (semi-implicit Euler at the row interval)."""
        if not 0.0 < dt <= 0.2:
            return
        wn = self._wn
        self._pd += (wn * wn * (accel - self._pitch) - 2.0 * self._zeta * wn * self._pd) * dt
        self._pitch += self._pd * dt
