"""`can.ranges`: a DBC signal's [min|max] as the car really sends it, where the DBC's is wrong.

The decoder drops a frame whose mapped signal leaves the DBC's range (`out_of_range`):
a real check against a corrupted or foreign frame, but a DBC with placeholder ranges
(`[0|1]` on a 4-bit gear, `[0|0]`-like guesses on a pressure) makes it drop every real
frame of that message, the speed in the same frame too. A config says what the range
really is, per signal, without editing the DBC:

    can:
      ranges:
        TCU13.CF_Tcu_TarGr: none          # no range check on this signal
        ESP12.CYL_PRES: [0, 300]          # physical units, as the DBC's [min|max]

`gradientd check-config --log` measures which signals leave their range and writes these.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from gradientd.validate import Section

NO_RANGE = "none"

Ranges = Mapping[tuple[str, str], tuple[float, float] | None]


def parse_ranges(sec: Section, db: Any) -> dict[tuple[str, str], tuple[float, float] | None]:
    """`can.ranges` checked against the DBC: (message, signal) -> (min, max), or None for
    no range check."""
    sub = sec.optional_section("ranges")
    if sub is None:
        return {}
    names = {m.name: m for m in db.messages}
    out: dict[tuple[str, str], tuple[float, float] | None] = {}
    for key in tuple(sub.keys()):
        text = str(key)
        message_name, dot, signal_name = text.partition(".")
        message = names.get(message_name)
        if not dot or message is None:
            raise sub.error(key, f"expected MESSAGE.SIGNAL of the DBC, got {text!r}")
        known = {s.name for s in message.signals}
        if signal_name not in known:
            raise sub.error(key, f"signal {signal_name!r} is not in message {message_name}")
        value = sub.raw(key)
        if value == NO_RANGE:
            out[(message_name, signal_name)] = None
            continue
        lo = hi = math.nan
        if isinstance(value, list) and len(value) == 2:
            lo, hi = sub.numbers(key, min_len=2)
        if not lo < hi:
            raise sub.error(key, f"expected {NO_RANGE} or [min, max] with min < max")
        out[(message_name, signal_name)] = (lo, hi)
    sub.finish()
    return out


def apply_range(codec: Any, override: tuple[float, float] | None) -> None:
    """Set a gradientd.can.codec.Codec's raw range from a `can.ranges` entry."""
    if override is None:
        codec.range_min, codec.range_max = codec.field_min, codec.field_max
        return
    lo, hi = override
    if codec.field.is_float:
        codec.range_min, codec.range_max = lo, hi
        return
    if codec.scale == 0:
        return
    a, b = sorted(((lo - codec.offset) / codec.scale, (hi - codec.offset) / codec.scale))
    codec.range_min = max(codec.field_min, math.ceil(a - 1e-6))
    codec.range_max = min(codec.field_max, math.floor(b + 1e-6))
