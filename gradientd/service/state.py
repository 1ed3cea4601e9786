"""What the estimator learned online, kept across restarts (issue #13 item 5).

The robust and fusion methods learn the mass, the resistance bias and (fusion) the
accelerometer's offset, the body's pitch gain, the sensor's delay and the tyres' slip
compliance while the car drives. Without this module all of it is lost at every start,
and the first minutes of each drive run on the config's priors. Kept (`_PLAUSIBLE`):
robust: mass_ratio (to the config's mass), mass_var_kg2, bias_mps2 (its force bias per
unit of the config's mass), standing_s; fusion: its filter's values and variances, and
its sensorless fallback's (a robust method) as fallback_mass_ratio, fallback_mass_var_kg2,
fallback_bias_mps2. The two methods' files are told apart by the method in them.

File: one small JSON document (`LearnedState`), written atomically (temporary file in
the same directory, fsync, rename, fsync of the directory: a power cut leaves the old
file or the new one, never half of one), every `state.save_interval_s` and when the
daemon stops. Where: ``state.file`` in the config, else ``$STATE_DIRECTORY`` (set by
systemd for the unit's ``StateDirectory=``) / learned-state.json, else nowhere (kept in
memory only; said once at start).

Restore at start: the file is an input like any other (issue #28: a FIFO hung the start,
a 30,000-deep array or a 400-digit number crashed it, and as the file stayed, systemd's
Restart=on-failure looped for ever). Any failure means ONE warning and a start from the
config's priors:
- a bad file (`BadStateFile`) is set aside, renamed STATE.bad-<UTC time> (the newest
  KEEP_BAD kept), and counted (`StateStore.set_aside`): not a regular file (a FIFO, a
  device, a directory: refused without blocking, gradientd.files), over 64 KiB, nested
  deeper than MAX_DEPTH, a number of more than MAX_NUMBER_CHARS characters, NaN or
  Infinity, not this module's format or version, a key it does not know, a value that is
  not a finite number in its physically plausible range (`_PLAUSIBLE`);
- a sound file that is not for now is ignored and left (the next save replaces it;
  `StateStore.ignored`): another car's or method's (`car_fingerprint` of the vehicle
  section: a recalibrated config does not take this car's mass or offsets), saved in
  the future (the clock stepped back), older than ``state.max_age_s``.
`inspect` says which, reading only (check-config prints it).
Then what the car may have changed while the daemon was not watching is re-opened: after
more than ``state.resume_within_s`` the load (mass) and the resistance bias (wind, road,
a trailer) go back to their priors, and the car's own constants (offset, pitch, delay,
slip) are kept (the robust method learns only mass and bias: it starts from its priors);
a short restart (a crash, an upgrade) resumes everything.

A restored state is a prior, not a truth (gradientd.estimation.prior_check): its variances
are floored, and for the first ``state.check_s`` of driving it runs beside a fresh start
from the config's priors; where what the drive teaches contradicts it (more than
``state.check_sigmas``), it is dropped, with one warning and
``gradientd_learned_state_rejected_total{action="dropped"}``. The state's owner is the
config's vehicle section and method (`car_fingerprint`): the bus's own identity (a VIN
or an ECU serial) is not read, so a state carried to another car with the same config is
caught only by that check.

The estimator stays pure: the daemon reads the wall clock and the file; the methods
only give (`learned()`) and take (`restore()`) plain numbers.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import hashlib
import json
import logging
import math
import os
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path
from typing import Any

from gradientd.estimation.prior_check import PriorCheckSettings, restore_checked
from gradientd.files import describe, read_regular
from gradientd.settings import StateSettings

__all__ = [
    "FORMAT",
    "VERSION",
    "BadStateFile",
    "LearnedState",
    "StateStore",
    "car_fingerprint",
]

log = logging.getLogger(__name__)

FORMAT = "gradientd learned state"
VERSION = 1
MAX_BYTES = 65536  # a state is ~1 KiB
MAX_DEPTH = 4  # the format nests two levels (the document, its values)
MAX_NUMBER_CHARS = 32  # json.dumps writes a float in at most 24 (repr); an int in 20
MAX_NAME_CHARS = 64  # the car's digest is 32 hex characters, a method's name shorter
KEEP_BAD = 3  # files set aside that are kept (the newest): the disk of a box nobody
# logs in to does not fill with them
_KEYS = frozenset({"format", "version", "car", "method", "saved_unix_s", "values"})


class BadStateFile(ValueError):
    """The state file itself is bad (see the module doc): it is set aside."""


def _depth(text: str) -> int:
    """The deepest nesting of [ and { outside strings (before json parses anything)."""
    depth = deepest = 0
    in_string = escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


def _number(kind: type) -> Any:
    def parse(text: str) -> Any:
        if len(text) > MAX_NUMBER_CHARS:
            raise BadStateFile(f"a number of {len(text)} characters ({text[:12]}...)")
        return kind(text)

    return parse


def _constant(name: str) -> Any:
    raise BadStateFile(f"{name} is not a value")


def parse_document(text: str) -> Any:
    """The JSON document, bounded: depth, number length, no NaN/Infinity."""
    depth = _depth(text)
    if depth > MAX_DEPTH:
        raise BadStateFile(f"nested {depth} deep (at most {MAX_DEPTH})")
    try:
        return json.loads(
            text, parse_int=_number(int), parse_float=_number(float), parse_constant=_constant
        )
    except BadStateFile:
        raise
    except (ValueError, RecursionError) as exc:
        raise BadStateFile(f"not JSON ({exc})") from None


# Plausible ranges of what a method may hand back; mass is relative to the config's.
_PLAUSIBLE: dict[str, tuple[float, float]] = {
    "mass_ratio": (0.5, 2.0),
    "mass_var_kg2": (0.0, 1e7),
    "accel_offset_mps2": (-2.0, 2.0),
    "accel_offset_var": (0.0, 4.0),
    "bias_mps2": (-1.0, 1.0),
    "bias_var": (0.0, 1.0),
    "bias_speed_per_s": (-0.1, 0.1),
    "bias_speed_var": (0.0, 0.01),
    "pitch_deg_per_mps2": (-2.0, 2.0),
    "pitch_var": (0.0, 1.0),
    "accel_delay_s": (-0.2, 0.5),
    "accel_delay_var": (0.0, 0.25),
    "tyre_slip_per_mps2": (-0.05, 0.1),
    "tyre_slip_var": (0.0, 0.01),
    "accessory_power_w": (-20000.0, 20000.0),
    "accessory_power_var": (0.0, 4e8),
    "fallback_mass_ratio": (0.5, 2.0),
    "fallback_mass_var_kg2": (0.0, 1e7),
    "fallback_bias_mps2": (-1.0, 1.0),
    "standing_s": (0.0, 1e9),
}


def car_fingerprint(vehicle: Any, method: str) -> str:
    """A digest of the vehicle section and the method: the state's owner."""

    def plain(x: Any) -> Any:
        if is_dataclass(x) and not isinstance(x, type):
            return {k: plain(v) for k, v in asdict(x).items()}
        if isinstance(x, dict):
            return {str(k): plain(v) for k, v in sorted(x.items(), key=lambda kv: str(kv[0]))}
        if isinstance(x, (list, tuple)):
            return [plain(v) for v in x]
        if isinstance(x, float):
            return repr(x)
        return x if x is None or isinstance(x, (bool, int, str)) else repr(x)

    blob = json.dumps({"vehicle": plain(vehicle), "method": method}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


@dataclass(frozen=True)
class LearnedState:
    """One saved state: whose it is, when it was saved, and the values."""

    car: str
    method: str
    saved_unix_s: float
    values: dict[str, float]

    def to_json(self) -> str:
        return json.dumps(
            {
                "format": FORMAT,
                "version": VERSION,
                "car": self.car,
                "method": self.method,
                "saved_unix_s": self.saved_unix_s,
                "values": self.values,
            },
            indent=1,
            sort_keys=True,
        )

    @classmethod
    def from_json(cls, text: str) -> LearnedState:
        """Parse and check a state document; BadStateFile says what is wrong."""
        doc = parse_document(text)
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise BadStateFile("not a gradientd learned-state file")
        if doc.get("version") != VERSION:
            raise BadStateFile(f"version {doc.get('version')!r}, this gradientd reads {VERSION}")
        if unknown := sorted(set(doc) - _KEYS):
            raise BadStateFile(f"unknown key {unknown[0][:40]!r}")
        car, method, saved = doc.get("car"), doc.get("method"), doc.get("saved_unix_s")
        values = doc.get("values")
        if not (isinstance(car, str) and isinstance(method, str)):
            raise BadStateFile("no car or method")
        if len(car) > MAX_NAME_CHARS or len(method) > MAX_NAME_CHARS:
            raise BadStateFile("car or method longer than any")
        if isinstance(saved, bool) or not isinstance(saved, (int, float)):
            raise BadStateFile("no valid save time")
        if not math.isfinite(float(saved)):
            raise BadStateFile("no valid save time")
        if not isinstance(values, dict):
            raise BadStateFile("no values")
        clean: dict[str, float] = {}
        for key, value in values.items():
            if key not in _PLAUSIBLE:
                raise BadStateFile(f"unknown value {key[:40]!r}")
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise BadStateFile(f"{key} is not a number")
            lo, hi = _PLAUSIBLE[key]
            number = float(value)  # at most MAX_NUMBER_CHARS digits: never overflows
            if not (math.isfinite(number) and lo <= number <= hi):
                raise BadStateFile(f"{key} = {value!r} is outside {lo:g}..{hi:g}")
            clean[key] = number
        return cls(car, method, float(saved), clean)


def _write_atomic(path: Path, text: str) -> None:
    """Write text to path so that a crash leaves the old file or the new one."""
    directory = path.parent
    directory.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    dfd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


class StateStore:
    """Load and save one estimator's learned state (used by the daemon; no clock inside:
    the caller passes the wall-clock time)."""

    def __init__(self, settings: StateSettings, vehicle: Any, method: str,
                 environ: Mapping[str, str] | None = None) -> None:  # fmt: skip
        self.settings = settings
        self.path = settings.path(environ)
        self.car = car_fingerprint(vehicle, method)
        self.method = method
        self.saves = 0
        self.save_errors = 0
        self.set_aside = 0  # bad files renamed aside
        self.ignored = 0  # sound files not for now (another car's, too old)
        self.dropped = 0  # restored, then contradicted by the drive (estimation.prior_check)
        self.on_dropped: Callable[[], None] | None = None  # e.g. a metric's inc
        self._warned_save = False

    @staticmethod
    def learns(estimator: Any) -> bool:
        """Does the estimator's method have anything to keep?"""
        m = getattr(estimator, "method", None)
        return callable(getattr(m, "learned", None)) and callable(getattr(m, "restore", None))

    def inspect(self, now_unix_s: float) -> tuple[str, LearnedState | None, str]:
        """What a start would do with the file, reading only: (verdict, state, reason);
        verdict is "none" (no file, or no path), "restore", "ignore" or "set aside"."""
        path = self.path
        if path is None:
            return "none", None, "not kept (no state.file and no $STATE_DIRECTORY)"
        try:
            raw = read_regular(path, MAX_BYTES)  # a FIFO or device: refused, never opened
        except FileNotFoundError:
            return "none", None, "no file yet"
        except OSError as exc:
            return "set aside", None, describe(exc)
        try:
            state = LearnedState.from_json(raw.decode("utf-8"))
        except (BadStateFile, UnicodeDecodeError) as exc:
            return "set aside", None, str(exc)
        if state.car != self.car or state.method != self.method:
            return (
                "ignore",
                state,
                (
                    f"it is another car's or method's (saved for {state.method!r}, car "
                    f"{state.car[:8]}; this is {self.method!r}, car {self.car[:8]})"
                ),
            )
        age = now_unix_s - state.saved_unix_s
        if age < 0.0:
            return "ignore", state, f"saved {-age:.0f} s in the future (clock stepped back?)"
        if age > self.settings.max_age_s:
            return "ignore", state, f"{age / 86400.0:.1f} days old"
        return "restore", state, f"saved {age:.0f} s ago"

    def load(self, now_unix_s: float) -> tuple[dict[str, float], bool] | None:
        """(values, reset_load) from the file, or None (no file, or ignored or set aside
        with one warning).

        reset_load: the daemon was away longer than resume_within_s, so the load and the
        bias may have changed."""
        path = self.path
        verdict, state, reason = self.inspect(now_unix_s)
        if verdict == "none":
            if path is not None:
                log.info("no learned state at %s yet: starting from the config's priors", path)
            return None
        if verdict == "set aside":
            assert path is not None
            self._set_aside(path, reason, now_unix_s)
            return None
        if verdict == "ignore" or state is None:
            self.ignored += 1
            log.warning("learned state %s ignored: %s", path, reason)
            return None
        age = now_unix_s - state.saved_unix_s
        reset = age > self.settings.resume_within_s
        log.info(
            "learned state restored from %s (saved %.0f s ago%s)", path, age,
            "; load and bias re-opened" if reset else "",
        )  # fmt: skip
        return state.values, reset

    def _set_aside(self, path: Path, reason: str, now_unix_s: float) -> None:
        """Rename a bad file out of the way (one warning); the oldest aside go."""
        self.set_aside += 1
        stamp = dt.datetime.fromtimestamp(now_unix_s, dt.UTC).strftime("%Y%m%dT%H%M%SZ")
        aside = path.with_name(f"{path.name}.bad-{stamp}")
        try:
            os.replace(path, aside)  # renames the entry: a FIFO or a link, never opened
        except OSError as exc:
            log.warning(
                "learned state %s ignored (%s), and it cannot be set aside: %s; starting "
                "from the config's priors",
                path, reason, describe(exc),
            )  # fmt: skip
            return
        log.warning(
            "learned state %s is bad (%s): set aside as %s; starting from the config's priors",
            path, reason, aside.name,
        )  # fmt: skip
        old = sorted(path.parent.glob(f"{path.name}.bad-*"))
        for extra in old[:-KEEP_BAD]:
            with contextlib.suppress(OSError):
                extra.unlink()

    def restore(self, estimator: Any, now_unix_s: float) -> bool:
        """Load the file into the estimator's method; True if something was restored."""
        if not self.learns(estimator):
            return False
        got = self.load(now_unix_s)
        if got is None:
            return False
        values, reset = got
        check = PriorCheckSettings(self.settings.check_s, self.settings.check_sigmas)
        restore_checked(estimator, values, reset_load=reset, settings=check,
                        on_drop=self._dropped)  # fmt: skip
        return True

    def _dropped(self, reason: str) -> None:
        """The drive contradicted the restored state: one warning, counted."""
        self.dropped += 1
        log.warning(
            "learned state from %s dropped: %s; carrying on from the config's priors and "
            "this drive", self.path, reason,
        )  # fmt: skip
        if self.on_dropped is not None:
            self.on_dropped()

    def save(self, estimator: Any, now_unix_s: float) -> bool:
        """Write the estimator's learned values; a failure is logged (once) and counted."""
        if self.path is None or not self.learns(estimator):
            return False
        state = LearnedState(self.car, self.method, now_unix_s, dict(estimator.method.learned()))
        try:
            _write_atomic(self.path, state.to_json())
        except OSError as exc:
            self.save_errors += 1
            if not self._warned_save:
                log.warning("cannot save the learned state to %s: %s", self.path, exc)
                self._warned_save = True
            return False
        self.saves += 1
        return True
