"""FrameDecoder and OutputEncoder: bit extraction against cantools, round trips, rejects."""

from __future__ import annotations

import math

import cantools
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from gradientd.can.codec import (
    SUSPECT_CODES,
    SUSPECT_OTHER,
    BitField,
    FrameDecoder,
    MessagePacker,
    OutputEncoder,
    _generic_extractor,
    checksum,
)
from gradientd.samples import Estimate, Signal, Status

FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# -- bit extraction and packing agree with cantools on arbitrary signal layouts ----------


@st.composite
def layouts(draw):
    length = draw(st.integers(1, 64))
    big = draw(st.booleans())
    if big:
        # Motorola: start = MSB; position of that bit from the top of the 64-bit payload
        msb_from_top = draw(st.integers(0, 64 - length))
        start = 8 * (msb_from_top // 8) + 7 - msb_from_top % 8
    else:
        start = draw(st.integers(0, 64 - length))
    signed = length > 1 and draw(st.booleans())
    return start, length, big, signed


def one_signal_db(start: int, length: int, big: bool, signed: bool):
    order = 0 if big else 1
    sign = "-" if signed else "+"
    text = f'VERSION ""\nBO_ 1 M: 8 X\n SG_ s : {start}|{length}@{order}{sign} (1,0) [0|0] "" X\n'
    return cantools.database.load_string(text, "dbc", strict=True)


@FAST
@given(layouts(), st.binary(min_size=8, max_size=8), st.data())
def test_bitfield_matches_cantools(layout, data, draw) -> None:
    db = one_signal_db(*layout)
    message = db.messages[0]
    field = BitField(message.signals[0], 8)
    le, be = int.from_bytes(data, "little"), int.from_bytes(data, "big")
    expected = db.decode_message(1, data, decode_choices=False, scaling=False)["s"]
    assert field.extract(le, be) == expected
    # packing a raw value gives the bytes cantools would encode
    _, length, _, signed = layout
    lo, hi = (-(1 << (length - 1)), (1 << (length - 1)) - 1) if signed else (0, (1 << length) - 1)
    raw = draw.draw(st.integers(lo, hi))
    assert MessagePacker(message).pack({"s": raw}) == message.encode({"s": raw}, scaling=False)


# -- round trips through the example DBC for every mapped signal ---------------------------


def physical_strategy(sig):
    lo = sig.minimum if sig.minimum is not None else sig.offset
    hi = sig.maximum if sig.maximum is not None else sig.offset + sig.scale * (2**sig.length - 1)
    return st.floats(min_value=lo, max_value=hi, allow_nan=False)


@pytest.mark.slow
@FAST
@given(st.data())
def test_mapped_signals_round_trip_to_resolution(jaguar, data) -> None:
    can, smap = jaguar
    db = can.db
    decoder = FrameDecoder(db, smap, integrity="lenient")  # values, not the sequence
    for mm in smap.messages.values():
        message = db.get_message_by_name(mm.name)
        values = {s.name: data.draw(physical_strategy(s), label=s.name) for s in message.signals}
        payload = MessagePacker(message).pack(values, counter=0)
        decoded = decoder.decode_physical(mm.frame_id, payload)
        reference = db.decode_message(mm.frame_id, payload, decode_choices=False)
        for name in mm.dbc_signals:
            sig = message.get_signal_by_name(name)
            assert decoded[name] == pytest.approx(reference[name], abs=1e-9)
            assert abs(decoded[name] - values[name]) <= sig.scale / 2 + 1e-9
        # the samples are the SignalMap's conversion of the decoded physical values
        samples = decoder.decode(mm.frame_id, payload, 100.0 + len(decoder.rejects))
        expected = smap.samples_from_message(mm.name, samples[0].t_s if samples else 0, decoded)
        assert [(s.signal, s.value) for s in samples] == [
            (s.signal, pytest.approx(s.value, rel=1e-12, abs=1e-12, nan_ok=True)) for s in expected
        ]
    assert decoder.rejected_total == 0


@FAST
@given(st.binary(min_size=8, max_size=8))
def test_compiled_extractor_equals_generic_loop(jaguar, payload) -> None:
    can, smap = jaguar
    decoder = FrameDecoder(can.db, smap, integrity="lenient")
    for plan in decoder._plans.values():
        data = payload[: plan.length]
        generic = _generic_extractor(plan.codecs, plan.sources)(data, 1.0)
        fast = plan.fast(data, 1.0)
        if generic is None:
            assert fast is None
        else:
            assert [(s.signal, s.value) for s in fast] == [
                (s.signal, pytest.approx(s.value, rel=1e-12, nan_ok=True)) for s in generic
            ]


estimates = st.builds(
    Estimate,
    t_s=st.floats(0, 1e6),
    grade_deg=st.floats(allow_nan=True, allow_infinity=True),
    valid=st.booleans(),
    status=st.sampled_from(Status),
    grade_std_deg=st.floats(allow_nan=True),
    mass_kg=st.floats(allow_nan=True),
    suspect=st.none() | st.sampled_from(Signal),
)


@FAST
@given(st.lists(estimates, min_size=1, max_size=20))
def test_output_frame_round_trips_through_cantools(jaguar, items) -> None:
    can, _ = jaguar
    encoder = OutputEncoder(can.db, can)
    message = can.db.get_message_by_name(can.output_message)
    for k, est in enumerate(items):
        payload = encoder.encode(est)
        assert len(payload) == message.length
        out = message.decode(payload, decode_choices=False)
        valid = est.valid and est.status == Status.VALID
        grade = est.grade_deg if valid and math.isfinite(est.grade_deg) else 0.0
        assert out["RoadGradient"] == pytest.approx(min(max(grade, -90.0), 90.0), abs=0.005 + 1e-9)
        status = int(est.status)
        if est.status == Status.VALID and not (valid and math.isfinite(est.grade_deg)):
            status = int(Status.NOT_AVAILABLE)  # never VALID without a finite valid gradient
        assert out["GradientStatus"] == status
        std = est.grade_std_deg if math.isfinite(est.grade_std_deg) else 0.0
        assert out["GradientStdDev"] == pytest.approx(min(max(std, 0), 5.1), abs=0.01 + 1e-9)
        mass = est.mass_kg if math.isfinite(est.mass_kg) else 0.0
        assert out["EstimatedMass"] == pytest.approx(min(max(mass, 0), 8190), abs=1 + 1e-9)
        assert out["OutputCounter"] == k % 16
        assert out["OutputChecksum"] == checksum(payload, 7, encoder.frame_id)
        # the suspect whatever the status: its code, 0 none, 31 a signal without one
        named = 0 if est.suspect is None else SUSPECT_CODES.get(est.suspect, SUSPECT_OTHER)
        assert out["SuspectSignal"] == named


def test_invalid_estimate_sends_zero_gradient_with_reason(jaguar) -> None:
    can, _ = jaguar
    encoder = OutputEncoder(can.db, can)
    payload = encoder.encode(Estimate(1.0, 3.0, False, Status.SHIFT_IN_PROGRESS))
    out = can.db.decode_message(encoder.frame_id, payload)
    assert out["RoadGradient"] == 0 and str(out["GradientStatus"]) == "SHIFT_IN_PROGRESS"


# -- malformed frames: counted by reason, never used --------------------------------------


def packed(can, name: str, counter: int = 0, **values: float) -> bytes:
    return MessagePacker(can.db.get_message_by_name(name)).pack(values, counter=counter)


def test_rejects_are_counted_by_reason(jaguar) -> None:
    can, smap = jaguar
    seen = []
    decoder = FrameDecoder(can.db, smap, lambda m, r: seen.append((m, r)), integrity="strict")
    hold = decoder.hold_s
    for k in range(3):  # the start of a counter sequence is not used
        assert (
            decoder.decode(0xD0, packed(can, "BRAKE_DATA", counter=13 + k), -0.06 + k * 0.02) == []
        )
    assert decoder.hold_s == pytest.approx(0.05)  # BRAKE_DATA's 20 ms cycle: 2.5 cycles
    good = packed(can, "BRAKE_DATA", BrakePressure=12.3)
    assert decoder.decode(0xD0, good, 0.0) == []  # held
    assert decoder.decode(0x123, good, 0.01) == []
    assert decoder.decode(0x123, good, 0.01, is_extended=True) == []
    assert decoder.decode(0xD0, good[:3], 0.02) == []
    assert decoder.decode(0xD0, good + b"\x00", 0.03) == []
    # the hold ends with any frame, or `advance`: the sample keeps its frame's time
    (released,) = decoder.advance(0.05)
    assert released.value == pytest.approx(12.3) and released.t_s == 0.0
    bad_sum = bytearray(packed(can, "BRAKE_DATA", counter=1, BrakePressure=1.0))
    bad_sum[3] ^= 0x55
    assert decoder.decode(0xD0, bytes(bad_sum), 0.06) == []
    assert decoder.decode(0xD0, packed(can, "BRAKE_DATA", counter=10), 0.07) == []  # 6 back
    out_of_range = (9001).to_bytes(2, "little", signed=True) + b"\x01\x00"  # 90.01 deg
    assert decoder.decode(0xE0, out_of_range, 0.08) == []
    assert decoder.decode(0xD0, None, 0.09) == []  # type: ignore[arg-type]
    assert decoder.decode(0xD0, good, math.nan) == []
    assert decoder.advance(1.0) == []  # INCLINOMETER's frame: out of range when its hold ended
    expected = {
        ("0x123", "unknown_id"): 1,
        ("0x00000123", "unknown_id"): 1,
        ("BRAKE_DATA", "short_data"): 1,
        ("BRAKE_DATA", "bad_dlc"): 1,
        ("BRAKE_DATA", "bad_checksum"): 1,
        ("BRAKE_DATA", "bad_counter"): 1,
        ("INCLINOMETER", "out_of_range"): 1,
        ("BRAKE_DATA", "decode_error"): 2,
    }
    assert dict(decoder.rejects) == expected
    assert sorted(seen) == sorted(k for k, n in expected.items() for _ in range(n))
    assert decoder.used == {"BRAKE_DATA": 1}
    assert hold == 0.0  # nothing held before the first protected frame


def test_staleness_is_judged_where_the_held_frames_end(jaguar) -> None:
    """While frames come, those of the last hold are held, not missing: inputs are known
    up to the newest frame less the hold; once the bus is quiet for a hold, up to now less
    the hold (a message due just inside its timeout must not read as stale)."""
    can, smap = jaguar
    decoder = FrameDecoder(can.db, smap, integrity="strict")
    assert decoder.known_until(5.0) == 5.0  # nothing held yet: known up to now
    for k in range(4):
        decoder.decode(0xD0, packed(can, "BRAKE_DATA", counter=k), k * 0.02)
    hold = decoder.hold_s
    assert hold == pytest.approx(0.05)
    newest = 3 * 0.02
    assert decoder.known_until(newest + 0.01) == pytest.approx(newest - hold)
    assert decoder.known_until(newest + hold - 1e-6) == pytest.approx(newest - hold)
    assert decoder.known_until(newest + hold) == pytest.approx(newest)  # quiet for a hold
    assert decoder.known_until(newest + 1.0) == pytest.approx(newest + 1.0 - hold)
    assert decoder.known_until(newest - 0.01) == pytest.approx(newest - 0.01 - hold)


def test_strict_integrity_rejects_zero_counters_from_the_first_frame(jaguar) -> None:
    can, smap = jaguar
    decoder = FrameDecoder(can.db, smap, integrity="strict")
    zeros = can.db.get_message_by_name("BRAKE_DATA").encode(
        {"BrakePressure": 5.0, "BrakeSwitch": 1, "BrakeCounter": 0, "BrakeChecksum": 0}
    )
    assert all(decoder.decode(0xD0, zeros, k * 0.02) == [] for k in range(10))
    assert decoder.rejects[("BRAKE_DATA", "bad_checksum")] == 10


def test_counter_restarts_after_a_gap(jaguar) -> None:
    can, smap = jaguar
    decoder = FrameDecoder(can.db, smap, integrity="strict")
    used = []
    for k in range(4):
        used += decoder.decode(0xD0, packed(can, "BRAKE_DATA", counter=k), k * 0.02)
    for k in range(4):  # after 5 s of silence: a new sequence, held back again at first
        frame = packed(can, "BRAKE_DATA", counter=9 + k)
        used += decoder.decode(0xD0, frame, 5.0 + k * 0.02)
    used += decoder.advance(6.0)
    assert [s.t_s for s in used] == [0.06, 5.06]  # the 4th frame of each sequence
    assert decoder.rejected_total == 0 and decoder.unconfirmed["BRAKE_DATA"] == 6


def test_unknown_ids_are_bounded(jaguar) -> None:
    can, smap = jaguar
    decoder = FrameDecoder(can.db, smap)
    for frame_id in range(0x400, 0x400 + 5000):
        decoder.decode(frame_id, b"", 0.0)
    assert len(decoder.rejects) <= 257
    assert sum(decoder.rejects.values()) == 5000


def test_a_failing_callback_does_not_break_decoding(jaguar) -> None:
    can, smap = jaguar

    def boom(message: str, reason: str) -> None:
        raise RuntimeError("metrics down")

    decoder = FrameDecoder(can.db, smap, boom, can_settings=can)
    assert decoder.decode(0x7FF, b"\x00", 0.0) == []
    for k in range(4):
        decoder.decode(0xD0, packed(can, "BRAKE_DATA", counter=k), k * 0.02)
    assert decoder.advance(1.0)


@pytest.mark.slow
@settings(max_examples=400, deadline=None)
@given(
    frame_id=st.one_of(st.sampled_from([0xA0, 0xB0, 0xC0, 0xD0, 0xE0]), st.integers(-5, 2**32)),
    data=st.binary(max_size=70),
    t_s=st.floats(allow_nan=True, allow_infinity=True),
    is_extended=st.booleans(),
)
# random bytes that happen to carry a right checksum (1 in 256 for ENGINE_DATA): the first
# frame of a sequence, not used until the next confirms it (found by this test in a CI run)
@example(frame_id=0xA0, data=b"\x00\x00\x00\x00\x00\x00`\xff", t_s=0.0, is_extended=False)
def test_decode_never_raises_and_emits_only_finite_values(
    jaguar, frame_id, data, t_s, is_extended
) -> None:
    """Every frame is accounted for: its samples, one reject, or unconfirmed."""
    can, smap = jaguar
    decoder = FrameDecoder(can.db, smap, can_settings=can)
    samples = decoder.decode(frame_id, data, t_s, is_extended)
    for s in samples:
        assert math.isfinite(s.t_s) and math.isfinite(s.value)
        assert isinstance(s.signal, Signal)
    accounted = decoder.rejected_total + sum(decoder.unconfirmed.values())
    assert bool(samples) or accounted == 1 or decoder.used
