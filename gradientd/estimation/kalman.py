"""A small dense Kalman filter in plain Python for the fusion method's parameter states.

Six states or so, scalar measurements with sparse rows H, random-walk process noise: at
this size plain lists beat numpy (whose per-call overhead is ~1 us per operation) and
keep the estimator free of array allocation in the hot path. The covariance update is
the Joseph-free form P - K (P H)^T, symmetrised on the fly (it is symmetric in exact
arithmetic); a non-finite or negative diagonal resets the filter to its prior.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["Kalman"]


class Kalman:
    """x (n states) with covariance P; `update` takes one scalar measurement."""

    __slots__ = ("n", "p", "x")

    def __init__(self, x0: Sequence[float], var0: Sequence[float]) -> None:
        self.n = len(x0)
        self.x = [float(v) for v in x0]
        self.p = [[0.0] * self.n for _ in range(self.n)]
        for i, v in enumerate(var0):
            self.p[i][i] = float(v)

    def set_state(self, i: int, value: float, var: float) -> None:
        """Set state i to value with variance var, uncorrelated with the others."""
        p = self.p
        self.x[i] = value
        for j in range(self.n):
            p[i][j] = 0.0
            p[j][i] = 0.0
        p[i][i] = var

    def reopen(self, i: int, var: float) -> None:
        """Raise state i's variance to at least var (its value kept, correlations dropped)."""
        if self.p[i][i] < var:
            self.set_state(i, self.x[i], var)

    def add_noise(self, i: int, q: float) -> None:
        """Random-walk process noise q on state i (a prediction step with F = I)."""
        self.p[i][i] += q

    def integrate(self, i: int, j: int, c: float) -> None:
        """x_i += c x_j (a prediction with F = I + c e_i e_j^T: P <- F P F^T), e.g. an
        altitude that climbs by the gradient times the distance."""
        p = self.p
        n = self.n
        self.x[i] += c * self.x[j]
        row_j = p[j][:]
        pjj = row_j[j]
        pij = p[i][j]
        for k in range(n):
            p[i][k] += c * row_j[k]
        for k in range(n):
            p[k][i] = p[i][k] if k != i else p[i][i]
        # the column's own term: P_ii gets c P_ji twice and c^2 P_jj
        p[i][i] += c * pij + c * c * pjj

    def decay(self, i: int, a: float, q: float) -> None:
        """x_i *= a and process noise q on it (a first-order Gauss-Markov state over one
        step: a = exp(-dt / tau), q = sigma^2 (1 - a^2))."""
        p = self.p
        self.x[i] *= a
        for k in range(self.n):
            p[i][k] *= a
            p[k][i] = p[i][k]
        p[i][i] *= a
        p[i][i] += q

    def variance(self, h: Sequence[tuple[int, float]]) -> float:
        """H P H^T for a sparse row h = ((index, coefficient), ...)."""
        p = self.p
        acc = 0.0
        for i, hi in h:
            row = p[i]
            for j, hj in h:
                acc += hi * row[j] * hj
        return acc

    def update(
        self,
        h: Sequence[tuple[int, float]],
        innovation: float,
        r: float,
        gate: float,
        limit: tuple[int, float] | None = None,
        hold: int = -1,
    ) -> bool:
        """Measurement z with z - H x = innovation and noise variance r.

        Rejected (False, nothing changes) when innovation^2 > gate^2 (H P H^T + r): an
        outlier beyond `gate` sigma teaches nothing. limit = (i, d): state i moves by at
        most d; a larger step is taken as a less certain measurement (r inflated until
        the step is d: a model error the noise model did not foresee, not information).
        hold = i: state i is a "consider" state (Schmidt): its value and variance stay,
        its uncertainty still enters the gain and the cross-covariances are updated, so
        the others learn what the measurement tells them without it (a limit on a held
        state does not apply: it does not move).
        """
        p = self.p
        n = self.n
        ph = [0.0] * n
        for i in range(n):
            row = p[i]
            acc = 0.0
            for j, hj in h:
                acc += row[j] * hj
            ph[i] = acc
        s = r
        for j, hj in h:
            s += hj * ph[j]
        if not (s > 0.0 and innovation * innovation <= gate * gate * s):
            return False
        if limit is not None and limit[0] != hold:
            i, d = limit
            step = abs(ph[i] * innovation)
            if step > d * s:
                s = step / d
        x = self.x
        inv = 1.0 / s
        for i in range(n):
            k = ph[i] * inv
            if i != hold:
                x[i] += k * innovation
            row = p[i]
            for j in range(i, n):
                if j == hold and i == hold:
                    continue
                val = row[j] - k * ph[j]
                row[j] = val
                p[j][i] = val
        return True

    def healthy(self) -> bool:
        """Every state finite and every variance finite and positive."""
        for i in range(self.n):
            d = self.p[i][i]
            if not (math.isfinite(self.x[i]) and math.isfinite(d) and d > 0.0):
                return False
        return True
