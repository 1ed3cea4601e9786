"""The fusion method's own checks on the accelerometer: frozen, out of range, its fast
part against dv/dt's, and disagreeing with the force balance
(gradientd.estimation.fusion calls them once per row).

- frozen: a live accelerometer changes from sample to sample (road and engine vibration,
  quantisation noise); the same value for `frozen_s` while the car moves is a substitute
  value or a hung sensor, not a reading;
- disagreement: the kinematic and the force-balance gradient further apart than their
  one-sigmas allow (5 sigma, at least `max_disagreement_mps2`) for `disagreement_min_s`:
  one of the two is wrong (the accelerometer reads nonsense its sender does not flag, or
  the torque, the brake or the mass the force balance takes). Latched until they have
  agreed again for `disagreement_hold_s`; meanwhile the output is invalid, unless the
  disagreement has stayed the same for `disagreement_isolate_s` while the driving force
  varied: the accelerometer's offset, isolated, and the force balance carries on;
- gain (issue #25): the grade changes slowly with distance, so the fast part of what the
  accelerometer reads is the fast part of dv/dt (plus the body's pitch under it, a few
  per cent). Both lag-matched through the kinematic window, each high-passed
  (`gain_highpass_s`), the first regressed on the second with exponential forgetting
  (`gain_time_constant_s`), once dv/dt's fast part has `gain_min_excitation_mps2` RMS:
  a gain outside [`gain_min`, `gain_max`] or a correlation below `gain_min_correlation`
  is an accelerometer that does not measure this car's acceleration (a sign flip reads
  -1, a scale error its factor, a zero or frozen sensor 0, garbage or a delay a low
  correlation). Its range: |f_x| above `max_abs_fx_mps2` (no road car does 1.3 g) is
  no reading either. Either holds the accelerometer for `gain_hold_s`, and a failed
  gain check until it has passed again for `gain_hold_s` of evaluations (sticky: an
  accelerometer must be seen right again, not merely unseen). Rows the caller leaves out
  (a shift, reversing, a speed in doubt: `gap`) are skipped over for up to _MAX_PAUSE_S,
  not a restart: a launch shifts every second or two, where dv/dt is largest.
"""

from __future__ import annotations

import math

__all__ = ["AccelGainCheck", "DisagreementCheck", "FrozenCheck"]

_MAX_GAP_S = 0.2  # rows further apart: the high-pass starts afresh
# rows left out (a shift, a speed in doubt) for at most this long are skipped over: the
# high-pass goes on as if they were not there (a launch shifts every second or two, and
# a restart would never let the check settle where dv/dt is largest)
_MAX_PAUSE_S = 3.0
_MAX_GRADE_STEP_MPS2 = 0.3
# a lasting disagreement isolated to the accelerometer's offset (DisagreementCheck.isolated):
# its statistics' time constant, how steady it must be, and how much the driving force
# must have varied meanwhile (a torque fault's error would have varied with it)
_ISOLATE_TAU_S = 10.0
_ISOLATE_REL = 0.25
_ISOLATE_EXCITATION_MPS2 = 0.3
# after a disagreement the two are on probation this long: apart again, at once latched
_PROBATION_S = 30.0
_RELEASE_REL = 0.5  # a latched disagreement ends where they agree within this x threshold


class FrozenCheck:
    """The same accelerometer value for frozen_s while moving: not a live reading."""

    __slots__ = ("_prev", "_stuck", "_t_changed", "frozen_s", "min_speed_mps")

    def __init__(self, frozen_s: float, min_speed_mps: float) -> None:
        self.frozen_s = frozen_s
        self.min_speed_mps = min_speed_mps
        self.reset()

    def reset(self) -> None:
        self._prev = math.nan
        self._t_changed = -math.inf
        self._stuck = False  # found frozen while moving: not believed until it changes

    @property
    def stuck(self) -> bool:
        """Found frozen while moving, and not changed since."""
        return self._stuck

    def fresh(self, t: float, f_x: float, fresh: bool, v: float) -> bool:
        """`fresh` (valid and not stale), less a reading frozen while the car moves, and
        the same reading after that until it changes (a stop does not make it live: at
        rest a sound reading may hold still)."""
        if not fresh or f_x != self._prev:
            self._prev = f_x if fresh else math.nan
            self._t_changed = t
            self._stuck = False
        elif self._stuck:
            return False
        elif v < self.min_speed_mps:
            self._t_changed = t
        elif t - self._t_changed >= self.frozen_s:
            self._stuck = True
            return False
        return fresh


class DisagreementCheck:
    """The kinematic gradient s_k against the force balance's s_f (m/s^2), by their spread:
    latched once they disagree, until they agree again; and the one case where a lasting
    disagreement says which side is wrong (`isolated`)."""

    __slots__ = (
        "_d_mean",
        "_d_var",
        "_phi_mean",
        "_phi_var",
        "_t_agree",
        "_t_apart",
        "_t_row",
        "count",
        "hold_s",
        "isolate_s",
        "latched_since",
        "max_mps2",
        "min_s",
        "t_disagree",
    )

    def __init__(self, max_mps2: float, min_s: float, hold_s: float, isolate_s: float) -> None:
        self.max_mps2 = max_mps2
        self.min_s = min_s
        self.hold_s = hold_s
        self.isolate_s = isolate_s
        self.reset()

    def reset(self) -> None:
        self.count = 0  # disagreements seen (each one counted once)
        self.t_disagree = -math.inf  # the latest row the two disagreed on
        self.latched_since = math.inf  # since when they disagree (inf: not latched)
        self._t_apart = math.inf  # since when they are apart (inf: they agree)
        self._t_agree = math.inf  # since when they agree again while latched
        self._t_row = -math.inf
        self._d_mean = self._d_var = self._phi_mean = self._phi_var = 0.0

    def step(self, t: float, s_k: float, s_f: float, spread: float, phi: float) -> None:
        """One row where both sides are valid; spread: the variance of s_k - s_f; phi: the
        force balance's driving force per unit mass (m/s^2)."""
        thr = max(self.max_mps2, 5.0 * math.sqrt(spread))
        d = s_k - s_f
        if abs(d) > thr:
            self._t_agree = math.inf
            if self._t_apart == math.inf:
                self._t_apart = t
            # within _PROBATION_S of a disagreement they are not given min_s again
            if t - self._t_apart >= self.min_s or t - self.t_disagree < _PROBATION_S:
                if self.latched_since == math.inf:
                    self.count += 1
                    self.latched_since = t
                    self._d_mean, self._d_var = d, 0.0
                    self._phi_mean, self._phi_var = phi, 0.0
                self.t_disagree = t
        else:
            self._t_apart = math.inf
            if self.latched_since != math.inf:
                # latched until they have agreed for hold_s on end, within half the
                # threshold (hysteresis: a fault that hovers just under the threshold
                # is not let back in), on rows where they can be compared (a timer
                # alone never clears it)
                if abs(d) > _RELEASE_REL * thr:
                    self._t_agree = math.inf
                elif self._t_agree == math.inf:
                    self._t_agree = t
                elif t - self._t_agree >= self.hold_s:
                    self.latched_since = self._t_agree = math.inf
        if self.latched_since != math.inf:
            # exponentially weighted mean and variance of the disagreement and of the
            # driving force over _ISOLATE_TAU_S of compared rows
            dt = t - self._t_row
            a = 1.0 - math.exp(-min(max(dt, 0.0), _MAX_GAP_S) / _ISOLATE_TAU_S)
            e = d - self._d_mean
            self._d_mean += a * e
            self._d_var = (1.0 - a) * (self._d_var + a * e * e)
            e = phi - self._phi_mean
            self._phi_mean += a * e
            self._phi_var = (1.0 - a) * (self._phi_var + a * e * e)
        self._t_row = t

    @property
    def apart(self) -> bool:
        """They disagreed on the latest compared row (latched or not yet)."""
        return self._t_apart != math.inf

    def holding(self) -> bool:
        """The accelerometer is not used now: latched (a latch ends only after hold_s of
        agreement since the latest disagreement, so no timer is needed beside it)."""
        return self.latched_since != math.inf

    def isolated(self, t: float) -> bool:
        """A disagreement the accelerometer's offset explains: latched for isolate_s, the
        same (within _ISOLATE_REL of its mean) while the driving force varied by at least
        _ISOLATE_EXCITATION_MPS2. A torque that is scaled, sign-flipped, frozen or zero,
        a brake force missing, a wrong mass: each one's error moves with the force or
        the acceleration; an accelerometer's offset (its mounting moved, a bias) does
        not. Two witnesses that disagree otherwise say nothing about which one lies."""
        if t - self.latched_since < self.isolate_s:
            return False
        sd = math.sqrt(self._d_var)
        return sd <= _ISOLATE_REL * abs(self._d_mean) and (
            self._phi_var >= _ISOLATE_EXCITATION_MPS2**2
        )


class AccelGainCheck:
    """The accelerometer's fast part against dv/dt's, and its range (see the module)."""

    __slots__ = (
        "_dt",
        "_hp_s",
        "_min_var",
        "_paused",
        "_start",
        "_sxx",
        "_sxy",
        "_syy",
        "_t",
        "_t_pass",
        "_tau_s",
        "_x",
        "_x_raw",
        "_y",
        "_y_raw",
        "corr",
        "count",
        "gain",
        "gain_max",
        "gain_min",
        "hold_s",
        "max_abs_fx",
        "min_corr",
        "t_episode",
        "t_fail",
    )

    def __init__(
        self,
        highpass_s: float,
        time_constant_s: float,
        min_excitation_mps2: float,
        gain_min: float,
        gain_max: float,
        min_corr: float,
        max_abs_fx_mps2: float,
        hold_s: float,
    ) -> None:
        self._hp_s = highpass_s
        self._tau_s = time_constant_s
        self._min_var = min_excitation_mps2 * min_excitation_mps2
        self.gain_min, self.gain_max, self.min_corr = gain_min, gain_max, min_corr
        self.max_abs_fx = max_abs_fx_mps2
        self.hold_s = hold_s
        self.reset()

    def reset(self) -> None:
        self.count = 0  # failures seen (each episode counted once)
        self.t_fail = -math.inf  # the latest failed row
        self.t_episode = -math.inf  # the first failed row of the latest episode
        self._t_pass = math.inf  # passing evaluations since (inf: none since the failure)
        self.gain = self.corr = math.nan  # the latest evaluation
        self._t = -math.inf
        self._paused = False
        self._start = math.inf
        self._x = self._y = 0.0
        self._x_raw = self._y_raw = 0.0  # the latest inputs
        self._dt = 0.0  # the latest step's interval
        self._sxx = self._sxy = self._syy = 0.0

    def _fail(self, t: float) -> None:
        if not self.holding(t):
            self.count += 1
            self.t_episode = t
        self.t_fail = t
        self._t_pass = math.inf

    def reading(self, t: float, f_x: float) -> None:
        """A fresh accelerometer reading: out of any road car's range fails at once."""
        if abs(f_x) > self.max_abs_fx:
            self._fail(t)

    def gap(self) -> None:
        """A row the check does not see (a shift, reversing, a speed in doubt): the next
        step goes on from the latest one if within _MAX_PAUSE_S, else starts afresh."""
        self._paused = True

    def step(self, t: float, dvdt: float, accel: float) -> None:
        """One moving row of the kinematic window: its lag-matched dv/dt and accelerometer."""
        dt = t - self._t
        self._t = t
        if self._paused:
            self._paused = False
            if 0.0 < dt <= _MAX_PAUSE_S:
                # the rows left out are skipped over: what changed meanwhile stays in the
                # fast parts (a shift's step in dv/dt, and in a sound accelerometer the
                # same), less a change of the grade (accelerometer - dv/dt) up to
                # _MAX_GRADE_STEP_MPS2, which goes into the slow part
                dz = (accel - self._y_raw) - (dvdt - self._x_raw)
                c = _MAX_GRADE_STEP_MPS2
                self._y += c if dz > c else (-c if dz < -c else dz)
                dt = self._dt
        if not 0.0 < dt <= _MAX_GAP_S:
            self._x, self._y, self._start = dvdt, accel, t
            self._sxx = self._sxy = self._syy = 0.0
            return
        self._dt = dt
        self._x_raw, self._y_raw = dvdt, accel
        w = dt / self._hp_s
        w = 1.0 if w > 1.0 else w
        self._x += w * (dvdt - self._x)
        self._y += w * (accel - self._y)
        xh = dvdt - self._x
        yh = accel - self._y
        k = dt / self._tau_s
        k = 1.0 if k > 1.0 else k
        self._sxx += k * (xh * xh - self._sxx)
        self._sxy += k * (xh * yh - self._sxy)
        self._syy += k * (yh * yh - self._syy)
        sxx = self._sxx
        if sxx < self._min_var or t - self._start < 2.0 * self._hp_s:
            return  # not excited (a steady speed tells nothing of the gain)
        syy = self._syy
        self.gain = self._sxy / sxx
        self.corr = self._sxy / math.sqrt(sxx * syy) if syy > 0.0 else 0.0
        if not (self.gain_min <= self.gain <= self.gain_max) or self.corr < self.min_corr:
            self._fail(t)
        elif self._t_pass == math.inf:
            self._t_pass = t

    def holding(self, t: float) -> bool:
        """The accelerometer is not to be used at t: within hold_s of a failure, or a
        failed gain not yet passing again for hold_s of evaluations."""
        if t - self.t_fail < self.hold_s:
            return True
        return self.count > 0 and not t - self._t_pass >= self.hold_s
