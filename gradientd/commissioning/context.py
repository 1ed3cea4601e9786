"""What every check reads (the config, its text, the recording, the mapped inputs) and what
the checks before it measured (corrections to apply before the next one looks)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from gradientd.commissioning.findings import Findings
from gradientd.commissioning.inputs import Series
from gradientd.commissioning.recording import Recording
from gradientd.samples import Signal

# the config key of an input where it is not the Signal's value
_ALIASES = {Signal.TURBINE_SPEED: ("turbine_speed", "input_shaft_speed")}


@dataclass
class Context:
    """One commissioning run: inputs, and the checks' measurements so far."""

    config: Any  # gradientd.config.Config
    raw: dict[str, Any]  # the config as plain data (which keys the user wrote)
    recording: Recording
    inputs: dict[Signal, Series]
    findings: Findings = field(default_factory=Findings)
    # measured true/read factors: an input's values times this are what the car did
    corrections: dict[Signal, float] = field(default_factory=dict)
    # the final drive / tyre radius ratio the recording shows, over the config's (1: agrees)
    driveline_factor: float = 1.0
    notes: bool = True  # also look for what the config deliberately leaves (notes)

    def signal_key(self, signal: Signal) -> str:
        """The key under `signals:` that maps this input."""
        keys = _ALIASES.get(signal, (signal.value,))
        section = self.raw.get("signals") or {}
        return next((k for k in keys if k in section), keys[0])

    def signal_entry(self, signal: Signal) -> dict[str, Any]:
        """The input's entry as written (a mapping; empty if absent)."""
        entry = (self.raw.get("signals") or {}).get(self.signal_key(signal))
        return entry if isinstance(entry, dict) else {}

    def source(self, signal: Signal) -> Any:
        """The input's SignalSource, or None when it is not mapped."""
        for mm in self.config.signals.messages.values():
            for src in mm.sources:
                if src.signal is signal:
                    return src
        return None

    def corrected(self, signal: Signal) -> Series | None:
        """The input with the corrections measured so far applied."""
        s = self.inputs.get(signal)
        if s is None:
            return None
        c = self.corrections.get(signal, 1.0)
        if c == 1.0:
            return s
        wheels = s.wheels * c if s.wheels is not None else None
        return Series(s.signal, s.message, s.t_s, s.value * c, wheels, s.code)
