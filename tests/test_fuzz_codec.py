"""Fuzzing the codec's encoders: arbitrary estimates and physical values in, a well-formed
frame out, every time.

The output frame must always decode (with cantools, the reference) to finite values in
the DBC's ranges, carry a valid checksum and counter, say VALID only with a finite,
in-range gradient, and never raise, whatever the Estimate holds (NaN, inf, huge, wrong
types). MessagePacker, which also writes simulated drives, is fuzzed the same way and
read back through FrameDecoder.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from fuzzing import FUZZ
from hypothesis import given
from hypothesis import strategies as st

from gradientd.can.codec import FrameDecoder, MessagePacker, OutputEncoder, checksum
from gradientd.config import load_config
from gradientd.samples import Estimate, Signal, Status

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "jaguar-xkr.yaml"
_config = load_config(CONFIG)
DB = _config.can.db
OUT = DB.get_message_by_name("GRADIENTD_OUTPUT")
STATUS_CODES = {int(s) for s in Status}

anything = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(2**70), 2**70),
    st.none(),
    st.text(max_size=3),
    st.booleans(),
)
estimates = st.builds(
    Estimate,
    t_s=st.floats(allow_nan=True, allow_infinity=True),
    grade_deg=anything,
    valid=st.one_of(st.booleans(), anything),
    status=st.one_of(st.sampled_from(list(Status)), st.integers(-(2**40), 2**40), anything),
    speed_mps=anything,
    accel_measured_mps2=anything,
    accel_flat_mps2=anything,
    grade_std_deg=anything,
    mass_kg=anything,
    stale_signal=st.one_of(st.none(), st.sampled_from(list(Signal))),
)


def _in_range(value: float, sig) -> bool:
    lo = sig.minimum if sig.minimum is not None else -math.inf
    hi = sig.maximum if sig.maximum is not None else math.inf
    return lo - 1e-9 <= value <= hi + 1e-9


@FUZZ
@given(seq=st.lists(estimates, min_size=1, max_size=8))
def test_fuzz_output_encoder(seq):
    enc = OutputEncoder(DB, _config.can)
    for k, est in enumerate(seq):
        data = enc.encode(est)
        assert isinstance(data, bytes) and len(data) == OUT.length
        decoded = OUT.decode(data, decode_choices=False)
        for sig in OUT.signals:
            value = float(decoded[sig.name])
            assert math.isfinite(value) and _in_range(value, sig), (sig.name, value)
        assert int(decoded["GradientStatus"]) in STATUS_CODES
        assert decoded["OutputCounter"] == k % 16
        assert data[7] == checksum(data, 7, OUT.frame_id)
        # VALID only when the estimate really was, with the value it had (to 0.01 deg)
        if decoded["GradientStatus"] == Status.VALID:
            assert est.valid is True or bool(est.valid)
            grade = float(est.grade_deg)
            assert math.isfinite(grade)
            assert abs(decoded["RoadGradient"] - max(-90.0, min(90.0, grade))) <= 0.005 + 1e-9
        else:
            assert decoded["RoadGradient"] == 0.0


MESSAGES = [m for m in DB.messages if m.name != "GRADIENTD_OUTPUT"]


@FUZZ
@given(
    message=st.sampled_from(MESSAGES),
    values=st.dictionaries(
        st.text(max_size=20) | st.sampled_from([s.name for m in MESSAGES for s in m.signals]),
        st.floats(allow_nan=True, allow_infinity=True) | st.integers(-(2**70), 2**70),
        max_size=8,
    ),
    counter=st.one_of(st.none(), st.integers(-(2**40), 2**40)),
)
def test_fuzz_message_packer_reads_back(message, values, counter):
    data = MessagePacker(message).pack(values, counter)
    assert len(data) == message.length
    decoded = message.decode(data, decode_choices=False)
    for sig in message.signals:
        assert _in_range(float(decoded[sig.name]), sig), sig.name
    decoder = FrameDecoder(DB, _config.signals, integrity="lenient")
    sources = {src.signal: src for m in _config.signals.messages.values() if m.name == message.name
               for src in m.sources}  # fmt: skip
    for sample in decoder.decode(message.frame_id, data, 1.0):
        # NaN only where the config's qualifier says the sender flagged the input invalid
        src = sources.get(sample.signal)
        flagged = (src is not None and src.valid_signal is not None
                   and not src.is_valid(float(decoded[src.valid_signal])))  # fmt: skip
        assert math.isfinite(sample.value) or flagged
