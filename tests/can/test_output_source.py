"""GradientSource in GRADIENTD_OUTPUT (issue #13): where a valid gradient came from."""

from __future__ import annotations

import math

import pytest

from gradientd.can.codec import OutputEncoder
from gradientd.estimation.fusion import FORCE_BALANCE, FUSED, KINEMATIC
from gradientd.samples import Estimate, Status


@pytest.mark.parametrize("source", [FORCE_BALANCE, FUSED, KINEMATIC])
def test_a_valid_estimate_says_where_it_came_from(jaguar, source) -> None:
    can, _ = jaguar
    encoder = OutputEncoder(can.db, can)
    message = can.db.get_message_by_name(can.output_message)
    est = Estimate(1.0, 1.5, True, Status.VALID, 10.0, grade_std_deg=0.1, source=source)
    out = message.decode(encoder.encode(est), decode_choices=False)
    assert out["GradientSource"] == source
    assert out["RoadGradient"] == pytest.approx(1.5, abs=0.01)
    names = message.decode(encoder.encode(est))["GradientSource"]
    assert str(names) == {FORCE_BALANCE: "FORCE_BALANCE", FUSED: "FUSED",
                          KINEMATIC: "KINEMATIC"}[source]  # fmt: skip


@pytest.mark.parametrize(
    "est",
    [
        Estimate(1.0, 0.0, False, Status.BELOW_SPEED_GATE, source=KINEMATIC),
        Estimate(1.0, math.nan, True, Status.VALID, source=FUSED),  # not finite: not valid
        Estimate(1.0, 1.0, True, Status.VALID, source=7),  # out of range
    ],
)
def test_no_source_unless_valid_and_known(jaguar, est) -> None:
    can, _ = jaguar
    encoder = OutputEncoder(can.db, can)
    message = can.db.get_message_by_name(can.output_message)
    out = message.decode(encoder.encode(est), decode_choices=False)
    assert out["GradientSource"] == 0


@pytest.mark.parametrize("valid", [1, 0])
def test_the_bundled_configs_accelerometer_is_nan_when_flagged_invalid(jaguar, valid) -> None:
    """ESC_DATA.LongAccelValid = 0 (self-test, fault: the ESC sends a substitute value)
    decodes to a NaN longitudinal_accel sample, which sends method fusion to its fallback."""
    from gradientd.can.codec import CONFIRM_FRAMES, FrameDecoder, MessagePacker
    from gradientd.samples import Signal

    can, smap = jaguar
    decoder = FrameDecoder(can.db, smap, can_settings=can)
    packer = MessagePacker(can.db.get_message_by_name("ESC_DATA"))
    samples = []
    for k in range(CONFIRM_FRAMES + 2):  # the counter is checked from the first frame
        payload = packer.pack({"LongitudinalAccel": 1.25, "LongAccelValid": valid}, counter=k)
        samples += decoder.decode(packer.frame_id, payload, 1.0 + 0.02 * k)
    samples += decoder.advance(2.0)
    accel = [s for s in samples if s.signal is Signal.LONGITUDINAL_ACCEL]
    assert accel
    if valid:
        assert all(s.value == pytest.approx(1.25) for s in accel)
    else:
        assert all(math.isnan(s.value) for s in accel)
