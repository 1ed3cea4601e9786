"""The torque converter as the car shows it: its capacity learned, its unseen states gated.

A converter's pump absorbs T_p = c(SR) w_e^2 (the capacity factor, 1 / K^2 of the K-factor
K = w_e / sqrt(T_p)), a function of the speed ratio SR = w_turbine / w_engine alone, and
hands the turbine mu(SR) T_p. The config's chart gives mu(SR) (a datasheet's, or a
generic one); the capacity it does not give, and it is what engine and turbine speed
tell: where the engine runs steadily (no flare, the lock-up open, not shifting), the
ECU torque is the pump's, so c = T_e / w_e^2 is learned per bin of SR from ordinary
driving (`ConverterMap`).

That curve is what says whether the converter is in a state the model knows:

- a bin of SR (below the coupling point, where mu > 1 matters) never seen steadily:
  the chart there is unverified (a kickdown takes a converter to speed ratios ordinary
  driving at speed never reaches), no VALID estimate from it;
- the torque not what the learned capacity says at this SR and engine speed (beyond
  `tolerance` of it): the engine flaring (its inertia takes torque the ECU figure
  shows), the lock-up clutch slipping and carrying a share, a chart that does not fit:
  no VALID estimate either.

mu itself is not observable from the speeds (the turbine's torque goes to the wheels,
whose force the gradient also moves): every method keeps the chart's mu (the fusion
method widens the force balance's noise by converter_force_error while it multiplies),
and this gate keeps the estimates out of the states the chart was never checked in.
The learned capacities live for the process (not yet in the kept state).
`converter_map_batch` is the numpy twin (same rows, same decisions).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["BIN_WIDTH", "ConverterMap", "converter_map_batch"]

BIN_WIDTH = 0.05  # speed ratio per bin
_N_BINS = 20
_RPM = 2.0 * math.pi / 60.0
# a steady state: the engine speed moving by less than this (rpm/s) between rows, at
# least this speed and torque, the converter slipping (the lock-up open)
STEADY_RPM_PER_S = 300.0
MIN_ENGINE_RPM = 900.0
MIN_TORQUE_NM = 30.0
MAX_LEARN_SR = 0.97
SEEN_ROWS = 50  # rows (about a second at 50 Hz) of a bin seen steadily
TOLERANCE = 0.15  # share of the torque the learned capacity may miss it by ...
TOLERANCE_NM = 20.0  # ... plus this


def _bin(sr: float) -> int:
    b = int(sr / BIN_WIDTH)
    return 0 if b < 0 else (_N_BINS - 1 if b >= _N_BINS else b)


class ConverterMap:
    """Capacity c(SR) = T_e / w_e^2 learned per bin of SR, and the state check."""

    __slots__ = ("_coupling", "_n", "_rpm_prev", "_sum", "_t_prev")

    def __init__(self, coupling_sr: float) -> None:
        self._coupling = coupling_sr
        self.reset()

    def reset(self) -> None:
        self._n = [0] * _N_BINS
        self._sum = [0.0] * _N_BINS
        self._t_prev = -math.inf
        self._rpm_prev = math.nan

    def capacity(self, sr: float) -> float:
        """The learned capacity at sr (NaN where its bin is unseen), linear between the
        centres of seen neighbouring bins."""
        b = _bin(sr)
        n = self._n
        if n[b] < SEEN_ROWS:
            return math.nan
        cb = self._sum[b] / n[b]
        centre = (b + 0.5) * BIN_WIDTH
        j = b + 1 if sr > centre else b - 1
        if 0 <= j < _N_BINS and n[j] >= SEEN_ROWS:
            cj = self._sum[j] / n[j]
            w = (sr - centre) / ((j - b) * BIN_WIDTH)
            return cb + w * (cj - cb)
        return cb

    def step(self, t: float, sr: float, engine_rpm: float, torque_nm: float, steady: bool) -> bool:
        """One row with the converter's speeds known: is its state one the model knows?
        Learns the row afterwards when it is steady (`steady`: in gear, not shifting, no
        brake; the engine's own steadiness is checked here)."""
        dt = t - self._t_prev
        rate = abs(engine_rpm - self._rpm_prev) / dt if 0.0 < dt <= 0.2 else math.inf
        self._t_prev, self._rpm_prev = t, engine_rpm
        ok = True
        w = engine_rpm * _RPM
        if sr < self._coupling and torque_nm >= MIN_TORQUE_NM:
            c = self.capacity(sr)
            ok = c == c and abs(torque_nm - c * w * w) <= TOLERANCE * torque_nm + TOLERANCE_NM
        if (
            steady
            and sr < MAX_LEARN_SR
            and engine_rpm >= MIN_ENGINE_RPM
            and torque_nm >= MIN_TORQUE_NM
            and rate < STEADY_RPM_PER_S
        ):
            b = _bin(sr)
            self._n[b] += 1
            self._sum[b] += torque_nm / (w * w)
        return ok

    def learned(self) -> dict[int, tuple[int, float]]:
        """Bin -> (rows seen, mean capacity) of the bins seen at all."""
        return {b: (n, self._sum[b] / n) for b, n in enumerate(self._n) if n}


def converter_map_batch(
    t: np.ndarray,
    sr: np.ndarray,
    engine_rpm: np.ndarray,
    torque_nm: np.ndarray,
    steady: np.ndarray,
    active: np.ndarray,
    coupling_sr: float,
) -> np.ndarray:
    """`ConverterMap.step` over rows (active: the rows the streaming front end steps it
    on, in order; the engine's rate is between consecutive active rows): the state check
    of each row (True where not active)."""
    m = len(t)
    ok = np.ones(m, dtype=bool)
    idx = np.flatnonzero(active)
    if idx.size == 0:
        return ok
    ta, sa, ea, qa, st = t[idx], sr[idx], engine_rpm[idx], torque_nm[idx], steady[idx]
    dt = np.diff(ta, prepend=-np.inf)
    de = np.abs(np.diff(ea, prepend=np.nan))
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where((dt > 0.0) & (dt <= 0.2), de / np.where(dt > 0.0, dt, 1.0), np.inf)
    rate = np.where(np.isnan(rate), np.inf, rate)
    w = ea * _RPM
    b = np.clip((sa / BIN_WIDTH).astype(np.int64), 0, _N_BINS - 1)
    learn = st & (sa < MAX_LEARN_SR) & (ea >= MIN_ENGINE_RPM) & (qa >= MIN_TORQUE_NM)
    learn &= rate < STEADY_RPM_PER_S
    c_row = np.where(learn, qa / np.where(w > 0.0, w * w, 1.0), 0.0)
    # counts and sums per bin before each row (the check comes before the learning)
    onehot = np.zeros((_N_BINS, idx.size))
    onehot[b, np.arange(idx.size)] = learn
    n_before = np.cumsum(onehot, axis=1) - onehot
    s_before = np.cumsum(onehot * c_row, axis=1) - onehot * c_row
    k = np.arange(idx.size)
    n_b = n_before[b, k]
    seen_b = n_b >= SEEN_ROWS
    cb = np.where(seen_b, s_before[b, k] / np.where(n_b > 0, n_b, 1.0), np.nan)
    centre = (b + 0.5) * BIN_WIDTH
    j = np.where(sa > centre, b + 1, b - 1)
    j_ok = (j >= 0) & (j < _N_BINS)
    jc = np.clip(j, 0, _N_BINS - 1)
    n_j = n_before[jc, k]
    use_j = j_ok & (n_j >= SEEN_ROWS) & seen_b
    cj = np.where(use_j, s_before[jc, k] / np.where(n_j > 0, n_j, 1.0), 0.0)
    wt = (sa - centre) / ((j - b) * BIN_WIDTH)
    c = np.where(use_j, cb + wt * (cj - cb), cb)
    check = (sa < coupling_sr) & (qa >= MIN_TORQUE_NM)
    with np.errstate(invalid="ignore"):
        good = np.abs(qa - c * w * w) <= TOLERANCE * qa + TOLERANCE_NM
    ok[idx] = ~check | (seen_b & good)
    return ok
