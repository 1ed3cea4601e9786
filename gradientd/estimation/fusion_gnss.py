"""GNSS altitude in the fusion filter: what makes the accelerometer's offset observable.

The accelerometer and the force balance together see the offset o and the resistance
bias beta only as o - beta (a constant force per unit mass and a constant sensor offset
read the same); GNSS altitude is the absolute reference that tells them apart. The car
climbs by the gradient: dh = sin(theta) ds = s / g ds, so the filter carries the
altitude h (integrated from its gradient s over the distance driven, `Kalman.integrate`)
and compares it with the receiver's, h_gnss = h + b + w: b the receiver's slowly
wandering error (ionosphere, multipath, geometry: a first-order Gauss-Markov process,
`altitude_std_m` over `altitude_tau_s`), w its white noise. A wrong offset makes the
integrated altitude drift away from the receiver's by o / g per metre, while b stays
within a few metres: over a distance D the offset is known to about g sigma(b) / D
(4 m over 4 km: 0.01 m/s^2, a few minutes of country roads; a motorway teaches it
faster). A lost fix (fix code 0, a NaN, or no altitude for `gap_s`) ends with a fresh
receiver error: b is re-opened.

`GnssAltitude` keeps the receiver's latest unused altitude and its fix state; the filter
calls `predict` and `update` in its update step.
"""

from __future__ import annotations

import math

from gradientd.estimation.kalman import Kalman
from gradientd.model.params import GRAVITY_MPS2

__all__ = ["GnssAltitude"]

_G = GRAVITY_MPS2
_FIRST_STD_M = 100.0  # the altitude's prior before the first fix (any value is taken)


class GnssAltitude:
    """The altitude states h (index i_h) and b (i_b) of a Kalman filter, and the receiver."""

    __slots__ = (
        "_alt",
        "_alt_t",
        "_gap_s",
        "_i_b",
        "_i_h",
        "_noise_var",
        "_outage",
        "_pending",
        "_sigma2",
        "_started",
        "_tau",
        "updates",
    )

    def __init__(
        self, i_h: int, i_b: int, std_m: float, tau_s: float, noise_m: float, gap_s: float
    ) -> None:
        self._i_h, self._i_b = i_h, i_b
        self._sigma2 = std_m * std_m
        self._tau = tau_s
        self._noise_var = noise_m * noise_m
        self._gap_s = gap_s
        self.reset()

    def reset(self) -> None:
        self._alt = math.nan
        self._alt_t = -math.inf
        self._pending = False
        self._outage = True
        self._started = False
        self.updates = 0

    def prior(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """(mean, variance) of h and b before any fix."""
        return (0.0, _FIRST_STD_M**2), (0.0, self._sigma2)

    @property
    def t_s(self) -> float:
        """The time of the latest altitude taken (-inf: none yet)."""
        return self._alt_t

    def observe(self, t: float, alt_m: float, alt_t_s: float, fix: float) -> None:
        """One row's held altitude (its sample time) and fix code (NaN: not mapped or
        invalid; 0: no fix)."""
        if alt_t_s > self._alt_t:
            self._alt_t = alt_t_s
            ok = math.isfinite(alt_m) and fix != 0.0  # (NaN: no fix code mapped)
            if ok:
                self._alt = alt_m
                self._pending = True
            else:
                self._outage = True
        elif t - self._alt_t > self._gap_s:
            self._outage = True

    def predict(self, kf: Kalman, i_s: int, ds_m: float, dt_s: float) -> None:
        """The altitude climbs by s / g over ds_m; the receiver's error decays over dt_s."""
        if ds_m:
            kf.integrate(self._i_h, i_s, ds_m / _G)
        if dt_s > 0.0:
            a = math.exp(-dt_s / self._tau)
            kf.decay(self._i_b, a, self._sigma2 * (1.0 - a * a))

    def update(self, kf: Kalman, gate: float) -> None:
        """The receiver's latest altitude, if a new one came since the last update."""
        if not self._pending:
            return
        self._pending = False
        i_h, i_b = self._i_h, self._i_b
        if not self._started:
            # the first fix sets the altitude (the filter's h is relative to nothing)
            kf.set_state(i_h, self._alt, self._sigma2 + self._noise_var)
            kf.set_state(i_b, 0.0, self._sigma2)
            p = kf.p
            p[i_h][i_b] = p[i_b][i_h] = self._sigma2
            self._started = True
            self._outage = False
            return
        if self._outage:
            # reacquired: the receiver's slow error starts afresh
            kf.set_state(i_b, 0.0, self._sigma2)
            self._outage = False
        x = kf.x
        h = ((i_h, 1.0), (i_b, 1.0))
        if kf.update(h, self._alt - x[i_h] - x[i_b], self._noise_var, gate):
            self.updates += 1
