"""The mapping a config gives: which DBC signals feed which input, and the bus settings.

`SignalMap` holds every mapped message (`MessageMapping`, its `SignalSource`s from
gradientd.can.forms) by name and by CAN ID, with each input's staleness timeout; it turns a
decoded message (or a simulated drive's arrays) into Samples. `CanSettings` is the rest of
the `can:` section with the loaded DBC. Both are built, and checked against the DBC once,
by `gradientd.can.can_section.parse_can`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cantools.database import Database

from gradientd.can.forms import SignalSource
from gradientd.can.integrity import ProtectionSpec
from gradientd.can.ranges import Ranges
from gradientd.samples import Sample, Signal

__all__ = ["UNPROTECTED", "CanSettings", "MessageMapping", "SignalMap", "SignalSource"]

UNPROTECTED = "unprotected"


@dataclass(frozen=True)
class CanSettings:
    """Bus and output-frame settings from the `can:` section, with the loaded DBC."""

    dbc_path: Path
    db: Database = field(compare=False, repr=False)
    output_dbc_path: Path | None = None  # where the output message is (default: dbc_path)
    output_db: Database | None = field(default=None, compare=False, repr=False)
    # every file the DBCs were read from: those the config names, then what they include
    dbc_files: tuple[Path, ...] = ()
    output_dbc_files: tuple[Path, ...] = ()
    # the DBC's messages that cannot be used and that the config does not map: one line each
    dbc_skipped: tuple[str, ...] = ()
    interface: str = "socketcan"
    channel: str = "can0"
    output_message: str = "GRADIENTD_OUTPUT"
    output_period_s: float = 0.02
    # Mapped messages whose counter/checksum are checked, and how; and those that are not,
    # with why ("config": declared unprotected; "dbc": the DBC defines neither).
    protections: Mapping[str, ProtectionSpec] = field(default_factory=dict)
    unprotected: Mapping[str, str] = field(default_factory=dict)
    # per mapped message: what protects it (each field and the naming convention, or the
    # config, that found it) or why nothing does
    protection_reasons: Mapping[str, str] = field(default_factory=dict)
    # `can.ranges`: DBC signal ranges the config overrides (None: not checked)
    ranges: Ranges = field(default_factory=dict)

    @property
    def output_database(self) -> Database:
        """The DBC that defines the output message."""
        return self.output_db if self.output_db is not None else self.db

    def protection_label(self, message_name: str) -> str:
        """What is checked on a mapped message: e.g. gradientd+counter, or unprotected (config)."""
        spec = self.protections.get(message_name)
        if spec is not None:
            return spec.label
        return f"{UNPROTECTED} ({self.unprotected.get(message_name, 'dbc')})"


@dataclass(frozen=True)
class MessageMapping:
    """A DBC message that feeds at least one input."""

    name: str
    frame_id: int
    is_extended: bool
    length: int
    cycle_time_s: float | None
    sources: tuple[SignalSource, ...]

    @property
    def dbc_signals(self) -> tuple[str, ...]:
        """Every DBC signal of this message that some input needs, in first-use order."""
        return tuple(dict.fromkeys(n for s in self.sources for n in s.needed))


@dataclass(frozen=True)
class SignalMap:
    """Which DBC signals feed which estimator input, with staleness timeouts."""

    messages: Mapping[str, MessageMapping]
    staleness_s: dict[Signal, float]
    mapped: frozenset[Signal]

    @property
    def receive_ids(self) -> frozenset[int]:
        """CAN IDs of the mapped messages (for kernel receive filters)."""
        return frozenset(m.frame_id for m in self.messages.values())

    def receive_filters(self) -> list[dict[str, Any]]:
        """python-can `can_filters` that pass exactly the mapped messages."""
        return [
            {
                "can_id": m.frame_id,
                "can_mask": 0x1FFFFFFF if m.is_extended else 0x7FF,
                "extended": m.is_extended,
            }
            for m in self.messages.values()
        ]

    def by_id(self) -> dict[tuple[int, bool], MessageMapping]:
        return {(m.frame_id, m.is_extended): m for m in self.messages.values()}

    def samples_from_message(
        self, message_name: str, t_s: float, physical_values: Mapping[str, float]
    ) -> list[Sample]:
        """Samples carried by one decoded message (DBC physical values by signal name)."""
        mm = self.messages.get(message_name)
        if mm is None:
            return []
        out = []
        for src in mm.sources:
            try:
                phys = {n: float(physical_values[n]) for n in src.needed}
            except (KeyError, TypeError, ValueError):
                continue
            sample = src.sample(t_s, phys)
            if sample is not None:
                out.append(sample)
        return out

    def samples_from_drive(self, drive: Any) -> list[Sample]:
        """Time-ordered samples straight from a simulator Drive's arrays (no CAN frames).

        Ties in time keep the order of drive.messages, then the order of the sources
        within a message, the same order `write_drive_log` gives the frames.
        """
        import numpy as np

        times, order, rows = [], [], []
        extra: list[list[tuple[float, ...]] | None] = []  # Sample.values per row (per_wheel)
        for rank, (name, trace) in enumerate(drive.messages.items()):
            mm = self.messages.get(name)
            if mm is None:
                continue
            t = np.asarray(trace.t_s, dtype=float)
            for k, src in enumerate(mm.sources):
                if not all(n in trace.signals for n in src.needed):
                    continue
                if src.needed != src.dbc_signals:  # helpers (qualifier, sign, ...): per row
                    rows_k = [
                        src.sample(float(tk), {n: float(trace.signals[n][i]) for n in src.needed})
                        for i, tk in enumerate(t)
                    ]
                    kept = [r for r in rows_k if r is not None]
                    times.append(np.array([r.t_s for r in kept]))
                    order.append(np.full(len(kept), rank * 64 + k))
                    rows.append((src.signal, np.array([r.value for r in kept])))
                    extra.append([r.values for r in kept])
                    continue
                arrays = [np.asarray(trace.signals[n], dtype=float) for n in src.dbc_signals]
                x = arrays[0]
                for a in arrays[1:]:  # summed in the codec's order, for the same bits
                    x = x + a
                if len(arrays) > 1:
                    x = x / len(arrays)
                if src.gear_codes is not None:
                    codes = np.where(np.isfinite(x), np.round(x), -1).astype(np.int64)
                    vals = np.array([float(src.gear_codes.get(int(c), np.nan)) for c in codes])
                elif src.pressed_values is not None:
                    vals = np.where(np.isin(x, sorted(src.pressed_values)), 1.0, 0.0)
                    vals[np.isnan(x)] = np.nan
                else:
                    vals = x * src.scale + src.offset
                keep = (np.isfinite(vals) | np.isnan(x)) & np.isfinite(t)
                if src.gear_codes is not None:
                    keep &= np.isfinite(vals)  # codes not in the table give no sample
                times.append(t[keep])
                order.append(np.full(int(keep.sum()), rank * 64 + k))
                rows.append((src.signal, vals[keep]))
                if src.per_wheel:
                    wheels = np.stack([a * src.scale + src.offset for a in arrays], 1)[keep]
                    extra.append([tuple(float(w) for w in row) for row in wheels])
                else:
                    extra.append(None)
        if not times:
            return []
        t_all = np.concatenate(times)
        key_all = np.concatenate(order)
        sig_all = np.concatenate([np.full(len(v), i) for i, (_, v) in enumerate(rows)])
        val_all = np.concatenate([v for _, v in rows])
        pos_all = np.concatenate([np.arange(len(v)) for _, v in rows])
        idx = np.lexsort((key_all, t_all))
        signals = [s for s, _ in rows]
        return [
            Sample(float(t), signals[i], float(v), extra[i][j] if extra[i] is not None else ())
            for t, i, v, j in zip(t_all[idx], sig_all[idx], val_all[idx], pos_all[idx], strict=True)
        ]
