"""Fuzzing the estimators: arbitrary sample sequences in, no exception, no NaN/inf out.

Sequences mix plausible driving (so estimates really are computed, and valid ones
happen) with arbitrary signals, values (NaN, inf, huge, negative), times (NaN, inf,
backwards, repeated) and wrong types. For both methods (paper, robust): push() and
current() never raise, every Estimate is finite with a real Status, valid implies
|grade| within the envelope, never valid below the speed gate or in gear 7; the batch
twin never raises either and agrees with streaming on well-ordered input.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from fuzzing import FUZZ
from hypothesis import given
from hypothesis import strategies as st

from gradientd.config import load_config, parse_config
from gradientd.estimation import estimate_batch, make_estimator
from gradientd.samples import POSITION_SIGNALS, Estimate, Sample, Signal, Status

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "jaguar-xkr.yaml"
_paper = load_config(CONFIG)
_robust = parse_config(
    CONFIG.read_text().replace("method: mangan2007", "method: robust", 1), CONFIG
)
assert _robust.estimator.method == "robust"
METHODS = {"mangan2007": _paper, "robust": _robust}
GATE = _paper.estimator.speed_gate_mps
MAX_GRADE = _paper.estimator.envelope.max_abs_grade_deg

wild_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1e4, 1e4),
    st.integers(-8, 16).map(float),
)
plausible = {
    Signal.VEHICLE_SPEED: st.floats(0.0, 45.0),
    Signal.ENGINE_TORQUE: st.floats(-200.0, 600.0),
    Signal.ENGINE_SPEED: st.floats(600.0, 6500.0),
    Signal.TURBINE_SPEED: st.floats(0.0, 6500.0),
    Signal.TC_SLIP: st.floats(-500.0, 2000.0),
    Signal.GEAR: st.integers(0, 7).map(float),
    Signal.BRAKE_PRESSURE: st.floats(0.0, 60.0),
    Signal.INCLINOMETER: st.floats(-20.0, 20.0),
}


SIGNALS = list(Signal)
CRUISE = {  # a coherent 4th-gear cruise, so the valid path is exercised too
    Signal.VEHICLE_SPEED: (20.0, 0.5),
    Signal.ENGINE_TORQUE: (150.0, 30.0),
    Signal.ENGINE_SPEED: (2000.0, 20.0),
    Signal.TURBINE_SPEED: (1990.0, 20.0),
    Signal.GEAR: (4.0, 0.0),
    Signal.BRAKE_PRESSURE: (0.0, 0.0),
    Signal.INCLINOMETER: (1.0, 0.5),
}
WILD = np.array([np.nan, np.inf, -np.inf, 1e300, -1e300, -1.0, 0.0, 7.0, 6.0, 7.5, 1e4, -5e3])


def _generate(seed: int, n: int, p_wild: float, p_time: float, t0: float) -> list[Sample]:
    """A seeded pseudo-random sequence of about n samples: a cruise (every input each
    10 ms, speed a smooth random walk) with wild values (NaN, inf, huge, odd gear codes),
    wild times (NaN, backwards, jumps) and stray signals mixed in."""
    rng = np.random.default_rng(seed)
    out: list[Sample] = []
    t = t0
    v = 20.0
    while len(out) < n:
        t += float(rng.choice([0.01, 0.0, 0.2, 1.5], p=[0.97, 0.01, 0.015, 0.005]))
        v = max(0.0, v + 0.01 * float(rng.standard_normal()))
        for signal, (mean, sd) in CRUISE.items():
            t_s = t
            if rng.random() < p_time:
                t_s = float(rng.choice([np.nan, np.inf, -np.inf, t - 10.0, t - 0.01, t + 1e6]))
            value = (
                v if signal is Signal.VEHICLE_SPEED else mean + sd * float(rng.standard_normal())
            )
            if rng.random() < p_wild:
                value = float(rng.choice(WILD))
            out.append(Sample(t_s, signal, value))
        if rng.random() < 0.05:
            signal = SIGNALS[int(rng.integers(len(SIGNALS)))]
            out.append(Sample(t, signal, float(rng.uniform(-100.0, 6000.0))))
    return out[:n]


short_sequences = st.lists(
    st.builds(
        Sample,
        st.floats(allow_nan=True, allow_infinity=True),
        st.sampled_from(SIGNALS),
        st.one_of(wild_values, *plausible.values()),
    ),
    max_size=12,
)
long_sequences = st.builds(
    _generate,
    st.integers(0, 2**32 - 1),
    st.integers(1, 600),
    st.sampled_from([0.0, 0.002, 0.02, 0.2]),
    st.sampled_from([0.0, 0.002, 0.02, 0.2]),
    st.floats(0.0, 1e6),
)
# hypothesis' own search on short sequences, seeded numpy generation for long ones
# (element-wise generation of hundreds of samples would cost more than running them)
sample_sequences = st.one_of(short_sequences, long_sequences)


def _finite(est: Estimate) -> None:
    assert isinstance(est, Estimate)
    assert isinstance(est.status, Status)
    for f in dataclasses.fields(Estimate):
        value = getattr(est, f.name)
        if isinstance(value, float):
            assert math.isfinite(value), (f.name, est)
    assert est.valid == (est.status is Status.VALID)
    if est.valid:
        assert abs(est.grade_deg) <= MAX_GRADE + 1e-9
        assert est.speed_mps >= GATE
    else:
        assert est.grade_deg == 0.0


@FUZZ
@given(samples=sample_sequences, method=st.sampled_from(list(METHODS)))
def test_fuzz_streaming_never_raises_never_nonfinite(samples, method):
    config = METHODS[method]
    est = make_estimator(config.vehicle, config.estimator)
    gear = None
    for s in samples:
        out = est.push(s)
        if s.signal is Signal.GEAR and math.isfinite(s.value) and math.isfinite(s.t_s):
            gear = s.value
        if out is not None:
            _finite(out)
            if gear == 7.0 and out.valid:
                raise AssertionError(f"valid estimate during a shift: {out}")
        _finite(est.current(s.t_s if math.isfinite(s.t_s) else 0.0))
    for t in (math.nan, math.inf, -math.inf, 0.0, 1e12):
        # a non-finite query time never comes back out, before or after a speed sample
        _finite(est.current(t))


@pytest.mark.slow
@FUZZ
@given(
    samples=sample_sequences,
    junk=st.lists(
        st.one_of(
            st.builds(Sample, st.just(1.0), st.text(max_size=5), st.floats()),
            st.builds(Sample, st.just(1.0), st.sampled_from(list(Signal)), st.none()),
            st.builds(Sample, st.none(), st.sampled_from(list(Signal)), st.just(1.0)),
        ),
        max_size=5,
    ),
)
def test_fuzz_wrong_types_are_ignored_not_raised(samples, junk):
    est = make_estimator(_paper.vehicle, _paper.estimator)
    for s in [*junk, *samples, *junk]:
        out = est.push(s)  # type: ignore[arg-type]
        if out is not None:
            _finite(out)
    # position signals are taken and ignored without being counted (POSITION_SIGNALS)
    counted = [j for j in junk if j.signal not in POSITION_SIGNALS]
    assert est.ignored_samples >= len(counted) * 2


@FUZZ
@given(samples=sample_sequences)
def test_fuzz_batch_never_raises_and_agrees_on_ordered_input(samples):
    res = estimate_batch(samples, _paper.vehicle, _paper.estimator)
    assert np.all(np.isfinite(res.grade_deg)) and np.all(np.isfinite(res.speed_mps))
    assert np.all(np.isfinite(res.accel_measured_mps2))
    assert np.all(np.isfinite(res.accel_flat_mps2))
    assert set(np.unique(res.status)) <= {int(s) for s in Status}
    # streaming on the same samples: the same rows (the documented batch/streaming twin)
    est = make_estimator(_paper.vehicle, _paper.estimator)
    rows = [e for s in samples if (e := est.push(s)) is not None]
    assert len(rows) == len(res)
    for k, e in enumerate(rows):
        assert int(e.status) == int(res.status[k]), (k, e, res.status[k])
        assert abs(e.grade_deg - float(res.grade_deg[k])) <= 1e-9
