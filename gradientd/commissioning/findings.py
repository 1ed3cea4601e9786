"""What commissioning found: one line each, with the fix in words and as config edits.

A `Finding` is something the mapping gets wrong on this car (values off, frames lost, an
input stale too late, a message checked by nothing): it makes `check-config --log` exit
65, and its `edits` are what `--write-config` applies. A `Note` is what the recording
shows beyond that (a message the config declares unprotected whose counter counts): it is
printed, applied by nothing, and changes no exit status.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


class _Delete:
    def __repr__(self) -> str:
        return "DELETE"


DELETE: Any = _Delete()  # an Edit's value: remove the key

Path = tuple[str, ...]


@dataclass(frozen=True)
class Edit:
    """Set the config key at `path` (from the document's root) to `value`, or DELETE it."""

    path: Path
    value: Any

    @property
    def key(self) -> str:
        return ".".join(self.path)

    def describe(self) -> str:
        if self.value is DELETE:
            return f"remove {self.key}"
        from gradientd.commissioning.flow import emit

        return f"{self.key}: {emit(self.value)}"


@dataclass(frozen=True)
class Finding:
    """One fault of the mapping, measured on the recording, with its fix."""

    check: str  # timing, integrity, range, speed, wheels, accel, rotation, gear, driveline, ...
    subject: str  # the input or message it is about
    text: str  # what was measured, and what it means
    fix: str  # what to change, in words
    edits: tuple[Edit, ...] = ()

    def line(self) -> str:
        return f"{self.check}: {self.subject}: {self.text}; fix: {self.fix}"


@dataclass(frozen=True)
class Note:
    """Something the recording shows that is no fault of the mapping (printed, not applied)."""

    check: str
    subject: str
    text: str

    def line(self) -> str:
        return f"note: {self.check}: {self.subject}: {self.text}"


@dataclass
class Findings:
    """The findings and notes of one run, in the order the checks made them."""

    faults: list[Finding] = field(default_factory=list)
    notes: list[Note] = field(default_factory=list)

    def add(self, finding: Finding) -> None:
        self.faults.append(finding)

    def note(self, check: str, subject: str, text: str) -> None:
        self.notes.append(Note(check, subject, text))

    def edits(self) -> list[Edit]:
        """Every fault's edits, in order (a later edit of a key wins)."""
        return [e for f in self.faults for e in f.edits]

    def about(self, check: str) -> list[Finding]:
        return [f for f in self.faults if f.check == check]


def fmt(x: float, digits: int = 4) -> str:
    """A number as a finding prints it: `digits` significant digits, no exponent for usual
    magnitudes."""
    if x != x:
        return "nan"
    return f"{x:.{digits}g}"


def pct(share: float) -> str:
    """A share as a percentage, 100 % only when all."""
    p = 100.0 * share
    if p >= 99.95 and share < 1.0:
        return ">99.9 %"
    if 0.0 < p < 0.05:
        return "<0.1 %"
    return f"{p:.1f} %" if p < 100 else "100 %"
