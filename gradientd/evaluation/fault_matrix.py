"""The fault matrix (issue #25 item 4): every fault type x drive x method x config, on the
Sample stream replay and the daemon get, scored against the truth and the clean run.

One *unit* is a drive and a config (with or without its accelerometer's samples); each
method runs it once clean, keeping a copy of its estimator at each fault's onset (the
estimator is pure: a deep copy is the same state), and each fault then runs from that
copy on the faulted samples to the end of the drive: the same rows as a run from t = 0,
at a third of the cost. A learned-state fault is a restart at the onset from a wrong
state file; its reference is the same restart from the state the method really had.

Scoring (`score`), per run, from the onset on:
- wrong-VALID rows: VALID, more than WRONG_DEG from the truth and more than WRONG_DEG from
  the clean run (where the clean run was VALID; else from the truth alone), counted after
  DETECTION_WINDOW_S from the onset, to the end of the drive (a fault's lasting effects,
  e.g. a mass learned from a wrong torque, are the fault's too);
- detection: the first row from the onset that names a suspect or says a fault status
  (IMPLAUSIBLE_INPUT, OUTSIDE_ENVELOPE, INPUT_INVALID, or a status gradientd does not
  have today) the clean run did not say there; `withdrawn`: the first row not VALID where
  the clean run was, for any reason (a unit error reading below the speed gate, a shift
  hold-off the fault lengthened: safe, but nothing was detected);
- the suspect named (most often, from the onset to the fault's end + 1 s) and whether it
  is the injected input;
- for a fault the mapped signals cannot see (fault_types.Seen): the wrong-VALID rows
  whose error is also beyond SIGMA_K x the reported sigma (the uncertainty gradientd gave).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re
import zlib
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gradientd.evaluation.fault_types import (
    FAULT_TYPES,
    Channel,
    FaultType,
    apply_fault,
    fault_window,
    faulty_state,
)
from gradientd.samples import Sample, Signal

__all__ = [
    "CAN_SUBSET",
    "DETECTION_WINDOW_S",
    "METHODS",
    "UNITS",
    "ConfigSpec",
    "DriveSpec",
    "FaultRun",
    "Rows",
    "applicable",
    "brake_switch_variant",
    "inject_samples",
    "run_unit",
    "score",
]

DETECTION_WINDOW_S = 1.0  # the detection window from the onset
WRONG_DEG = 1.0  # "more than 1 deg from the truth and from the clean run"
SIGMA_K = 2.0  # an unobservable fault escapes where its error is beyond 2 sigma (95 %)
METHODS = ("mangan2007", "robust", "fusion")
# the statuses of operating conditions: not VALID, but no input was found wrong
OPERATING = frozenset({
    "VALID", "BELOW_SPEED_GATE", "SHIFT_IN_PROGRESS", "REVERSE_OR_NEUTRAL", "INPUT_STALE",
    "INPUT_MISSING", "WARMING_UP", "BUS_FAULT", "BRAKE_NO_PRESSURE", "CLUTCH_OPEN",
    "NOT_AVAILABLE",
})  # fmt: skip


@dataclass(frozen=True)
class DriveSpec:
    """A simulated drive (gradientd.sim.build_drive)."""

    scenario: str
    car: str = "xkr"
    seed: int = 0
    duration_s: float | None = None

    @property
    def label(self) -> str:
        return self.scenario if self.car == "xkr" else f"{self.car}:{self.scenario}"

    def build(self) -> Any:
        from gradientd.sim import build_drive

        return build_drive(self.scenario, self.seed, self.duration_s, car=self.car)


@dataclass(frozen=True)
class ConfigSpec:
    """A config file, with or without its accelerometer's samples; `variant` names a text
    change (brake_switch: the brake pressure's mapping replaced by the brake switch);
    `faults`: only these fault types (None: every one that applies)."""

    label: str
    path: str  # relative to the repository
    accel: bool
    variant: str = ""
    faults: tuple[str, ...] | None = None


def brake_switch_variant(text: str) -> str:
    """A config whose car gives a brake switch instead of the line pressure (as many do):
    the same DBC message's BrakeSwitch bit."""
    old = "  brake_pressure:\n    message: BRAKE_DATA\n    signal: BrakePressure\n"
    new = "  brake_switch:\n    message: BRAKE_DATA\n    signal: BrakeSwitch\n"
    out, n = re.subn("^" + re.escape(old), new, text, flags=re.M)
    if n != 1:
        raise ValueError("no brake_pressure mapping on BRAKE_DATA.BrakePressure to replace")
    return out


VARIANTS: dict[str, Callable[[str], str]] = {"": lambda text: text,
                                             "brake_switch": brake_switch_variant}  # fmt: skip

_SWITCH = ("brake_switch_stuck_off", "brake_switch_stuck_on")
_XKR = "configs/sim-xkr-calibrated.yaml"
_XKR_FUSION = "configs/sim-xkr-fusion.yaml"
XKR_CONFIGS = (
    ConfigSpec("xkr-cal", _XKR, True),
    ConfigSpec("xkr-cal-noacc", _XKR, False),
    ConfigSpec("xkr-fus", _XKR_FUSION, True),
    ConfigSpec("xkr-fus-noacc", _XKR_FUSION, False),
    ConfigSpec("xkr-switch", _XKR, True, "brake_switch", _SWITCH),
    ConfigSpec("xkr-switch-noacc", _XKR, False, "brake_switch", _SWITCH),
)
XKR_DRIVES = tuple(DriveSpec(s) for s in ("a_road", "urban", "country", "hilly_urban"))
# the other simulated cars on their own calibrated configs (gradientd calibrate)
CAR_UNITS = tuple(
    (DriveSpec(scenario, car), ConfigSpec(f"{label}{suffix}", path, accel))
    for scenario, car, label, path in (
        ("country", "civic_cvt", "civic", "configs/sim-civic-cvt.yaml"),
        ("hilly_urban", "golf_dsg", "golf", "configs/sim-golf-dsg.yaml"),
        ("a_road", "bmw_330i", "bmw", "configs/sim-bmw330i.yaml"),
    )
    for suffix, accel in (("", True), ("-noacc", False))
)
UNITS: tuple[tuple[DriveSpec, ConfigSpec], ...] = (
    *((d, c) for d in XKR_DRIVES for c in XKR_CONFIGS),
    *CAR_UNITS,
)
# Through CAN frames too (gradientd.evaluation.fault_can): (drive, config, its own method,
# faults). The config's own method: a method override would need its options block too.
CAN_SUBSET: tuple[tuple[DriveSpec, ConfigSpec, str, tuple[str, ...]], ...] = (
    (DriveSpec("a_road"), ConfigSpec("xkr-fus", _XKR_FUSION, True), "fusion",
     ("accel_stuck_20", "accel_garbage_valid", "accel_offset_0.5", "accel_sign_flip",
      "speed_kmh_as_mph", "brake_stuck_15bar", "torque_sign_flip", "wheel_zero")),
    (DriveSpec("a_road"), ConfigSpec("xkr-cal-noacc", _XKR, False), "mangan2007",
     ("brake_stuck_15bar", "torque_sign_flip", "gear_up", "engine_speed_x2")),
    (DriveSpec("country", "civic_cvt"), ConfigSpec("civic", "configs/sim-civic-cvt.yaml", True),
     "robust", ("cvt_ratio_x2", "brake_zero")),
)  # fmt: skip


# The other car of `state_other_car`: the same model with the same config, 250 kg more,
# its accelerometer mounted and biased otherwise; its state is what the method learned
# over a drive of its own.
@dataclass(frozen=True)
class Donor:
    scenario: str = "country"
    seed: int = 101
    mass_offset_kg: float = 250.0
    accel_mount_deg: float = -0.5
    accel_bias_mps2: float = -0.12


DONOR = Donor()


# ------------------------------------------------------------------ rows and scores


@dataclass(frozen=True)
class Rows:
    """The estimates of one run, as arrays."""

    t_s: np.ndarray
    grade_deg: np.ndarray
    valid: np.ndarray
    std_deg: np.ndarray  # NaN where unknown (a CAN-path CSV without it)
    status: np.ndarray  # str
    suspect: np.ndarray  # str, "" where none

    @classmethod
    def from_estimates(cls, estimates: Sequence[Any]) -> Rows:
        sus = [getattr(e, "suspect", None) for e in estimates]  # issue #25's Estimate.suspect
        return cls(
            np.array([e.t_s for e in estimates], float),
            np.array([e.grade_deg for e in estimates], float),
            np.array([bool(e.valid) for e in estimates], bool),
            np.array([e.grade_std_deg for e in estimates], float),
            np.array([e.status.name for e in estimates], dtype=object),
            np.array(["" if s is None else str(getattr(s, "value", s)) for s in sus], object),
        )

    def since(self, t_s: float) -> Rows:
        k = int(np.searchsorted(self.t_s, t_s, side="left"))
        return Rows(*(getattr(self, f.name)[k:] for f in dataclasses.fields(self)))


@dataclass(frozen=True)
class FaultRun:
    """One fault on one drive, config and method: what the output did about it."""

    drive: str
    config: str
    method: str
    fault: str
    path: str  # "samples" or "can"
    observable: bool
    onset_s: float
    end_s: float
    valid_after: int  # VALID rows after the detection window
    clean_valid_after: int  # the clean run's, over the same rows
    wrong_valid: int
    max_wrong_deg: float
    beyond_sigma: int  # wrong-VALID rows also beyond SIGMA_K x the reported sigma
    detect_s: float | None  # from the onset; None: never
    detect_status: str  # what the first detected row said ("suspect SIGNAL" or a status)
    withdrawn_s: float | None  # first not VALID where the clean run was; None: never
    suspect: str  # named most often ("" none)
    suspect_ok: bool | None  # the injected input? None: not detected, or nothing to name
    max_dev_deg: float  # largest |faulty - clean| where both were VALID (0: inert)
    restored: bool | None = None  # learned-state faults: the wrong state was taken

    @property
    def escaped(self) -> bool:
        """An observable fault with wrong-VALID rows after the detection window."""
        return self.observable and self.wrong_valid > 0

    @property
    def beyond(self) -> bool:
        """An unobservable fault whose error went beyond the reported uncertainty."""
        return (not self.observable) and self.beyond_sigma > 0


def score(rows: Rows, clean: Rows, truth_t: np.ndarray, truth_grade: np.ndarray,
          fault: FaultType, onset_s: float, end_s: float, observable: bool,
          **ids: Any) -> FaultRun:  # fmt: skip
    """Score a run from the onset on against the truth and the clean run (module doc)."""
    r, c = rows.since(onset_s), clean.since(onset_s)
    if c.t_s.size:
        k = np.clip(np.searchsorted(c.t_s, r.t_s), 0, c.t_s.size - 1)
        left = np.clip(k - 1, 0, c.t_s.size - 1)
        k = np.where(np.abs(c.t_s[left] - r.t_s) < np.abs(c.t_s[k] - r.t_s), left, k)
        c_grade, c_valid, c_status = c.grade_deg[k], c.valid[k], c.status[k]
    else:
        c_grade, c_valid = np.zeros(r.t_s.size), np.zeros(r.t_s.size, bool)
        c_status = np.full(r.t_s.size, "", object)
    truth = np.interp(r.t_s, truth_t, truth_grade)
    err = np.abs(r.grade_deg - truth)
    caused = np.where(c_valid, np.abs(r.grade_deg - c_grade), err)
    after = r.t_s >= onset_s + DETECTION_WINDOW_S
    wrong = after & r.valid & (err > WRONG_DEG) & (caused > WRONG_DEG)
    std = np.where(np.isfinite(r.std_deg), r.std_deg, 0.0)
    beyond = wrong & (err > SIGMA_K * std)
    named = r.suspect != ""
    says = np.array([x not in OPERATING for x in r.status.tolist()], bool)
    det = np.flatnonzero(named | (says & (r.status != c_status)))
    detect_s = float(r.t_s[det[0]] - onset_s) if det.size else None
    gone = np.flatnonzero(~r.valid & c_valid)
    withdrawn_s = float(r.t_s[gone[0]] - onset_s) if gone.size else None
    first = ""
    if det.size:
        i = det[0]
        first = f"suspect {r.suspect[i]}" if r.suspect[i] else str(r.status[i])
    span = named & (r.t_s < end_s + 1.0)
    suspect = Counter(r.suspect[span].tolist()).most_common(1)[0][0] if span.any() else ""
    expected = {s.value for s in fault.suspects}
    suspect_ok = None if detect_s is None or not expected else suspect in expected
    both = r.valid & c_valid
    return FaultRun(
        fault=fault.name,
        observable=observable,
        onset_s=onset_s,
        end_s=end_s,
        valid_after=int(np.sum(after & r.valid)),
        clean_valid_after=int(np.sum(after & c_valid)),
        wrong_valid=int(wrong.sum()),
        max_wrong_deg=float(err[wrong].max()) if wrong.any() else 0.0,
        beyond_sigma=int(beyond.sum()),
        detect_s=detect_s,
        detect_status=first,
        withdrawn_s=withdrawn_s,
        suspect=suspect,
        suspect_ok=suspect_ok,
        max_dev_deg=float(np.abs(r.grade_deg - c_grade)[both].max()) if both.any() else 0.0,
        **ids,
    )


# ------------------------------------------------------------------ injection


def _channels(samples: Sequence[Sample]) -> dict[Signal, tuple[np.ndarray, Channel]]:
    """Per signal: the positions of its samples in the stream and their arrays."""
    pos: dict[Signal, list[int]] = {}
    for i, s in enumerate(samples):
        pos.setdefault(s.signal, []).append(i)
    out = {}
    for signal, idx in pos.items():
        ss = [samples[i] for i in idx]
        wheels = None
        if ss[0].values and all(len(s.values) == len(ss[0].values) for s in ss):
            wheels = np.array([s.values for s in ss], float)
        t = np.array([s.t_s for s in ss], float)
        out[signal] = (np.array(idx), Channel(t, np.array([s.value for s in ss], float), wheels))
    return out


def signal_bounds(config: Any, signal: Signal) -> tuple[float, float]:
    """The range (estimator units) the DBC signal an input is read from can carry."""
    for name, mm in config.signals.messages.items():
        for src in mm.sources:
            if src.signal is not signal or src.gear_codes is not None or src.scale_by:
                continue
            sig = config.can.db.get_message_by_name(name).get_signal_by_name(src.dbc_signals[0])
            if sig.minimum is None or sig.maximum is None:
                return (-math.inf, math.inf)
            lo, hi = sorted((sig.minimum * src.scale + src.offset,
                             sig.maximum * src.scale + src.offset))  # fmt: skip
            return (-hi, hi) if src.sign_signal else (lo, hi)
    return (-math.inf, math.inf)


def fault_seed(fault: str, drive: str) -> int:
    """The noise of a fault: seeded by its name and the drive (the same every run)."""
    return zlib.crc32(f"{fault}@{drive}".encode())


def _differs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return ~((a == b) | (np.isnan(a) & np.isnan(b)))


def inject_samples(samples: Sequence[Sample], fault: FaultType, onset_s: float, end_s: float,
                   *, n_gears: int, bounds: tuple[float, float] = (-math.inf, math.inf),
                   seed: int = 0,
                   channels: Mapping[Signal, tuple[np.ndarray, Channel]] | None = None,
                   ) -> list[Sample]:  # fmt: skip
    """The stream with `fault` applied to its target's samples in [onset_s, end_s)."""
    assert fault.target is not None
    chans = channels if channels is not None else _channels(samples)
    if fault.target not in chans:
        return list(samples)
    idx, ch = chans[fault.target]
    new = apply_fault(fault, ch, onset_s, end_s, seed=seed, n_gears=n_gears, bounds=bounds)
    out = list(samples)
    diff = _differs(new.value, ch.value)
    if new.wheels is not None and ch.wheels is not None:
        diff |= np.any(_differs(new.wheels, ch.wheels), axis=1)
    for j in np.flatnonzero(diff):
        s = out[idx[j]]
        values = tuple(new.wheels[j].tolist()) if new.wheels is not None else s.values
        out[idx[j]] = Sample(s.t_s, s.signal, float(new.value[j]), values)
    return out


# ------------------------------------------------------------------ running


def settings_for(config: Any, method: str) -> Any:
    """The config's estimator settings for `method` (its options only where it is the
    config's own method: another method runs on its defaults)."""
    st = config.estimator
    return dataclasses.replace(st, method=method,
                               options=st.options if st.method == method else None)  # fmt: skip


def _push(est: Any, samples: Sequence[Sample]) -> list[Any]:
    out = []
    for s in samples:
        e = est.push(s)
        if e is not None:
            out.append(e)
    return out


def _clean_run(est: Any, samples: Sequence[Sample], at: Sequence[int]
               ) -> tuple[Rows, dict[int, Any]]:  # fmt: skip
    """The clean run, with a copy of the estimator before each sample index in `at`."""
    snaps: dict[int, Any] = {}
    out: list[Any] = []
    stops = sorted(set(at))
    k = 0
    for i, s in enumerate(samples):
        while k < len(stops) and stops[k] == i:
            snaps[i] = copy.deepcopy(est)
            k += 1
        e = est.push(s)
        if e is not None:
            out.append(e)
    return Rows.from_estimates(out), snaps


def learns(est: Any) -> bool:
    m = getattr(est, "method", None)
    return callable(getattr(m, "learned", None)) and callable(getattr(m, "restore", None))


Restore = Callable[[Any, Mapping[str, float], Any, str], bool]


def restore_direct(est: Any, values: Mapping[str, float], config: Any, method: str) -> bool:
    """Hand a state straight to the method (what the daemon does once its checks passed)."""
    est.method.restore(dict(values), reset_load=False)  # saved seconds ago: all of it
    return True


def applicable(fault: FaultType, spec: ConfigSpec, est: Any,
               chans: Mapping[Signal, tuple[np.ndarray, Channel]]) -> bool:  # fmt: skip
    """Does the fault exist for this config and method (its input mapped and present, the
    method learning what a state fault corrupts)?"""
    if spec.faults is not None and fault.name not in spec.faults:
        return False
    if fault.observability(spec.accel) is None:
        return False
    if fault.target is None:
        if not learns(est):
            return False
        return fault.kind != "state_offset" or "accel_offset_mps2" in est.method.learned()
    if fault.target not in chans:
        return False
    return not fault.needs_wheels or chans[fault.target][1].wheels is not None


def run_unit(drive_spec: DriveSpec, spec: ConfigSpec, config: Any,
             methods: Sequence[str] = METHODS, faults: Sequence[str] | None = None, *,
             restore: Restore = restore_direct, drive: Any = None) -> list[FaultRun]:  # fmt: skip
    """Every applicable fault of `faults` (default all) on one drive and config, for each
    method, on the Sample stream."""
    from gradientd.estimation import make_estimator

    drive = drive if drive is not None else drive_spec.build()
    samples = config.signals.samples_from_drive(drive)
    if not spec.accel:
        samples = [s for s in samples if s.signal is not Signal.LONGITUDINAL_ACCEL]
    chans = _channels(samples)
    tt, tg = drive.truth.t_s, drive.truth.grade_deg
    times = np.array([s.t_s for s in samples])
    types = [FAULT_TYPES[n] for n in (faults if faults is not None else FAULT_TYPES)]
    windows = {f.name: fault_window(f, tt, drive.truth.speed_mps) for f in types}
    start = {n: int(np.searchsorted(times, w[0], side="left")) for n, w in windows.items()}
    n_gears = config.vehicle.forward_gears
    out: list[FaultRun] = []
    for method in methods:
        settings = settings_for(config, method)
        fresh = make_estimator(config.vehicle, settings)
        todo = [f for f in types if applicable(f, spec, fresh, chans)]
        if not todo:
            continue
        clean, snaps = _clean_run(make_estimator(config.vehicle, settings), samples,
                                  [start[f.name] for f in todo])  # fmt: skip
        restarts: dict[int, Rows] = {}
        donor: dict[str, float] | None = None
        for f in todo:
            onset, end = windows[f.name]
            i0 = start[f.name]
            seen = f.observability(spec.accel)
            assert seen is not None
            ids = {"drive": drive_spec.label, "config": spec.label, "method": method,
                   "path": "samples"}  # fmt: skip
            if f.target is None:
                learned = snaps[i0].method.learned()
                if f.kind == "state_other_car" and donor is None:
                    donor = _donor_state(drive_spec, spec, config, settings)
                bad = faulty_state(f, learned, fresh=fresh.method.learned(), donor=donor)
                if i0 not in restarts:
                    est = make_estimator(config.vehicle, settings)
                    restore(est, learned, config, method)
                    restarts[i0] = Rows.from_estimates(_push(est, samples[i0:]))
                est = make_estimator(config.vehicle, settings)
                took = restore(est, bad, config, method)
                rows = Rows.from_estimates(_push(est, samples[i0:]))
                out.append(score(rows, restarts[i0], tt, tg, f, onset, end, seen.observable,
                                 restored=took, **ids))  # fmt: skip
                continue
            faulty = inject_samples(samples, f, onset, end, n_gears=n_gears,
                                    bounds=signal_bounds(config, f.target),
                                    seed=fault_seed(f.name, drive_spec.label),
                                    channels=chans)  # fmt: skip
            est = copy.deepcopy(snaps[i0])
            rows = Rows.from_estimates(_push(est, faulty[i0:]))
            out.append(score(rows, clean, tt, tg, f, onset, end, seen.observable, **ids))
    return out


def _donor_state(drive_spec: DriveSpec, spec: ConfigSpec, config: Any,
                 settings: Any) -> dict[str, float]:  # fmt: skip
    """What the method learned on another car of the same model and config (DONOR)."""
    from gradientd.estimation import make_estimator
    from gradientd.sim import build_drive
    from gradientd.sim.scenarios import Variant
    from gradientd.sim.sensors import SensorSpec

    d = DONOR
    drive = build_drive(
        d.scenario,
        d.seed,
        car=drive_spec.car,
        variant=Variant(mass_offset_kg=d.mass_offset_kg),
        sensors=SensorSpec(accel_mount_deg=d.accel_mount_deg, accel_bias_mps2=d.accel_bias_mps2),
    )
    samples = config.signals.samples_from_drive(drive)
    if not spec.accel:
        samples = [s for s in samples if s.signal is not Signal.LONGITUDINAL_ACCEL]
    est = make_estimator(config.vehicle, settings)
    _push(est, samples)
    return dict(est.method.learned())
