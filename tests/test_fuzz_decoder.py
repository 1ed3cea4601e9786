"""Fuzzing the frame decoder: arbitrary frames in, never an exception, never NaN/inf out.

Frames are arbitrary IDs (biased to the mapped ones and their neighbours), payloads of
any length 0-64, timestamps that may be NaN, infinite or go backwards, and sequences of
them through one decoder, so the integrity state machine (counters, learning, resync)
is driven too. Budget: tests/fuzzing.py (CI small; 100,000 per target in
benchmarks/fuzz_targets.py).
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from fuzzing import FUZZ
from hypothesis import given
from hypothesis import strategies as st

from gradientd.can.codec import MAX_UNKNOWN_KEYS, REASONS, FrameDecoder
from gradientd.config import load_config
from gradientd.samples import Sample

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "jaguar-xkr.yaml"
_config = load_config(CONFIG)
MAPPED = sorted(m.frame_id for m in _config.signals.messages.values())
MAPPED_SIGNALS = _config.signals.mapped


def _decoder(integrity: str) -> FrameDecoder:
    return FrameDecoder(_config.can.db, _config.signals, integrity=integrity)


frame_ids = st.one_of(
    st.sampled_from(MAPPED),
    st.sampled_from(MAPPED).map(lambda i: i ^ 1),
    st.integers(0, 0x7FF),
    st.integers(0, 0x1FFFFFFF),
    st.integers(-(2**40), 2**40),  # not even a CAN ID
)
payloads = st.one_of(
    st.binary(min_size=0, max_size=64),
    st.binary(min_size=8, max_size=8),
    st.binary(min_size=4, max_size=4),
)
times = st.one_of(
    st.floats(0.0, 1e6, allow_nan=False),
    st.floats(allow_nan=True, allow_infinity=True),
)
frames = st.tuples(frame_ids, payloads, times, st.booleans())


def _check(decoder: FrameDecoder, frame: tuple[int, bytes, float, bool]) -> None:
    fid, data, t_s, ext = frame
    before = decoder.rejected_total
    out = decoder.decode(fid, data, t_s, ext)
    assert isinstance(out, list)
    for sample in out:
        assert isinstance(sample, Sample)
        assert sample.signal in MAPPED_SIGNALS
        assert math.isfinite(sample.value), sample
        assert sample.t_s == t_s and math.isfinite(sample.t_s)
    # a frame is either used or counted as rejected once (or carries only an ignored
    # gear code), never both, never twice
    rejected = decoder.rejected_total - before
    assert rejected in (0, 1)
    assert not (out and rejected)


@FUZZ
@given(frame=frames, integrity=st.sampled_from(["strict", "lenient"]))
def test_fuzz_one_frame(frame, integrity):
    _check(_decoder(integrity), frame)


@FUZZ
@given(
    seq=st.lists(frames, min_size=1, max_size=60),
    integrity=st.sampled_from(["strict", "lenient"]),
)
def test_fuzz_frame_sequences(seq, integrity):
    decoder = _decoder(integrity)
    for frame in seq:
        _check(decoder, frame)
    assert {reason for _, reason in decoder.rejects} <= set(REASONS)
    # the unknown-ID labels stay bounded whatever the bus sends
    labels = {m for m, r in decoder.rejects if r == "unknown_id"}
    assert len(labels) <= MAX_UNKNOWN_KEYS + 1


@FUZZ
@given(
    fid=st.sampled_from(MAPPED),
    data=st.binary(min_size=0, max_size=64),
    t_s=times,
    ext=st.booleans(),
    bad=st.sampled_from(
        [None, 0, -1, 1.5, "x", b"\x00" * 8, bytearray(8), memoryview(b"\x00" * 8), [0] * 8]
    ),
)
def test_fuzz_wrong_types_never_raise(fid, data, t_s, ext, bad):
    decoder = _decoder("strict")
    for args in ((fid, bad, t_s, ext), (bad, data, t_s, ext), (fid, data, bad, ext)):
        out = decoder.decode(*args)  # type: ignore[arg-type]
        assert isinstance(out, list)
        assert all(math.isfinite(s.value) for s in out)
