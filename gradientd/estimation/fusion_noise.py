"""Noise that follows the road: the kinematic measurement's noise from what the signals show.

On a smooth road the accelerometer's error after the lag-matched window is a few
hundredths of a m/s^2 (`accel_noise_mps2` + `accel_noise_per_mps` v). On a broken surface,
over patches and speed bumps the body pitches against the road at its own frequency
(1-2 Hz: g p passes the window) and the sensor shakes: the kinematic gradient swings by
tenths of a degree to degrees while the force balance, which does not see the body's
attitude, does not. So the spread of the difference of the two gradients, s_k - s_f,
around its running mean over `time_constant_s` (what changes within seconds: not an
offset or a bias, which the filter learns) against what the noise model allows for the
two (r_k + var_f), says how much noise the kinematic side has beyond its model: that
excess is added to its variance, in the fusion's weights (the force balance takes over),
in the filter's updates (it learns less from a shaking sensor) and in the one-sigma the
estimate reports (it does not claim what it does not have). Where the force balance is
not valid there is no difference to watch: the excess found decays over the same time.
"""

from __future__ import annotations

import math

__all__ = ["RoadNoise"]


class RoadNoise:
    """Running spread of s_k - s_f and the kinematic side's variance beyond its model."""

    __slots__ = ("_mean", "_p", "_t", "_t_out", "_tau", "_var", "_x", "excess")

    def __init__(self, time_constant_s: float) -> None:
        self._tau = time_constant_s
        self.reset()

    def reset(self) -> None:
        self._t = -math.inf
        self._mean = 0.0
        self._var = 0.0
        self.excess = 0.0  # m^2/s^4 to add to the kinematic measurement's variance
        self._x = 0.0  # the output smoother's state (m/s^2) and its variance
        self._p = 0.0
        self._t_out = -math.inf

    def step(self, t: float, diff: float, model_var: float) -> None:
        """One row with both gradients: diff = s_k - s_f, model_var = r_k + var_f."""
        tau = self._tau
        if tau <= 0.0:
            return
        dt = t - self._t
        self._t = t
        if not dt < 2.0 * tau:  # a long gap: start the statistics afresh
            self._mean = diff
            self._var = 0.0
            return
        a = dt / tau if dt > 0.0 else 0.0
        a = a if a < 1.0 else 1.0
        dev = diff - self._mean
        self._mean += a * dev
        self._var += a * (dev * dev - self._var)
        ex = self._var - model_var
        self.excess = ex if ex > 0.0 else 0.0

    def idle(self, t: float) -> None:
        """A row without the force balance: the excess found decays."""
        tau = self._tau
        if tau <= 0.0 or self.excess == 0.0:
            return
        dt = t - self._t
        self._t = t
        if dt > 0.0:
            self.excess *= math.exp(-dt / tau)
            self._var *= math.exp(-dt / tau)

    def smooth(
        self, t: float, s: float, ds_m: float, share: float, walk2: float, window_s: float
    ) -> float:
        """The output smoothed: a random walk in distance (walk2 per metre) observed
        through the excess noise the output still carries (share: the kinematic side's
        weight in it), one independent measurement per window (window_s: consecutive rows
        share their samples; the noise's weight is 0.3 of that: smoothing lags, and more
        of it made the rough-road drive worse). No excess: s itself."""
        dt = t - self._t_out
        self._t_out = t
        r = 0.3 * share * share * self.excess * window_s / dt if dt > 0.0 else 0.0
        if r <= 0.0 or not 0.0 < dt <= 0.2:
            self._x = s
            self._p = 0.0
            return s
        p = self._p + walk2 * ds_m
        k = p / (p + r)
        self._x += k * (s - self._x)
        self._p = p * (1.0 - k)
        return self._x
