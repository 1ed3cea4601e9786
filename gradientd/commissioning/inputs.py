"""The recording read through the config's mapping: each input as a column, as the decoder
would give it (gradientd.can.mapping.SignalSource's forms, vectorised), but from every frame
(no counter, checksum or range check), and with the gear signal's raw codes kept.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from gradientd.commissioning.recording import MessageFrames, Recording
from gradientd.samples import Signal


@dataclass(frozen=True)
class Series:
    """One input over the recording: frame times, values, per-wheel values, raw codes."""

    signal: Signal
    message: str
    t_s: np.ndarray
    value: np.ndarray  # in the estimator's unit (NaN: the sender says invalid)
    wheels: np.ndarray | None = None  # (n, k): vehicle_speed from k wheel signals
    code: np.ndarray | None = None  # the gear: the DBC signal's code, before the table

    def at(self, t_s: np.ndarray) -> np.ndarray:
        """Zero-order hold at `t_s` (NaN before the first frame)."""
        return hold(self.t_s, self.value, t_s)

    def code_at(self, t_s: np.ndarray) -> np.ndarray:
        assert self.code is not None
        return hold(self.t_s, self.code.astype(float), t_s)


def hold(t: np.ndarray, v: np.ndarray, at: np.ndarray) -> np.ndarray:
    """v's latest value at each time of `at` (NaN before the first)."""
    if t.size == 0:
        return np.full(at.shape, np.nan)
    i = np.searchsorted(t, at, side="right") - 1
    out = v[np.clip(i, 0, t.size - 1)].astype(float)
    out[i < 0] = np.nan
    return out


def source_series(src: Any, frames: MessageFrames) -> Series:
    """One SignalSource over its message's frames (the decoder's forms, on columns)."""
    t = frames.t_s
    keep = np.ones(t.size, dtype=bool)
    if src.mux_signal is not None:
        keep &= np.isin(frames.raw(src.mux_signal), sorted(src.mux_ids))
    cols = [frames.physical(n) for n in src.dbc_signals]
    x = cols[0] if len(cols) == 1 else np.mean(np.stack(cols, 1), axis=1)
    invalid = ~np.isfinite(x)
    if src.valid_signal is not None:
        q = frames.physical(src.valid_signal)
        if src.valid_values is not None:
            invalid |= ~np.isin(q, sorted(src.valid_values))
        else:
            invalid |= np.isin(q, sorted(src.invalid_values or ()))
    code = None
    wheels = None
    if src.gear_codes is not None:
        code = np.where(np.isfinite(x), np.round(x), -1).astype(np.int64)
        table = src.gear_codes
        value = np.array([float(table.get(int(c), np.nan)) for c in code])
        shifting = getattr(src, "shifting_signal", None)
        if shifting is not None:
            from gradientd.samples import Gear

            bits = frames.physical(shifting)
            on = np.isin(bits, sorted(getattr(src, "shifting_values", (1.0,))))
            value = np.where(on, float(Gear.SHIFTING), value)
    elif src.pressed_values is not None:
        value = np.where(np.isin(x, sorted(src.pressed_values)), 1.0, 0.0)
    else:
        if src.subtract is not None:
            x = x - frames.physical(src.subtract)
        scale = src.scale * (frames.physical(src.scale_by) if src.scale_by is not None else 1.0)
        value = x * scale + src.offset
        neg = None
        if src.sign_signal is not None:
            neg = np.isin(frames.physical(src.sign_signal), sorted(src.negative_values))
            value = np.where(neg, -value, value)
        if src.per_wheel:
            wheels = np.stack([c * scale + src.offset for c in cols], 1)
            if neg is not None:
                wheels = np.where(neg[:, None], -wheels, wheels)
    value = np.where(invalid, np.nan, value)
    if wheels is not None:
        wheels = np.where(invalid[:, None], np.nan, wheels)
    return Series(
        src.signal,
        src.message,
        t[keep],
        value[keep],
        wheels[keep] if wheels is not None else None,
        code[keep] if code is not None else None,
    )


def mapped_inputs(config: Any, recording: Recording) -> dict[Signal, Series]:
    """Every mapped input whose message is in the recording."""
    out: dict[Signal, Series] = {}
    for mm in config.signals.messages.values():
        frames = recording.get(mm.name)
        if frames is None:
            continue
        for src in mm.sources:
            out[src.signal] = source_series(src, frames)
    return out
