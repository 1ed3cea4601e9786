"""Any gearbox (issue #12 item 2): N forward gears, DCT/AMT/manual clutches, CVTs, gear codes.

Synthetic drives made with the estimator's own model (tests/est_synth.py) for a
10-speed automatic, a 7-speed DCT and a CVT; each checks accuracy, the status logic, and
that the numpy batch twin agrees with streaming.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from est_synth import synth_drive, truth_at

from gradientd.calibration.config_text import vehicle_yaml
from gradientd.estimation import estimate_batch, make_estimator
from gradientd.model.params import parse_estimator, parse_vehicle
from gradientd.samples import Gear, Sample, Signal, Status
from gradientd.validate import ConfigError, parse_yaml

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "jaguar-xkr.yaml"
BASIC = frozenset({Signal.VEHICLE_SPEED, Signal.ENGINE_TORQUE, Signal.GEAR, Signal.BRAKE_PRESSURE})
_root = parse_yaml(CONFIG.read_text(), CONFIG)
XKR = parse_vehicle(_root.section("vehicle"))
SETTINGS = dataclasses.replace(
    parse_estimator(_root.section("estimator", None), XKR), mapped_signals=BASIC
)
TEN = (4.70, 2.99, 2.15, 1.77, 1.52, 1.28, 1.00, 0.85, 0.69, 0.64)
SEVEN = (3.50, 2.10, 1.38, 1.03, 0.81, 0.66, 0.55)


def vehicle(ratios, transmission="automatic", **kw):
    n = len(ratios) if transmission != "cvt" else 1
    return dataclasses.replace(
        XKR,
        gear_ratios=ratios,
        transmission=transmission,
        eta_mps2=tuple(0.05 + 0.01 * g for g in range(n)),
        converter=XKR.converter if transmission == "automatic" else None,
        final_drive_ratio=3.15,
        **kw,
    )


def schedule(ratios, top_mps=40.0):
    """Upshift when the engine would pass ~2000 rpm, down below ~1300 rpm."""

    def gear_fn(v: float, g: int) -> int:
        rpm = v / 0.335 * 3.15 * 60 / (2 * math.pi)
        if g < len(ratios) and rpm * ratios[g - 1] > 2000.0:
            return g + 1
        if g > 1 and rpm * ratios[g - 1] < 1300.0:
            return g - 1
        return g

    return gear_fn


def run(samples, v, s):
    est = make_estimator(v, s)
    return [e for x in samples if (e := est.push(x)) is not None]


def check_batch(samples, v, s, out) -> None:
    b = estimate_batch(samples, v, s)
    assert len(b) == len(out)
    np.testing.assert_array_equal(b.status, [int(e.status) for e in out])
    np.testing.assert_allclose(b.grade_deg, [e.grade_deg for e in out], rtol=0, atol=1e-9)
    assert list(b.reason) == [e.reason for e in out]


def accuracy(out, truth):
    t = np.array([e.t_s for e in out])
    valid = np.array([e.valid for e in out])
    err = np.array([e.grade_deg for e in out]) - truth_at(truth, t, "grade_deg")
    return valid.mean(), np.abs(err[valid]).mean()


def ramp(t: float) -> float:
    return min(36.0, 6.0 + 0.25 * t) if t < 150 else max(9.0, 36.0 - 0.3 * (t - 150))


@pytest.mark.slow
@pytest.mark.parametrize("shift_s", [0.3, 0.0])
def test_ten_speed_automatic(shift_s) -> None:
    v = vehicle(TEN)
    d = synth_drive(v, duration_s=240.0, seed=3, v0_mps=6.0, target=ramp,
                    gear_fn=schedule(TEN), shift_s=shift_s)  # fmt: skip
    gears = {int(x.value) for x in d.samples if x.signal is Signal.GEAR}
    assert set(range(2, 11)) <= gears  # every forward gear but the start's driven
    out = run(d.samples, v, SETTINGS)
    coverage, mae = accuracy(out, d.truth)
    assert coverage > 0.7 and mae < 0.15
    assert {e.status for e in out} >= {Status.VALID, Status.SHIFT_IN_PROGRESS}
    check_batch(d.samples, v, SETTINGS, out)


@pytest.mark.slow
def test_gear_change_without_shifting_code_starts_the_holdoff() -> None:
    v = vehicle(TEN)
    d = synth_drive(v, duration_s=200.0, seed=4, v0_mps=6.0, target=ramp,
                    gear_fn=schedule(TEN), shift_s=0.0)  # fmt: skip
    out = run(d.samples, v, SETTINGS)
    gear_t = [(x.t_s, int(x.value)) for x in d.samples if x.signal is Signal.GEAR]
    changes = [t for (t, g), (_, h) in zip(gear_t[1:], gear_t, strict=False) if g != h]
    assert changes and Gear.SHIFTING not in {g for _, g in gear_t}
    for e in out:
        recent = [c for c in changes if c <= e.t_s]
        if recent and e.t_s - recent[-1] < SETTINGS.shift_holdoff_s and e.speed_mps >= 8.0:
            assert e.status is Status.SHIFT_IN_PROGRESS
    # switched off (hold-off 0): the changes are not held off
    off = dataclasses.replace(SETTINGS, shift_holdoff_s=0.0)
    assert Status.SHIFT_IN_PROGRESS not in {e.status for e in run(d.samples, v, off)}


@pytest.mark.slow
@pytest.mark.parametrize("input_speed", [True, False])
def test_dct_clutch_slip_gives_clutch_open(input_speed) -> None:
    v = vehicle(SEVEN, "dct")
    mapped = BASIC | {Signal.ENGINE_SPEED} | ({Signal.TURBINE_SPEED} if input_speed else set())
    s = dataclasses.replace(SETTINGS, mapped_signals=frozenset(mapped))

    def slip(t: float) -> float:  # the clutch slips 400 rpm for 5 s at 100 s
        return 400.0 if 100.0 <= t < 105.0 else 5.0

    d = synth_drive(v, duration_s=200.0, seed=5, v0_mps=6.0, target=ramp, gear_fn=schedule(SEVEN),
                    geared_engine=True, turbine=input_speed, clutch_slip_rpm=slip)  # fmt: skip
    out = run(d.samples, v, s)
    during = [e for e in out if 100.2 <= e.t_s < 105.0 and e.speed_mps >= 8.0]
    assert during and all(e.status in (Status.CLUTCH_OPEN, Status.SHIFT_IN_PROGRESS)
                          for e in during)  # fmt: skip
    assert any(e.status is Status.CLUTCH_OPEN for e in during)
    coverage, mae = accuracy(out, d.truth)
    assert coverage > 0.7 and mae < 0.15
    check_batch(d.samples, v, s, out)
    # a DCT has no converter: mu is 1 whatever the engine and input speeds say
    assert all(e.status is not Status.CLUTCH_OPEN for e in out if e.t_s < 99.0)


def test_dct_without_speeds_is_locked_once_engaged() -> None:
    v = vehicle(SEVEN, "dct")
    d = synth_drive(v, duration_s=120.0, seed=6, v0_mps=6.0, target=ramp, gear_fn=schedule(SEVEN))
    out = run(d.samples, v, SETTINGS)
    assert Status.CLUTCH_OPEN not in {e.status for e in out}
    coverage, mae = accuracy(out, d.truth)
    assert coverage > 0.7 and mae < 0.15


def cvt_ratio(speed: float) -> float:
    return float(np.clip(2.4 - 0.07 * speed, 0.45, 2.4))


@pytest.mark.slow
@pytest.mark.parametrize("source", ["gear_ratio", "input_speed", "engine_speed"])
def test_cvt_ratio_from_signal_or_speeds(source) -> None:
    v = vehicle((), "cvt", cvt_ratio_range=(0.4, 2.5))
    mapped = {
        "gear_ratio": BASIC | {Signal.GEAR_RATIO},
        "input_speed": BASIC | {Signal.TURBINE_SPEED, Signal.ENGINE_SPEED},
        "engine_speed": BASIC | {Signal.ENGINE_SPEED},
    }[source]
    s = dataclasses.replace(SETTINGS, mapped_signals=frozenset(mapped))
    d = synth_drive(v, duration_s=150.0, seed=7, v0_mps=9.0, cvt_ratio=cvt_ratio,
                    gear_fn=lambda speed, g: 1, geared_engine=True, turbine=True)  # fmt: skip
    out = run(d.samples, v, s)
    coverage, mae = accuracy(out, d.truth)
    assert coverage > 0.85 and mae < 0.15
    check_batch(d.samples, v, s, out)
    # a ratio outside cvt_ratio_range is implausible, with the reason
    narrow = vehicle((), "cvt", cvt_ratio_range=(0.4, 0.9))
    bad = run(d.samples, narrow, s)
    slow = [e for e in bad if e.speed_mps >= 8.0 and cvt_ratio(e.speed_mps) > 1.0]
    assert slow and all(not e.valid for e in slow)
    assert any(e.status is Status.IMPLAUSIBLE_INPUT and e.reason == "cvt_ratio" for e in slow)
    check_batch(d.samples, narrow, s, bad)


def test_gear_codes_above_the_cars_gears_are_refused_as_implausible() -> None:
    v = vehicle(SEVEN, "dct")
    est = make_estimator(v, SETTINGS)
    for code in (8.0, 16.0, -3.0):
        est.push(Sample(1.0, Signal.GEAR, code))
    assert est.counts()["implausible"] == 3
    est.push(Sample(1.0, Signal.GEAR, 7.0))
    assert est.counts()["implausible"] == 3


# -- config ------------------------------------------------------------------------

BASE = CONFIG.read_text()


def parse(text: str):
    return parse_vehicle(parse_yaml(text, "x.yaml").section("vehicle"))


def replace_vehicle(**lines: str) -> str:
    text = BASE
    for key, line in lines.items():
        text = "\n".join((line if ln.startswith(f"  {key}:") else ln) for ln in text.split("\n"))
    return text


def test_config_ten_gears_dct_cvt_parse_and_yaml_round_trips() -> None:
    ten = ", ".join(f"{g}: {r}" for g, r in enumerate(TEN, start=1))
    v = parse(replace_vehicle(gear_ratios=f"  gear_ratios: {{{ten}, reverse: 4.87}}"))
    assert v.gear_ratios == TEN and v.forward_gears == 10 and v.eta_mps2[9] == 0.0
    assert v.eta(5) == 0.12 and v.eta(Gear.SHIFTING) == 0.10
    back = parse("vehicle:\n" + vehicle_yaml(v).split("vehicle:\n", 1)[1])
    assert back == v
    dct = BASE.replace("transmission: automatic", "transmission: dct")
    with pytest.raises(ConfigError, match=r"vehicle\.torque_converter: a dct has no torque"):
        parse(dct)
    start = dct.index("  torque_converter:")
    end = dct.index("  # Per-gear offset")
    v = parse(dct[:start] + dct[end:])
    assert v.converter is None and v.transmission == "dct"
    assert parse("vehicle:\n" + vehicle_yaml(v).split("vehicle:\n", 1)[1]) == v
    cvt = replace_vehicle(
        transmission="  transmission: cvt\n  cvt_ratio_range: [0.4, 2.6]",
        gear_ratios="  gear_ratios: {reverse: 2.5}",
        eta_mps2="  eta_mps2: {1: 0.1, reverse: 0.1}",
    )
    v = parse(cvt)
    assert v.forward_gears == 1 and v.cvt_ratio_range == (0.4, 2.6) and v.gear_ratios == ()
    assert parse("vehicle:\n" + vehicle_yaml(v).split("vehicle:\n", 1)[1]) == v


@pytest.mark.parametrize(
    ("lines", "match"),
    [
        ({"eta_mps2": "  eta_mps2: {1: 0.1, 6: 0.1, 7: 0.1}"},
         r"eta_mps2\.6: gear 6 does not exist \(5 forward gears\).*`reverse:` and `shifting:`"),
        ({"gear_ratios": "  gear_ratios: {1: 3.0, 3: 1.0, reverse: 3.0}"},
         r"gear_ratios\.2: forward gears must be 1\.\.2 without a gap"),
        ({"gear_ratios": "  gear_ratios: {17: 3.0, reverse: 3.0}"},
         r"gear_ratios\.17: expected forward gears 1\.\.16"),
        ({"transmission": "  transmission: cvt"}, r"gear_ratios\.1: a cvt's forward ratio is"),
        ({"transmission": "  transmission: dsg"}, r"vehicle\.transmission: expected one of"),
        ({"transmission": "  transmission: automatic\n  cvt_ratio_range: [0.4, 2]"},
         r"cvt_ratio_range: only for transmission: cvt"),
    ],
)  # fmt: skip
def test_config_gearbox_refusals(lines, match) -> None:
    with pytest.raises(ConfigError, match=match):
        parse(replace_vehicle(**lines))


# -- new inputs (seams.md section 1): brake switch, NaN = invalid, position signals ------


def test_brake_switch_only_no_estimate_while_pressed() -> None:
    d = synth_drive(XKR, duration_s=60.0, seed=8, v0_mps=15.0)
    switch = [
        Sample(x.t_s, Signal.BRAKE_SWITCH, float(30.0 <= x.t_s < 33.0 or x.value > 0))
        for x in d.samples
        if x.signal is Signal.BRAKE_PRESSURE
    ]
    samples = sorted(
        [x for x in d.samples if x.signal is not Signal.BRAKE_PRESSURE] + switch,
        key=lambda x: x.t_s,
    )
    mapped = (BASIC - {Signal.BRAKE_PRESSURE}) | {Signal.BRAKE_SWITCH}
    s = dataclasses.replace(SETTINGS, mapped_signals=frozenset(mapped))
    out = run(samples, XKR, s)
    pressed = [e for e in out if 30.05 <= e.t_s < 33.0 and e.speed_mps >= 8.0]
    assert pressed and all(e.status is Status.BRAKE_NO_PRESSURE for e in pressed)
    coverage, mae = accuracy(out, d.truth)  # released: no brake force, as on this drive
    assert coverage > 0.6 and mae < 0.1  # (the controller brakes often on this drive)
    check_batch(samples, XKR, s, out)
    # neither brake input mapped: the pressure is missing
    none = dataclasses.replace(SETTINGS, mapped_signals=BASIC - {Signal.BRAKE_PRESSURE})
    assert run(samples, XKR, none)[-1].stale_signal is Signal.BRAKE_PRESSURE


def test_nan_marks_an_input_invalid_until_its_next_finite_sample() -> None:
    d = synth_drive(XKR, duration_s=60.0, seed=9, v0_mps=15.0)
    samples = [
        Sample(x.t_s, x.signal, math.nan)
        if x.signal is Signal.ENGINE_TORQUE and 20.0 <= x.t_s < 22.0
        else x
        for x in d.samples
    ]
    samples += [Sample(40.005, Signal.VEHICLE_SPEED, math.nan)]
    samples += [Sample(45.0, Signal.LATITUDE, 51.5), Sample(45.0, Signal.GNSS_FIX, 1.0)]
    samples.sort(key=lambda x: x.t_s)
    est = make_estimator(XKR, SETTINGS)
    out = [e for x in samples if x.t_s < 21.0 and (e := est.push(x)) is not None]
    assert est.current(21.0).status is Status.INPUT_INVALID
    out += [e for x in samples if x.t_s >= 21.0 and (e := est.push(x)) is not None]
    bad = [e for e in out if 20.0 < e.t_s < 22.0]
    assert bad and all(
        e.status is Status.INPUT_INVALID and e.stale_signal is Signal.ENGINE_TORQUE for e in bad
    )
    assert any(e.valid for e in out if 23.0 < e.t_s < 25.0)  # recovers after warm-up
    nan_speed = next(e for e in out if e.t_s == 40.005)
    assert nan_speed.status is Status.INPUT_INVALID
    assert nan_speed.stale_signal is Signal.VEHICLE_SPEED
    assert est.counts()["unknown"] == 0  # position signals are taken and ignored
    check_batch(samples, XKR, SETTINGS, out)
