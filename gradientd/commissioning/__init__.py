"""Commissioning from one recording: the config's mapping checked against a real drive.

`commission(config, text, recording)` runs every check (frames: cycle times, counters
and checksums, DBC ranges; physics: wheel speeds, speed unit, accelerometer sign and gain,
rotation speeds, final drive / tyre radius, gear codes, torque, brake pressure) and gives
a `Report`: each finding one line with its fix, and the corrected config text. The fixes
are applied and the checks run again on the corrected config (a substitute message may
need its own timeout, range or protection), until nothing new is found.

`gradientd check-config CONFIG --log RECORDING [--write-config OUT]` prints it;
gradientd.commissioning.live makes the same findings from the daemon's live traffic.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gradientd.commissioning.context import Context
from gradientd.commissioning.findings import Edit, Finding, Findings, Note, fmt, pct
from gradientd.commissioning.forces import check_brake, check_torque
from gradientd.commissioning.frame_checks import (
    check_integrity,
    check_ranges,
    check_timing,
)
from gradientd.commissioning.gears import check_gear
from gradientd.commissioning.inputs import mapped_inputs
from gradientd.commissioning.motion import MIN_DRIVING_S, MOVING_MPS
from gradientd.commissioning.motion import motion as motion_view
from gradientd.commissioning.protection import Holding
from gradientd.commissioning.recording import Recording, from_frames, read_recording
from gradientd.commissioning.rewrite import raw_config, rewrite
from gradientd.commissioning.units import (
    check_accel,
    check_driveline,
    check_rotation,
    check_speed,
    check_wheels,
)
from gradientd.samples import Signal

MAX_PASSES = 3

# in order: each physics check reads the corrections of those before it
PHYSICS: tuple[Callable[[Context], None], ...] = (
    check_wheels,
    check_speed,
    check_accel,
    check_rotation,
    check_driveline,
    check_gear,
    check_torque,
    check_brake,
)


@dataclass
class Report:
    """What one recording says about a config."""

    config_path: Path
    recording: Recording
    findings: Findings  # the original config's
    later: list[Finding] = field(default_factory=list)  # what its fixes needed in turn
    remaining: list[Finding] = field(default_factory=list)  # faults of the corrected config
    corrected: str | None = None  # the corrected config text (None: nothing to correct)
    corrected_config: Any = None  # ... loaded (gradientd.config.Config)
    corrected_error: str = ""  # why the corrected config does not load (a bug, if ever)
    summary: list[str] = field(default_factory=list)

    @property
    def faults(self) -> list[Finding]:
        return [*self.findings.faults, *self.later]

    @property
    def notes(self) -> list[Note]:
        return self.findings.notes

    def edits(self) -> list[Edit]:
        return [e for f in self.faults for e in f.edits]

    def lines(self) -> list[str]:
        out = list(self.summary)
        faults = self.faults
        out.append(f"findings: {len(faults)}" + ("" if faults else " (the mapping fits)"))
        out += [f"  {f.line()}" for f in faults]
        out += [f"  {n.line()}" for n in self.notes]
        if self.corrected_error:
            out.append(f"the corrected config does not load: {self.corrected_error}")
        elif self.corrected is not None:
            if self.remaining:
                out.append(f"the corrected config, checked on the same recording: "
                           f"{len(self.remaining)} findings left:")  # fmt: skip
                out += [f"  {f.line()}" for f in self.remaining]
            else:
                out.append("the corrected config, checked on the same recording: no findings")
        return out


def _summary(ctx: Context, held: dict[str, Holding]) -> list[str]:
    rec = ctx.recording
    st = rec.stats
    names = ", ".join(Path(p).name for p in rec.paths) or "live traffic"
    out = [
        f"recording {names}: {st.frames or sum(m.n for m in rec.messages.values())} frames "
        f"over {rec.span_s:.1f} s, {len(rec.messages)} messages of the DBC, "
        f"{sum(rec.other_ids.values())} frames on other IDs"
        + (" (stopped reading: too many frames)" if rec.truncated else "")
    ]
    for mm in sorted(ctx.config.signals.messages.values(), key=lambda m: m.frame_id):
        frames = rec.get(mm.name)
        if frames is None:
            out.append(f"  0x{mm.frame_id:X} {mm.name}: no frames")
            continue
        cycle = frames.cycle_s()
        dbc = f"{mm.cycle_time_s * 1e3:g} ms" if mm.cycle_time_s else "none"
        line = f"  0x{mm.frame_id:X} {mm.name}: {frames.n} frames" + (
            f", every {fmt(cycle * 1e3, 3)} ms (DBC: {dbc})" if cycle else ""
        )
        h = held.get(mm.name)
        if h is not None and h.spec is not None:
            if h.checksum_share is not None:
                line += f"; {h.spec.scheme} checksum holds on {pct(h.checksum_share)}"
            if h.counter_share is not None:
                line += f"; counter on {pct(h.counter_share)}"
        else:
            line += f"; {ctx.config.can.protection_label(mm.name)}"
        if frames.wrong_length:
            line += f"; {frames.wrong_length} frames of another length"
        out.append(line)
    return out


def check_recording(
    config: Any, text: str, recording: Recording, notes: bool = True
) -> tuple[Findings, list[str]]:
    """One pass of every check; (findings, the recording's summary lines)."""
    ctx = Context(config, raw_config(text), recording, mapped_inputs(config, recording))
    ctx.notes = notes
    held: dict[str, Holding] = {}

    def integrity(c: Context) -> None:
        held.update(check_integrity(c))

    for check in (check_timing, integrity, check_ranges, *PHYSICS):
        try:
            check(ctx)
        except Exception as exc:  # one check's bug must not hide the others' findings
            name = getattr(check, "__name__", "check")
            ctx.findings.note("internal", name, f"the check failed: {type(exc).__name__}: {exc}")
    if Signal.VEHICLE_SPEED in ctx.inputs and motion_view(ctx) is None:
        ctx.findings.note("physics", "recording",
                          f"less than {MIN_DRIVING_S:g} s of driving above {MOVING_MPS:g} m/s: "
                          "signs, scales, gears and driveline not checked")  # fmt: skip
    return ctx.findings, _summary(ctx, held)


def commission(config: Any, text: str, recording: Recording, source: str = "a recording") -> Report:
    """Every check on the recording, the fixes applied and checked again (MAX_PASSES)."""
    from gradientd.config import ConfigError, parse_config

    findings, summary = check_recording(config, text, recording)
    report = Report(Path(config.path), recording, findings, summary=summary)
    edits = findings.edits()
    if not edits:
        return report
    seen = {f.line() for f in findings.faults}
    for _ in range(MAX_PASSES):
        corrected = rewrite(text, edits, source)
        try:
            new_config = parse_config(corrected, config.path)
        except ConfigError as exc:
            report.corrected_error = str(exc)
            return report
        report.corrected, report.corrected_config = corrected, new_config
        again, _ = check_recording(new_config, corrected, recording, notes=False)
        new = [f for f in again.faults if f.line() not in seen and f.edits]
        report.remaining = list(again.faults)
        if not new:
            break
        report.later += new
        seen |= {f.line() for f in new}
        edits = edits + [e for f in new for e in f.edits]
    return report


__all__ = [
    "Context",
    "Edit",
    "Finding",
    "Findings",
    "Note",
    "Report",
    "check_recording",
    "commission",
    "from_frames",
    "read_recording",
]
