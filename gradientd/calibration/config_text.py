"""The calibrated config as text: the ``vehicle:`` section written, sub-sections and keys
replaced, everything else of the user's file (comments, other sections) kept as it was.

- `vehicle_yaml`: the ``vehicle:`` section of a VehicleParams, values rounded to what
  calibration resolves;
- `replace_vehicle_section`: the config text with that section in place of the old one
  (sub-sections it does not write, such as another module's, copied verbatim);
- `set_section_keys`, `replace_subsection`: one section's keys, or one sub-section, replaced.
"""

from __future__ import annotations

import re
import textwrap
from collections.abc import Mapping, Sequence

from gradientd.model.params import VehicleParams

__all__ = ["replace_subsection", "replace_vehicle_section", "set_section_keys", "vehicle_yaml"]


def _num(x: float, digits: int) -> str:
    text = f"{x:.{digits}f}"
    if "." in text:
        text = text.rstrip("0")
        text = text + "0" if text.endswith(".") else text
    return "0.0" if text in ("-0.0", "-0") else text


def _list(xs: Sequence[float], digits: int) -> str:
    return "[" + ", ".join(_num(x, digits) for x in xs) + "]"


def _gears_map(values: Sequence[float], digits: int, **named: float) -> str:
    items = [f"{g}: {_num(x, digits)}" for g, x in enumerate(values, start=1)]
    items += [f"{k}: {_num(x, digits)}" for k, x in named.items()]
    return "{" + ", ".join(items) + "}"


def vehicle_yaml(vehicle: VehicleParams, note: str = "") -> str:
    """The ``vehicle:`` section as YAML text, values rounded to what calibration resolves."""
    v = vehicle
    c = v.converter
    head = f"vehicle:\n  # {note}\n" if note else "vehicle:\n"
    text = (
        head + f"  mass_kg: {_num(v.mass_kg, 1)}\n"
        f"  coastdown_a_n: {_num(v.coastdown_a_n, 2)}\n"
        f"  coastdown_b_n_per_mps: {_num(v.coastdown_b_n_per_mps, 4)}\n"
        f"  coastdown_c_n_per_mps2: {_num(v.coastdown_c_n_per_mps2, 4)}\n"
        f"  rolling_resistance_f: {_num(v.rolling_resistance_f, 5)}  # A / (m g)\n"
        f"  drag_coefficient_cw: {_num(v.drag_coefficient_cw, 4)}  # 2 C / (rho A_front)\n"
        f"  frontal_area_m2: {_num(v.frontal_area_m2, 3)}\n"
        f"  air_density_kg_per_m3: {_num(v.air_density_kg_per_m3, 4)}\n"
        f"  brake_coefficient_n_per_bar: {_num(v.brake_coefficient_n_per_bar, 1)}\n"
        f"  transmission: {v.transmission}\n"
        f"  gear_ratios: {_gears_map(v.gear_ratios, 3, reverse=v.reverse_ratio)}\n"
    )
    if v.cvt_ratio_range is not None:
        text += f"  cvt_ratio_range: {_list(v.cvt_ratio_range, 3)}\n"
    text += (
        f"  final_drive_ratio: {_num(v.final_drive_ratio, 3)}\n"
        f"  tyre_radius_m: {_num(v.tyre_radius_m, 4)}\n"
    )
    if c is not None:
        text += (
            "  torque_converter:\n"
            f"    speed_ratio: {_list(c.speed_ratio, 3)}\n"
            f"    torque_ratio: {_list(c.torque_ratio, 3)}\n"
            f"    coupling_speed_ratio: {_num(c.coupling_speed_ratio, 3)}\n"
        )
    if v.engine is not None:
        e = v.engine
        text += (
            "  engine:\n"
            f"    max_torque_nm: {_num(e.max_torque_nm, 1)}\n"
            f"    max_power_kw: {_num(e.max_power_kw, 1)}\n"
            f"    max_rpm: {_num(e.max_rpm, 0)}\n"
        )
    eta = _gears_map(v.eta_mps2, 4, reverse=v.eta_reverse_mps2, shifting=v.eta_shifting_mps2)
    return text + f"  eta_mps2: {eta}\n"


_TOP_KEY = re.compile(r"^[A-Za-z_][\w-]*\s*:")
_SUB_KEY = re.compile(r"^  ([A-Za-z_][\w-]*)\s*:")


def _other_keys(block: list[str], written: set[str]) -> str:
    """Sub-sections of the old vehicle block that vehicle_yaml does not write (e.g. a
    `driveline:` of another module), copied verbatim with their nested lines."""
    out: list[str] = []
    keep = False
    for line in block[1:]:
        m = _SUB_KEY.match(line)
        if m:
            keep = m.group(1) not in written
        elif line.strip() and not line.startswith("   ") and not line.lstrip().startswith("#"):
            keep = False
        if keep:
            out.append(line)
    text = "".join(out)
    return text if not text or text.endswith("\n") else text + "\n"


def replace_vehicle_section(config_text: str, vehicle: VehicleParams, note: str = "") -> str:
    """Config text with its top-level ``vehicle:`` block replaced (other sections untouched;
    vehicle sub-sections this module does not write, such as ``driveline:``, kept)."""
    lines = config_text.splitlines(keepends=True)
    start = next((i for i, ln in enumerate(lines) if re.match(r"^vehicle\s*:", ln)), None)
    block = vehicle_yaml(vehicle, note)
    if start is None:
        return block + "\n" + config_text
    end = start + 1
    while end < len(lines) and not _TOP_KEY.match(lines[end]):
        end += 1
    # keep blank lines / comments that introduce the next section
    while end - 1 > start and (not lines[end - 1].strip() or lines[end - 1].startswith("#")):
        end -= 1
    written = {m.group(1) for ln in block.splitlines() if (m := _SUB_KEY.match(ln))}
    block += _other_keys(lines[start:end], written)
    return "".join(lines[:start]) + block + "".join(lines[end:])


def _section_span(lines: list[str], section: str) -> tuple[int, int] | None:
    """(first, end) line indices of a top-level section's block, trailing blank lines and
    comments that introduce the next section left out; None if there is no such section."""
    start = next((i for i, ln in enumerate(lines) if re.match(rf"^{section}\s*:", ln)), None)
    if start is None:
        return None
    end = start + 1
    while end < len(lines) and not _TOP_KEY.match(lines[end]):
        end += 1
    while end - 1 > start and (not lines[end - 1].strip() or lines[end - 1].startswith("#")):
        end -= 1
    return start, end


def set_section_keys(
    config_text: str,
    section: str,
    keys: Mapping[str, object],
    note: str = "",
    comments: Mapping[str, str] | None = None,
) -> str:
    """Config text with scalar keys of a top-level section set (replaced where present,
    else added after the section's first line; the section is appended if missing).

    comments: per key, a comment (it should start "gradientd calibrate") put in lines of
    its own above the key, in place of such a comment left there by an earlier run."""
    if comments:
        config_text = _drop_comments(config_text, section, comments)
    lines = config_text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines[-1] += "\n"
    comment = f"  # {note}" if note else ""
    span = _section_span(lines, section)
    if span is None:
        lines += ["\n", f"{section}:\n"]
        span = (len(lines) - 1, len(lines))
    start, end = span
    missing = []
    for key, value in keys.items():
        text = f"  {key}: {_scalar(value)}{comment}\n"
        at = next(
            (i for i in range(start + 1, end) if re.match(rf"^  {re.escape(key)}\s*:", lines[i])),
            None,
        )
        if at is None:
            missing.append(text)
        else:
            lines[at] = text
    lines[start + 1 : start + 1] = missing
    text = "".join(lines)
    for key, comment in (comments or {}).items():
        text = _comment_above(text, section, key, comment)
    return text


_MARK = "gradientd calibrate"


def _drop_comments(config_text: str, section: str, comments: Mapping[str, str]) -> str:
    """The text without the comment lines an earlier run put above these keys."""
    lines = config_text.splitlines(keepends=True)
    span = _section_span(lines, section)
    if span is None:
        return config_text
    start, end = span
    drop: set[int] = set()
    for key in comments:
        at = next((i for i in range(start + 1, end)
                   if re.match(rf"^  {re.escape(key)}\s*:", lines[i])), None)  # fmt: skip
        if at is None:
            continue
        j = at - 1
        block: list[int] = []
        while j > start and lines[j].startswith("  # "):
            block.append(j)
            if lines[j].startswith(f"  # {_MARK}"):
                drop.update(block)
                break
            j -= 1
    return "".join(ln for i, ln in enumerate(lines) if i not in drop)


def _comment_above(config_text: str, section: str, key: str, comment: str) -> str:
    lines = config_text.splitlines(keepends=True)
    span = _section_span(lines, section)
    if span is None:
        return config_text
    start, end = span
    at = next((i for i in range(start + 1, end)
               if re.match(rf"^  {re.escape(key)}\s*:", lines[i])), None)  # fmt: skip
    if at is None:
        return config_text
    wrapped = textwrap.wrap(comment, width=86)
    lines[at:at] = [f"  # {w}\n" for w in wrapped]
    return "".join(lines)


def _scalar(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return _num(value, 4)
    return str(value)


def replace_subsection(config_text: str, section: str, block: str) -> str:
    """Config text with `block` (a 2-space indented sub-section, e.g. ``  driveline:`` and
    its lines) as the last key of the top-level `section` (added if missing); an existing
    sub-section of the same name is replaced."""
    name = block.lstrip().split(":", 1)[0]
    lines = config_text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines[-1] += "\n"
    span = _section_span(lines, section)
    if span is None:
        lines += ["\n", f"{section}:\n"]
        span = (len(lines) - 1, len(lines))
    start, end = span
    body = lines[start + 1 : end]
    kept: list[str] = []
    skipping = False
    for line in body:
        if re.match(rf"^  {re.escape(name)}\s*:", line):
            skipping = True
            continue
        if skipping and (line.startswith("   ") or not line.strip()):
            continue
        skipping = False
        kept.append(line)
    while kept and not kept[-1].strip():
        kept.pop()
    new = block if block.endswith("\n") else block + "\n"
    return "".join([*lines[: start + 1], *kept, new, *lines[end:]])
