"""A value as one line of YAML flow style: what the config edits write."""

from __future__ import annotations

import math
import re
from typing import Any

import yaml

_PLAIN = re.compile(r"^[A-Za-z_][A-Za-z0-9_./+-]*$")
_RESERVED = {"true", "false", "yes", "no", "on", "off", "null", "~"}  # YAML 1.1 (PyYAML)


class RewriteError(ValueError):
    """An edit cannot be made on this text (e.g. the key sits in a form it cannot edit)."""


def emit(value: Any) -> str:
    """A value as one line of YAML flow style (what the edits write)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise RewriteError(f"cannot write {value!r}")
        text = repr(value)  # the shortest text that reads back as this float
        if "e" in text:
            mantissa, exp = text.split("e")
            # PyYAML (YAML 1.1) reads 1e-07 as a string: the mantissa needs its point
            return f"{mantissa if '.' in mantissa else mantissa + '.0'}e{exp}"
        return text if "." in text else text + ".0"
    if isinstance(value, str):
        if _PLAIN.match(value) and value.lower() not in _RESERVED:
            return value
        return yaml.safe_dump(value, default_style='"').strip().removesuffix("...").strip()
    if isinstance(value, dict):
        return "{" + ", ".join(f"{emit(k)}: {emit(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(emit(v) for v in value) + "]"
    raise RewriteError(f"cannot write a {type(value).__name__}")
