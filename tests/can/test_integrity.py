"""Counter and checksum schemes: known answers from real cars' frames and independent
implementations (opendbc's packer, cantools' AUTOSAR E2E, crccheck), and the decoder's
no-downgrade rules (strict from the first frame, second senders, duplicates, lenient replay).

Every known-answer test also checks that a frame with one bit flipped is refused by a
decoder that uses the scheme, so each fails when the check is switched off.
"""

from __future__ import annotations

import importlib.util
import math
import random
from pathlib import Path

import cantools
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gradientd.can.can_section import parse_can
from gradientd.can.codec import FrameDecoder, MessagePacker
from gradientd.can.integrity import (
    SCHEMES,
    Protection,
    ProtectionSpec,
    SchemeError,
    crc8_table,
    crc16_table,
    detect_fields,
)
from gradientd.samples import Signal
from gradientd.validate import ConfigError, parse_yaml

REPO = Path(__file__).resolve().parents[2]
DBC = REPO / "dbc" / "gradientd.dbc"
HAVE_OPENDBC = importlib.util.find_spec("opendbc") is not None
needs_opendbc = pytest.mark.skipif(not HAVE_OPENDBC, reason="opendbc is a test dependency")


def one_message(frame_id: int, length: int, signals: str, extended: bool = False):
    """A one-message DBC (signals: SG_ lines) and that message."""
    fid = frame_id | 0x80000000 if extended else frame_id
    text = f'VERSION ""\nBO_ {fid} M: {length} X\n{signals}'
    return cantools.database.load_string(text, "dbc", strict=True).messages[0]


def protection(message, scheme, **options) -> Protection:
    counter, checksum = detect_fields(message)
    return Protection(ProtectionSpec(scheme, counter, checksum, options=options), message)


def assert_checks(prot: Protection, frames: list[bytes]) -> None:
    """Every frame passes; each with one bit flipped outside nothing fails."""
    rng = random.Random(0)
    for data in frames:
        assert prot.checksum_ok(data), data.hex()
        bad = bytearray(data)
        bad[rng.randrange(len(bad))] ^= 1 << rng.randrange(8)
        assert not prot.checksum_ok(bytes(bad)), bad.hex()
        # filling a payload with the checksum zeroed gives the frame back
        assert prot.fill(prot.checksum.insert(data, 0), None) == data


# -- CRC primitives against crccheck --------------------------------------------------------


def test_crc_tables_match_crccheck() -> None:
    from crccheck.crc import Crc8Autosar, Crc8SaeJ1850, Crc16CcittFalse, Crc16Xmodem

    data = bytes(range(1, 40))
    t2f, t1d, t1021 = crc8_table(0x2F), crc8_table(0x1D), crc16_table(0x1021)

    def crc8(table, init, xor_out):
        crc = init
        for b in data:
            crc = table[crc ^ b]
        return crc ^ xor_out

    def crc16(init):
        crc = init
        for b in data:
            crc = ((crc << 8) & 0xFFFF) ^ t1021[(crc >> 8) ^ b]
        return crc

    assert crc8(t2f, 0xFF, 0xFF) == Crc8Autosar.calc(data)
    assert crc8(t1d, 0xFF, 0xFF) == Crc8SaeJ1850.calc(data)
    assert crc16(0xFFFF) == Crc16CcittFalse.calc(data)
    assert crc16(0x0000) == Crc16Xmodem.calc(data)


# -- known answers, scheme by scheme ------------------------------------------------------------

GRADIENTD_SIGNALS = (
    ' SG_ v : 0|16@1+ (1,0) [0|0] "" X\n SG_ Counter : 52|4@1+ (1,0) [0|15] "" X\n'
    ' SG_ Checksum : 56|8@1+ (1,0) [0|255] "" X\n'
)


def test_gradientd() -> None:
    # ID 0xA0, bytes 01..07: (1+2+...+7 = 28) + 0xA0 + 0x00 = 188 = 0xBC, XOR 0xFF = 0x43
    prot = protection(one_message(0xA0, 8, GRADIENTD_SIGNALS), "gradientd")
    assert_checks(prot, [bytes.fromhex("0102030405060743")])


TOYOTA_SIGNALS = ' SG_ v : 7|16@0- (1,0) [0|0] "" X\n SG_ CHECKSUM : 63|8@0+ (1,0) [0|255] "" X\n'


def test_toyota() -> None:
    # ID 0x260, 8 bytes: 8 + 0x02 + 0x60 + (0x12 + 0x34) = 8 + 2 + 96 + 70 = 176 = 0xB0
    prot = protection(one_message(0x260, 8, TOYOTA_SIGNALS), "toyota")
    assert_checks(prot, [bytes.fromhex("12340000000000B0")])


@needs_opendbc
def test_toyota_and_honda_against_opendbcs_packer() -> None:
    from opendbc import get_generated_dbcs
    from opendbc.can import CANPacker

    from gradientd.can.dbc import read_dbc
    from gradientd.can.dbc_text import opendbc_dir as _opendbc_dir

    rng = random.Random(1)
    honda = "honda_civic_hatchback_ex_2017_can_generated"
    for dbc_name, scheme in (("toyota_prius_2010_pt", "toyota"), (honda, "honda")):
        path = _opendbc_dir() / f"{dbc_name}.dbc"
        text = get_generated_dbcs().get(dbc_name) or path.read_text()
        db = read_dbc(path, text=text).db
        packer = CANPacker(dbc_name)
        checked = 0
        for message in db.messages:
            names = {s.name for s in message.signals}
            if "CHECKSUM" not in names or message.length < 2:
                continue
            cs = message.get_signal_by_name("CHECKSUM")
            if cs.start // 8 != message.length - 1:
                continue  # opendbc's Toyota sum assumes the checksum in the last byte
            try:
                prot = protection(message, scheme)
            except SchemeError:
                continue  # e.g. two counter-like signals: a config names which

            frames = []
            for k in range(4):
                values = {
                    s.name: rng.randrange(0, 1 << min(s.length, 8))
                    for s in message.signals
                    if s.name not in ("CHECKSUM", "COUNTER") and not s.is_signed
                }
                if "COUNTER" in names:
                    values["COUNTER"] = k
                _, data, _ = packer.make_can_msg(message.name, 0, values)
                if data:
                    frames.append(bytes(data))
            assert_checks(prot, frames)
            checked += 1
        assert checked >= 3, dbc_name


# Frames captured on real Volkswagen MQB cars (opendbc's tests of its E2E P2 CRC), with the
# messages' data IDs (opendbc/car/volkswagen/mqbcan.py).
ESP_05 = (
    0x106,
    [0x07] * 16,
    """
90806400 0000e710 f4816400 0000e710 90826300 0000e810 a0836300 0000e610
e7846300 0000e810 2e857804 0000ea30 7b866300 0000e610 71877904 0000d030
50887904 0000ea30 81896400 0000e110 6a8a6800 0004d010 178b6a04 0000e610
c78c6300 0000d110 538d6404 0000e210 248e6300 0000e710 3f8f8204 0000e630""",
)
MOTOR_20 = (
    0x121,
    [
        0xE9,
        0x65,
        0xAE,
        0x6B,
        0x7B,
        0x35,
        0xE5,
        0x5F,
        0x4E,
        0xC7,
        0x86,
        0xA2,
        0xBB,
        0xDD,
        0xEB,
        0xB4,
    ],
    """
b90000c0 39467efe 85312000 1a467efe c7120040 1a467efe 53930000 19467efe
a4340080 1a467efe 0e552060 18467efe 3f0600c0 374c7efe 0c070040 39467efe
2a080000 3a467efe 7f492080 1a467efe 2f0a00c0 39467efe 70bb0000 17467efe
060c0000 39467efe 4b9d20e0 164c7efe 73fe0040 16467efe af0f2080 394c7efe""",
)
MQB_SIGNALS = (
    ' SG_ CHECKSUM : 0|8@1+ (1,0) [0|255] "" X\n SG_ COUNTER : 8|4@1+ (1,0) [0|15] "" X\n'
    ' SG_ v : 16|16@1+ (1,0) [0|0] "" X\n'
)


def frames_of(text: str) -> list[bytes]:
    words = text.split()
    return [bytes.fromhex(words[i] + words[i + 1]) for i in range(0, len(words), 2)]


@pytest.mark.parametrize("scheme", ["vw_mqb", "vw_mlb", "vw_meb", "e2e_p2"])
@pytest.mark.parametrize("case", [ESP_05, MOTOR_20], ids=["ESP_05", "Motor_20"])
def test_vw_mqb_e2e_profile_2_on_real_frames(scheme: str, case) -> None:
    from cantools.autosar.end_to_end import compute_profile2_crc

    frame_id, ids, text = case
    prot = protection(one_message(frame_id, 8, MQB_SIGNALS), scheme, data_ids=ids)
    frames = frames_of(text)
    assert len(frames) == 16 and {f[1] & 0xF for f in frames} == set(range(16))
    assert_checks(prot, frames)
    for f in frames:  # cantools' AUTOSAR E2E profile 2 agrees
        assert compute_profile2_crc(f, ids[f[1] & 0xF]) == f[0]
    with pytest.raises(SchemeError, match="data IDs"):
        protection(one_message(frame_id, 8, MQB_SIGNALS), scheme)


def test_e2e_profile_5_against_cantools() -> None:
    from cantools.autosar.end_to_end import compute_profile5_crc

    sigs = (
        ' SG_ CRC : 0|16@1+ (1,0) [0|65535] "" X\n SG_ Counter : 16|8@1+ (1,0) [0|255] "" X\n'
        ' SG_ v : 24|16@1+ (1,0) [0|0] "" X\n'
    )
    prot = protection(one_message(0x123, 8, sigs), "e2e_p5", data_id=0x1234)
    rng = random.Random(2)
    frames = []
    for _ in range(20):
        body = bytes(rng.randrange(256) for _ in range(6))
        crc = compute_profile5_crc(b"\x00\x00" + body, 0x1234)
        frames.append(bytes([crc & 0xFF, crc >> 8]) + body)
    assert_checks(prot, frames)


HONDA_SIGNALS = (
    ' SG_ v : 7|8@0+ (1,0) [0|0] "" X\n SG_ COUNTER : 61|2@0+ (1,0) [0|3] "" X\n'
    ' SG_ CHECKSUM : 59|4@0+ (1,0) [0|15] "" X\n'
)


def test_honda_standard_and_extended() -> None:
    # ID 0x1A4 (nibbles 1+10+4 = 15), data 12 00 00 00 00 00 00 [counter 2 -> 0x20 | cs]:
    # nibbles 1+2 + 2 = 5; 8 - 15 - 5 = -12 -> 4 (mod 16); extended: +3 -> 7
    std = protection(one_message(0x1A4, 8, HONDA_SIGNALS), "honda")
    assert_checks(std, [bytes.fromhex("1200000000000024")])
    ext = protection(one_message(0x1A4, 8, HONDA_SIGNALS, extended=True), "honda")
    assert_checks(ext, [bytes.fromhex("1200000000000027")])


HYUNDAI_EMS16 = (
    ' SG_ v : 0|16@1+ (1,0) [0|0] "" X\n SG_ Checksum : 56|4@1+ (1,0) [0|15] "" X\n'
    ' SG_ AliveCounter : 60|2@1+ (1,0) [0|3] "" X\n'
)
HYUNDAI_WHL_SPD11 = (
    ' SG_ WHL_SPD_FL : 0|14@1+ (0.03125,0) [0|511.96875] "km/h" X\n'
    ' SG_ WHL_SPD_AliveCounter_LSB : 14|2@1+ (1,0) [0|15] "" X\n'
    ' SG_ WHL_SPD_AliveCounter_MSB : 30|2@1+ (1,0) [0|15] "" X\n'
    ' SG_ WHL_SPD_Checksum_LSB : 46|2@1+ (1,0) [0|15] "" X\n'
    ' SG_ WHL_SPD_Checksum_MSB : 62|2@1+ (1,0) [0|15] "" X\n'
)


@pytest.mark.parametrize("scheme", ["hyundai", "hyundai_nibble"])
def test_hyundai_sum_of_nibbles(scheme: str) -> None:
    # EMS16 (0x260): 01 02 00 00 00 00 00 [counter 2 -> 0x20 | cs]: nibbles 1+2+2 = 5 -> 11
    prot = protection(one_message(0x260, 8, HYUNDAI_EMS16), scheme)
    assert_checks(prot, [bytes.fromhex("010200000000002B"), bytes.fromhex("000000000000001F")])


@pytest.mark.parametrize("scheme", ["hyundai", "hyundai_bitcount"])
def test_hyundai_bit_count_with_split_fields(scheme: str) -> None:
    # WHL_SPD11 (0x386): 0F 00 .. with counter 0: 4 bits set, 4 XOR 9 = 13 = 0b1101:
    # checksum LSB part 01 -> byte 5 bits 6-7 (0x40), MSB part 11 -> byte 7 bits 6-7 (0xC0)
    message = one_message(0x386, 8, HYUNDAI_WHL_SPD11)
    assert detect_fields(message) == (
        ("WHL_SPD_AliveCounter_LSB", "WHL_SPD_AliveCounter_MSB"),
        ("WHL_SPD_Checksum_LSB", "WHL_SPD_Checksum_MSB"),
    )
    prot = protection(message, scheme)
    assert_checks(prot, [bytes.fromhex("0F000000004000C0")])
    # counter 3 (LSB 11 at byte 1 bits 6-7, MSB 00): counter bits are left out of the count
    assert_checks(prot, [bytes.fromhex("0FC00000004000C0")])
    assert prot.counter_of(bytes.fromhex("0FC000C0004000C0")) == 15


@needs_opendbc
def test_hyundai_canfd_against_opendbc() -> None:
    from opendbc.car.hyundai.hyundaicanfd import hkg_can_fd_checksum

    sigs = (
        ' SG_ CHECKSUM : 0|16@1+ (1,0) [0|65535] "" X\n'
        ' SG_ COUNTER : 16|8@1+ (1,0) [0|255] "" X\n SG_ v : 24|16@1+ (1,0) [0|0] "" X\n'
    )
    prot = protection(one_message(0x1CF, 8, sigs), "hyundai_canfd")
    rng = random.Random(3)
    frames = []
    for _ in range(20):
        body = bytearray([0, 0] + [rng.randrange(256) for _ in range(6)])
        crc = hkg_can_fd_checksum(0x1CF, None, body)
        frames.append(bytes([crc & 0xFF, crc >> 8]) + bytes(body[2:]))
    assert_checks(prot, frames)


LAST_BYTE = ' SG_ v : 7|16@0+ (1,0) [0|0] "" X\n SG_ CHECKSUM : 63|8@0+ (1,0) [0|255] "" X\n'
FIRST_BYTE = ' SG_ CHECKSUM : 0|8@1+ (1,0) [0|255] "" X\n SG_ v : 8|16@1+ (1,0) [0|0] "" X\n'


@needs_opendbc
def test_chrysler_and_fca_giorgio_on_real_frames() -> None:
    from opendbc.car.chrysler.chryslercan import chrysler_checksum

    prot = protection(one_message(0x292, 8, LAST_BYTE), "chrysler")
    rng = random.Random(4)
    frames = []
    for _ in range(20):
        body = bytearray(rng.randrange(256) for _ in range(7)) + b"\x00"
        frames.append(bytes(body[:7]) + bytes([chrysler_checksum(0x292, None, body)]))
    assert_checks(prot, frames)
    # FCA Giorgio ABS_2 (0xFE), captured on a car (opendbc's tests): CRC-8 0x1D, XOR 0x0A
    fca = protection(one_message(0xFE, 8, LAST_BYTE), "fca_giorgio")
    assert_checks(
        fca,
        [
            bytes.fromhex("7e38007d10318032"),
            bytes.fromhex("7e38007d1031812f"),
            bytes.fromhex("7e38007d20318220"),
        ],
    )


def test_sum_and_xor_schemes() -> None:
    # subaru: ID 0x13C (0x01 + 0x3C) + bytes 1.. (0x10 + 0x20) = 0x6D
    assert_checks(
        protection(one_message(0x13C, 8, FIRST_BYTE), "subaru"), [bytes.fromhex("6D10200000000000")]
    )
    # tesla: 0x01 + 0x3C + 0x10 + 0x20 = 0x6D, same layout
    assert_checks(
        protection(one_message(0x13C, 8, FIRST_BYTE), "tesla"), [bytes.fromhex("6D10200000000000")]
    )
    # xor / vw_pq: 0x10 ^ 0x20 ^ 0x01 = 0x31; with init 0x08 -> 0x39
    assert_checks(
        protection(one_message(0x10, 8, FIRST_BYTE), "vw_pq"), [bytes.fromhex("3110200100000000")]
    )
    assert_checks(
        protection(one_message(0x10, 8, FIRST_BYTE), "xor", init=8),
        [bytes.fromhex("3910200100000000")],
    )


def test_every_scheme_has_a_known_answer_test() -> None:
    text = Path(__file__).read_text()
    for name in SCHEMES:
        assert f'"{name}"' in text, f"no test uses scheme {name}"


def test_psa_and_generic_crc8() -> None:
    sigs = ' SG_ v : 0|8@1+ (1,0) [0|0] "" X\n SG_ CHECKSUM : 12|4@1+ (1,0) [0|15] "" X\n'
    # psa: 0xB - (nibbles of 12 0? ..: 1+2 = 3) = 8 -> byte 1 high nibble 0x8
    assert_checks(protection(one_message(0x3A0, 2, sigs), "psa"), [bytes.fromhex("1280")])
    from crccheck.crc import Crc8SaeJ1850

    body = bytes.fromhex("00112233445566")
    crc = Crc8SaeJ1850.calc(body)
    prot = protection(one_message(0x55, 8, LAST_BYTE), "crc8", poly=0x1D, init=0xFF, xor_out=0xFF)
    assert_checks(prot, [body + bytes([crc])])


# -- the decoder: no downgrade from the bus ------------------------------------------------------

INTEGRITY = "  integrity:\n    scheme: gradientd\n    messages: {WHEEL_SPEEDS: unprotected}\n"
BASE = f"""\
can:
  dbc: {DBC}
{INTEGRITY}signals:
  vehicle_speed:
    message: WHEEL_SPEEDS
    signal: [WheelSpeedFL, WheelSpeedFR, WheelSpeedRL, WheelSpeedRR]
  engine_torque: {{message: ENGINE_DATA, signal: EngineTorque}}
  gear: {{message: TRANSMISSION_DATA, signal: GearPosition, gears: paper}}
  brake_pressure: {{message: BRAKE_DATA, signal: BrakePressure}}
"""


def parse(text: str, tmp_path: Path):
    root = parse_yaml(text, tmp_path / "car.yaml")
    return parse_can(root.section("can"), root.section("signals"), tmp_path)


@pytest.mark.parametrize("word", ["auto", "strict", "off"])
def test_legacy_modes_are_refused_with_the_fix(tmp_path: Path, word: str) -> None:
    text = BASE.replace(INTEGRITY, f"  integrity: {word}\n")
    with pytest.raises(ConfigError) as info:
        parse(text, tmp_path)
    message = str(info.value)
    assert f"can.integrity: {word} is no longer accepted" in message
    assert "{scheme: gradientd}" in message and "unprotected" in message
    assert "\n" not in message and info.value.line == 3


def test_a_checksum_with_no_scheme_is_a_config_error_saying_what_to_write(tmp_path: Path) -> None:
    text = BASE.replace(INTEGRITY, "")
    with pytest.raises(ConfigError) as info:
        parse(text, tmp_path)
    message = str(info.value)
    assert "message ENGINE_DATA has a checksum (EngineChecksum, EngineCounter)" in message
    assert "can.integrity.scheme" in message and "ENGINE_DATA: unprotected" in message
    assert info.value.key == "signals.engine_torque.message"


def test_protections_per_message_and_explicit_unprotected(tmp_path: Path) -> None:
    text = BASE.replace(
        "{WHEEL_SPEEDS: unprotected}", "{WHEEL_SPEEDS: unprotected, BRAKE_DATA: unprotected}"
    )
    can, smap = parse(text, tmp_path)
    assert can.protection_label("ENGINE_DATA") == "gradientd+counter"
    assert can.protection_label("BRAKE_DATA") == "unprotected (config)"
    assert can.protection_label("WHEEL_SPEEDS") == "unprotected (dbc)"
    decoder = FrameDecoder(can.db, smap, can_settings=can)
    assert decoder.unprotected == {"BRAKE_DATA"}
    zeros = bytes(4)
    assert decoder.decode(0xD0, zeros, 0.0)  # unchecked, as the config says
    with pytest.raises(ConfigError, match=r"unknown scheme 'toyta'.*did you mean toyota"):
        parse(BASE.replace("scheme: gradientd", "scheme: toyta"), tmp_path)
    bad = BASE.replace(
        "{WHEEL_SPEEDS: unprotected}", "{WHEEL_SPEEDS: unprotected, ENGINE_DATA: {scheme: e2e_p2}}"
    )
    with pytest.raises(ConfigError, match=r"ENGINE_DATA: e2e_p2 needs an 8-bit|data IDs"):
        parse(bad, tmp_path)


def packed(can, name: str, counter: int, **values: float) -> bytes:
    return MessagePacker(can.db.get_message_by_name(name)).pack(values, counter=counter)


@pytest.fixture
def config(tmp_path: Path):
    return parse(BASE, tmp_path)


def test_strict_from_the_first_frame_and_the_first_of_a_sequence_is_held(config) -> None:
    can, smap = config
    decoder = FrameDecoder(can.db, smap, can_settings=can)
    zeros = can.db.get_message_by_name("BRAKE_DATA").encode(
        {"BrakePressure": 5.0, "BrakeSwitch": 1, "BrakeCounter": 0, "BrakeChecksum": 0}
    )
    assert all(decoder.decode(0xD0, zeros, k * 0.02) == [] for k in range(10))
    assert decoder.rejects[("BRAKE_DATA", "bad_checksum")] == 10
    good = [packed(can, "BRAKE_DATA", k, BrakePressure=2.0) for k in range(5)]
    used = [s for k, f in enumerate(good) for s in decoder.decode(0xD0, f, 1.0 + k * 0.02)]
    used += decoder.advance(2.0)
    # the first three cannot yet be told from a second sender's: held back, not used
    assert sorted({s.t_s for s in used}) == [1.06, 1.08]
    assert decoder.unconfirmed["BRAKE_DATA"] == 3


def run_sequence(decoder, frames):
    return [(t, bool(decoder.decode(0xA0, data, t))) for t, data in frames]


@pytest.mark.parametrize("follow", [False, True], ids=["own_counter", "follows_real_counter"])
def test_second_sender_present_from_start_is_never_used(config, follow: bool) -> None:
    """A spoofer at the real sender's rate, with valid checksums and its own counter (or
    one that always sends the real counter + 1 just after the real frame)."""
    can, smap = config
    events = []
    decoder = FrameDecoder(can.db, smap, can_settings=can, on_event=lambda *e: events.append(e))
    frames = []
    for k in range(200):
        t = k * 0.01
        frames.append((t, packed(can, "ENGINE_DATA", k, EngineTorque=100.0)))
        spoof_counter = k + 1 if follow else 7 + 3 * k
        frames.append((t + 0.004, packed(can, "ENGINE_DATA", spoof_counter, EngineTorque=900.0)))
    used = []
    for t, data in frames:
        used.extend(s.value for s in decoder.decode(0xA0, data, t))
    assert 900.0 not in used  # not one forged torque
    assert decoder.rejects[("ENGINE_DATA", "second_sender")] > 300
    assert ("ENGINE_DATA", "second_sender", True) in events
    assert "ENGINE_DATA" in decoder.second_sender
    # the spoofer stops: after a window without a counter break the real sender is used again
    tail = [
        (2.0 + k * 0.01, packed(can, "ENGINE_DATA", 200 + k, EngineTorque=100.0))
        for k in range(150)
    ]
    results = run_sequence(decoder, tail)
    assert not any(ok for t, ok in results if t < 2.5)
    assert all(ok for t, ok in results if t > 3.1)
    assert ("ENGINE_DATA", "second_sender", False) in events
    assert "ENGINE_DATA" not in decoder.second_sender


@pytest.mark.slow
@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    real0=st.integers(0, 15),
    spoof0=st.integers(0, 15),
    rate=st.sampled_from([1, 2, 3]),
    follow=st.booleans(),
    phase=st.floats(0.05, 0.95),
)
def test_a_spoofer_appearing_mid_sequence_is_used_at_most_until_the_real_senders_next_frame(
    config, real0: int, spoof0: int, rate: int, follow: bool, phase: float
) -> None:
    """On a confirmed sequence a spoofer's frame whose counter continues it (by chance, or
    always: real counter + 1) cannot be told from the real sender's until the real
    sender's next frame contradicts it, at most a cycle later: it is held for 1.5 cycles
    and dropped then, never used, and a second sender is found."""
    can, smap = config
    decoder = FrameDecoder(can.db, smap, can_settings=can)
    held: list[float] = []  # the torque as the estimator holds it after each real frame
    forged_at: list[int] = []  # the real cycles in which a forged torque was used
    torque = math.nan
    for k in range(400):
        t = k * 0.01
        counter = real0 + k
        frames = [(t, packed(can, "ENGINE_DATA", counter % 16, EngineTorque=100.0))]
        if 100 <= k < 200:  # the spoofer, at `rate` x the real rate, between real frames
            for j in range(rate):
                c = counter + 1 + j if follow else spoof0 + (k - 100) * rate + j
                forged = packed(can, "ENGINE_DATA", c % 16, EngineTorque=900.0)
                frames.append((t + 0.01 * (phase + j) / rate, forged))
        for i, (tf, data) in enumerate(frames):
            for sample in decoder.decode(0xA0, data, tf):
                if sample.signal == "engine_torque":
                    torque = sample.value
                    if torque == 900.0:
                        forged_at.append(k)
            if i == 0 and k > 100:
                held.append(torque)
    assert 900.0 not in held
    assert forged_at == []
    assert decoder.rejects[("ENGINE_DATA", "second_sender")] > 50
    # the spoofer stops at 2 s: a window (1 s) without a break later the real sender is used
    assert held[-1] == 100.0


def test_lost_frames_are_not_a_second_sender_and_the_next_good_frame_is_used(config) -> None:
    """Frames lost on the bus, or rejected for their checksum, several close together:
    the counter jumps ahead as they make it; nothing is refused but the bad checksums."""
    can, smap = config
    decoder = FrameDecoder(can.db, smap, can_settings=can)
    frames = [(k * 0.01, packed(can, "ENGINE_DATA", k % 16, EngineTorque=50.0)) for k in range(100)]
    for k in (40, 41, 43, 60):  # lost
        frames[k] = (frames[k][0], b"")
    for k in (44, 61, 62):  # a bit flipped under the checksum
        data = bytearray(frames[k][1])
        data[2] ^= 0x10
        frames[k] = (frames[k][0], bytes(data))
    used = [s for t, data in frames if data for s in decoder.decode(0xA0, data, t)]
    used += decoder.advance(2.0)
    assert set(decoder.rejects) == {("ENGINE_DATA", "bad_checksum")}
    assert decoder.lost == {"ENGINE_DATA": 7}
    assert not decoder.second_sender
    values = [s.value for s in used if s.signal is Signal.ENGINE_TORQUE]
    assert len(values) == 100 - 7 - 3 and set(values) == {50.0}  # all but the first 3


@pytest.mark.parametrize("lost", [1, 8])
def test_lost_frames_keep_the_last_value_a_step_back_drops_what_is_held(config, lost) -> None:
    """Lost frames (a jump ahead; past half the counter's range only where the time gap
    holds as many cycles) are not another sender's: every frame after them is used. A
    frame a step back just after one continues no sequence: refused, and what is held
    of the message dropped (it may be another sender's), never used; not withdrawn (what
    was used had outlasted its hold)."""
    can, smap = config
    decoder = FrameDecoder(can.db, smap, can_settings=can)
    frames = [(k * 0.01, packed(can, "ENGINE_DATA", k % 16, EngineTorque=50.0)) for k in range(60)]
    del frames[30 : 30 + lost]
    used = [s for t, data in frames for s in decoder.decode(0xA0, data, t)]
    assert not any(math.isnan(s.value) for s in used) and decoder.rejected_total == 0
    assert len(used) == 60 - lost - 3 - 3  # the last three still held (2.5 cycles)
    back = packed(can, "ENGINE_DATA", 58 % 16, EngineTorque=50.0)  # counter 59 came last
    assert decoder.decode(0xA0, back, 0.592) == []  # 58's counter, 1.2 cycles after it
    assert decoder.rejects[("ENGINE_DATA", "bad_counter")] == 1
    assert decoder.rejects[("ENGINE_DATA", "in_doubt")] == 3
    assert decoder.advance(1.0) == [] and not decoder.second_sender


def test_duplicated_frames_are_dropped_not_estimated_twice_and_not_a_second_sender(
    config,
) -> None:
    can, smap = config
    decoder = FrameDecoder(can.db, smap, can_settings=can)
    samples = []
    for k in range(100):
        t = k * 0.01
        data = packed(can, "ENGINE_DATA", k, EngineTorque=50.0)
        wheels = packed(can, "WHEEL_SPEEDS", 0, WheelSpeedFL=50.0, WheelSpeedFR=50.0)
        for dt in (0.0, 0.0001):  # every frame twice, as in a doubled log
            samples += decoder.decode(0xA0, data, t + dt)
            if k % 2 == 0:  # at its 20 ms cycle, the same payload each time
                samples += decoder.decode(0xB0, wheels, t + 0.005 + dt)
    samples += decoder.advance(2.0)
    assert decoder.rejects[("ENGINE_DATA", "duplicate")] == 100
    assert decoder.rejects[("WHEEL_SPEEDS", "duplicate")] == 50  # unprotected ones too
    assert len(samples) == 100 - 3 + 50  # the first 3 of the counter sequence held
    assert set(decoder.rejects) == {("ENGINE_DATA", "duplicate"), ("WHEEL_SPEEDS", "duplicate")}


def test_lenient_uses_hand_encoded_frames_and_counts_what_failed(config) -> None:
    can, smap = config
    strict = FrameDecoder(can.db, smap, can_settings=can)
    lenient = FrameDecoder(can.db, smap, can_settings=can, integrity="lenient")
    zeros = can.db.get_message_by_name("ENGINE_DATA").encode(
        {
            "EngineTorque": 10.0,
            "EngineSpeed": 1000,
            "AccelPedalPosition": 0,
            "EngineCounter": 0,
            "EngineChecksum": 0,
        }
    )
    for k in range(20):
        assert strict.decode(0xA0, zeros, k * 0.01) == []
        assert lenient.decode(0xA0, zeros, k * 0.01)
    assert lenient.rejected_total == 0
    assert lenient.lenient_failures[("ENGINE_DATA", "bad_checksum")] == 20
    with pytest.raises(ValueError):
        FrameDecoder(can.db, smap, can_settings=can, integrity="auto")


def test_replay_is_strict_by_default_and_lenient_only_when_asked(tmp_path: Path) -> None:
    from gradientd.config import load_config
    from gradientd.replay import candump_line, replay

    config = load_config(REPO / "configs" / "jaguar-xkr.yaml")
    db = config.can.db
    packers = {
        name: MessagePacker(db.get_message_by_name(name), protection=None)  # hand-encoded
        for name in ("ENGINE_DATA", "WHEEL_SPEEDS", "TRANSMISSION_DATA", "BRAKE_DATA")
    }
    values = {
        "ENGINE_DATA": {"EngineTorque": 120.0, "EngineSpeed": 2000.0},
        "WHEEL_SPEEDS": {
            n: 72.0 for n in ("WheelSpeedFL", "WheelSpeedFR", "WheelSpeedRL", "WheelSpeedRR")
        },
        "TRANSMISSION_DATA": {"GearPosition": 3, "TurbineSpeed": 1990.0},
        "BRAKE_DATA": {"BrakePressure": 0.0},
    }
    lines = []
    for k in range(300):
        t = k * 0.01
        for name, packer in packers.items():
            if name != "ENGINE_DATA" and k % 2:
                continue
            vals = dict(values[name])
            if name == "WHEEL_SPEEDS":
                vals = {n: v + 0.01 * k for n, v in vals.items()}  # payloads change
            payload = packer.pack(vals)
            lines.append(candump_line(t, "can0", packer.frame_id, payload, False))
    log = tmp_path / "hand.log"
    log.write_text("".join(lines))
    strict = replay([log], config)
    assert strict.rejects[("ENGINE_DATA", "bad_checksum")] == 300
    assert strict.valid_estimates == 0
    assert "integrity: strict" in strict.format()
    lenient = replay([log], config, integrity="lenient")
    assert lenient.frames_rejected == 0
    assert lenient.lenient_failures[("ENGINE_DATA", "bad_checksum")] == 300
    text = lenient.format()
    assert "integrity: LENIENT (--integrity lenient)" in text and "were used anyway" in text
