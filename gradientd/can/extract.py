"""Physical <-> raw for DBC signals, and the per-message extractor the decoder runs.

`Codec` scales, ranges and clamps one signal. `compile_extractor` turns a mapped
message's signals into straight-line code (one shift and mask per signal);
`tests/can/test_codec.py` checks it against cantools and the generic loop.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from gradientd.can.bits import BitField
from gradientd.can.mapping import SignalSource
from gradientd.samples import Sample


class Codec:
    """Physical <-> raw for one DBC signal: scaling, range, clamping."""

    __slots__ = (
        "field",
        "field_max",
        "field_min",
        "offset",
        "range_max",
        "range_min",
        "scale",
    )

    def __init__(self, dbc_signal: Any, length: int) -> None:
        self.field = BitField(dbc_signal, length)
        self.scale = float(dbc_signal.scale)
        self.offset = float(dbc_signal.offset)
        f = self.field
        if f.is_float:
            lo, hi = -math.inf, math.inf
        elif f.signed:
            lo, hi = -(1 << (f.bits - 1)), (1 << (f.bits - 1)) - 1
        else:
            lo, hi = 0, (1 << f.bits) - 1
        self.field_min, self.field_max = lo, hi  # what the bits can hold
        mn, mx = dbc_signal.minimum, dbc_signal.maximum
        # DBC range in raw units (cantools gives None for [0|0], i.e. "no range")
        self.range_min, self.range_max = lo, hi
        if mn is not None and mx is not None and self.scale != 0 and not f.is_float:
            a = (float(mn) - self.offset) / self.scale
            b = (float(mx) - self.offset) / self.scale
            a, b = min(a, b), max(a, b)
            self.range_min = max(lo, math.ceil(a - 1e-6))
            self.range_max = min(hi, math.floor(b + 1e-6))
        elif mn is not None and mx is not None and f.is_float:
            self.range_min, self.range_max = float(mn), float(mx)

    def physical(self, raw: float) -> float:
        return raw * self.scale + self.offset

    def in_range(self, raw: float) -> bool:
        return self.range_min <= raw <= self.range_max

    def raw_clamped(self, physical: float) -> float:
        """The raw value nearest to `physical` within the DBC range (NaN -> 0 physical)."""
        if not math.isfinite(physical):
            physical = 0.0 if math.isnan(physical) else physical
        if self.field.is_float:
            return min(max(physical, self.range_min), self.range_max)
        if self.scale == 0:
            return 0
        x = (physical - self.offset) / self.scale
        if not math.isfinite(x):
            x = math.copysign(float(1 << 64), x)
        return min(max(round(x), self.range_min), self.range_max)


def _in_range(codec: Codec, raw: float) -> bool:
    """Within the DBC range; a float's NaN passes (it is the sender's 'invalid': a NaN sample)."""
    return codec.range_min <= raw <= codec.range_max or raw != raw


def _generic_extractor(
    codecs: tuple[Codec, ...], sources: tuple[tuple[SignalSource, tuple[int, ...]], ...]
) -> Callable[[bytes, float], list[Sample] | None]:
    """Reference extractor: loops over the codecs (used for float signals, and in tests)."""
    index = {c.field.name: i for i, c in enumerate(codecs)}

    def extract(data: bytes, t_s: float) -> list[Sample] | None:
        le, be = int.from_bytes(data, "little"), int.from_bytes(data, "big")
        raws = [c.field.extract(le, be) for c in codecs]
        phys = {c.field.name: r * c.scale + c.offset for c, r in zip(codecs, raws, strict=True)}
        out = []
        for src, idx in sources:
            raw_mux = None
            if src.mux_signal is not None:
                raw_mux = raws[index[src.mux_signal]]
                if raw_mux not in src.mux_ids:
                    continue
            if not all(_in_range(codecs[i], raws[i]) for i in idx):
                return None
            sample = src.sample(t_s, phys, raw_mux)
            if sample is not None:
                out.append(sample)
        return out

    return extract


def compile_extractor(
    codecs: tuple[Codec, ...], sources: tuple[tuple[SignalSource, tuple[int, ...]], ...]
) -> Callable[[bytes, float], list[Sample] | None]:
    """payload, t_s -> Samples (None if a raw value is out of range), as straight-line code.

    Generated from the DBC signal definitions: one shift and mask per signal, no loops,
    about a third of the cost of the generic loop; each form (multiplexer page, qualifier,
    sign bit, scale by another signal, per-wheel values) adds its few lines only where a
    config uses it. Float signals use the generic path.
    """
    if any(c.field.is_float for c in codecs) or any(s.shift_signal for s, _ in sources):
        return _generic_extractor(codecs, sources)  # (a gear's shift bit: SignalSource.sample)
    index = {c.field.name: i for i, c in enumerate(codecs)}
    env: dict[str, Any] = {"Sample": Sample, "NAN": math.nan}
    lines = ["def extract(data, t_s):"]
    if any(not c.field.big_endian for c in codecs):
        lines.append("    le = int.from_bytes(data, 'little')")
    if any(c.field.big_endian for c in codecs):
        lines.append("    be = int.from_bytes(data, 'big')")
    for i, c in enumerate(codecs):
        f = c.field
        src = "be" if f.big_endian else "le"
        lines.append(f"    r{i} = ({src} >> {f.shift}) & {f.mask}")
        if f.signed:
            lines.append(f"    if r{i} >> {f.bits - 1}: r{i} -= {1 << f.bits}")
        lines.append(f"    p{i} = r{i} * {c.scale!r} + {c.offset!r}")
    lines.append("    out = []")
    for k, (s, idx) in enumerate(sources):
        env[f"sig{k}"] = s.signal
        ind = "    "
        if s.mux_signal is not None:
            env[f"mux{k}"] = frozenset(s.mux_ids)
            lines.append(f"{ind}if r{index[s.mux_signal]} in mux{k}:")
            ind += "    "
        for i in dict.fromkeys(idx):
            c = codecs[i]
            if (c.range_min, c.range_max) != (c.field_min, c.field_max):
                lines.append(f"{ind}if not {c.range_min} <= r{i} <= {c.range_max}: return None")
        vals = [f"p{index[n]}" for n in s.dbc_signals]
        x = vals[0] if len(vals) == 1 else f"({' + '.join(vals)}) / {len(vals)}"
        if s.valid_signal is not None:
            v = f"p{index[s.valid_signal]}"
            if s.valid_values is not None:
                env[f"ok{k}"] = frozenset(s.valid_values)
                cond = f"{v} in ok{k}"
            else:
                env[f"bad{k}"] = frozenset(s.invalid_values or ())
                cond = f"{v} not in bad{k}"
            lines.append(f"{ind}if not ({cond}): out.append(Sample(t_s, sig{k}, NAN))")
            lines.append(f"{ind}else:")
            ind += "    "
        if s.gear_codes is not None:
            env[f"gears{k}"] = {code: float(g) for code, g in s.gear_codes.items()}
            lines.append(f"{ind}g = gears{k}.get(round({x}))")
            lines.append(f"{ind}if g is not None: out.append(Sample(t_s, sig{k}, g))")
            continue
        if s.pressed_values is not None:
            env[f"pressed{k}"] = frozenset(s.pressed_values)
            lines.append(f"{ind}out.append(Sample(t_s, sig{k}, 1.0 if {x} in pressed{k} else 0.0))")
            continue
        if s.subtract is not None:
            x = f"({x} - p{index[s.subtract]})"
        sc = f"{s.scale!r}" if s.scale_by is None else f"{s.scale!r} * p{index[s.scale_by]}"
        lines.append(f"{ind}sc = {sc}")
        lines.append(f"{ind}v = {x} * sc + {s.offset!r}")
        if s.sign_signal is not None:
            env[f"neg{k}"] = frozenset(s.negative_values)
            lines.append(f"{ind}if p{index[s.sign_signal]} in neg{k}: v = -v")
        if s.per_wheel:
            wheels = ", ".join(f"{p} * sc + {s.offset!r}" for p in vals)
            lines.append(f"{ind}out.append(Sample(t_s, sig{k}, v, ({wheels},)))")
        else:
            lines.append(f"{ind}out.append(Sample(t_s, sig{k}, v))")
    lines.append("    return out")
    exec(compile("\n".join(lines), "<gradientd.can.codec extractor>", "exec"), env)
    return env["extract"]
