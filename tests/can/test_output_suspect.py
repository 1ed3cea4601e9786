"""SuspectSignal in GRADIENTD_OUTPUT (issue #25): the input the fault monitor no longer trusts."""

from __future__ import annotations

import pytest

from gradientd.can.codec import SUSPECT_CODES, SUSPECT_OTHER, OutputEncoder
from gradientd.samples import Estimate, Signal, Status


def test_the_dbc_names_every_code_the_encoder_sends(jaguar) -> None:
    """The VAL_ table of SuspectSignal is the encoder's: NONE, each estimator input by
    its Signal name, OTHER."""
    can, _ = jaguar
    signal = can.db.get_message_by_name(can.output_message).get_signal_by_name("SuspectSignal")
    table = {int(k): str(v) for k, v in signal.choices.items()}
    want = {0: "NONE", SUSPECT_OTHER: "OTHER"}
    want.update({code: sig.name for sig, code in SUSPECT_CODES.items()})
    assert table == want
    assert signal.start == 42 and signal.length == 5  # bits 42-46, free before it


@pytest.mark.parametrize("suspect", sorted(SUSPECT_CODES, key=SUSPECT_CODES.get))
@pytest.mark.parametrize(
    "status", [Status.VALID, Status.IMPLAUSIBLE_INPUT, Status.BELOW_SPEED_GATE]
)
def test_the_suspect_is_sent_whatever_the_status(jaguar, suspect, status) -> None:
    """Named on IMPLAUSIBLE_INPUT, and on a VALID frame another view still gives (a
    stuck brake while the accelerometer carries the gradient)."""
    can, _ = jaguar
    encoder = OutputEncoder(can.db, can)
    message = can.db.get_message_by_name(can.output_message)
    valid = status is Status.VALID
    est = Estimate(1.0, 1.2 if valid else 0.0, valid, status, 10.0, suspect=suspect,
                   reason="" if valid else "frozen")  # fmt: skip
    payload = encoder.encode(est)
    assert message.decode(payload, decode_choices=False)["SuspectSignal"] == SUSPECT_CODES[suspect]
    assert str(message.decode(payload)["SuspectSignal"]) == suspect.name
    assert str(message.decode(payload)["GradientStatus"]) == status.name


def test_no_suspect_is_none_and_a_position_signal_other(jaguar) -> None:
    can, _ = jaguar
    encoder = OutputEncoder(can.db, can)
    message = can.db.get_message_by_name(can.output_message)
    none = message.decode(encoder.encode(Estimate(1.0, 0.5, True, Status.VALID)))
    assert str(none["SuspectSignal"]) == "NONE"
    other = Estimate(1.0, 0.0, False, Status.IMPLAUSIBLE_INPUT, suspect=Signal.ALTITUDE)
    assert str(message.decode(encoder.encode(other))["SuspectSignal"]) == "OTHER"
