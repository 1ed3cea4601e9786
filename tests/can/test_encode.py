"""gradientd.can.encode: logical inputs -> any config's frames, the inverse of the decoder.

Each signal form is encoded from known input values and decoded back by the strict
FrameDecoder (counters and checksums by the config's scheme); the `subtract:` form of
the mapping; multiplexed pages in MessagePacker; the alternative-ID output DBC.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from gradientd.can.can_section import parse_can
from gradientd.can.codec import FrameDecoder, MessagePacker
from gradientd.can.dbc import load_dbc
from gradientd.can.encode import EncodeError, _Series, encode_drive, protections
from gradientd.can.logs import read_frames, write_drive_log
from gradientd.samples import Gear, Signal
from gradientd.validate import ConfigError, parse_yaml

ROOT = Path(__file__).resolve().parents[2]

DBC = """VERSION ""

NS_ :

BS_:

BU_: ECU

BO_ 256 MSG: 8 ECU
 SG_ Value : 0|12@1+ (0.5,-100) [-100|1947.5] "Nm" ECU
 SG_ Friction : 12|8@1+ (1,0) [0|255] "Nm" ECU
 SG_ Sign : 20|1@1+ (1,0) [0|1] "" ECU
 SG_ Qual : 21|1@1+ (1,0) [0|1] "" ECU
 SG_ Gear : 24|4@1+ (1,0) [0|15] "" ECU
 SG_ Slip : 32|12@1+ (1,0) [0|4095] "rpm" ECU
 SG_ Counter : 48|4@1+ (1,0) [0|15] "" ECU
 SG_ Checksum : 56|8@1+ (1,0) [0|255] "" ECU

BO_ 257 MUXED: 8 ECU
 SG_ Page M : 0|2@1+ (1,0) [0|3] "" ECU
 SG_ Other m0 : 8|16@1+ (1,0) [0|65535] "" ECU
 SG_ Speed m1 : 8|16@1+ (0.01,0) [0|655.35] "km/h" ECU
 SG_ Brake m1 : 24|8@1+ (0.1,0) [0|25.5] "bar" ECU

BO_ 928 GRADIENTD_OUTPUT: 8 ECU
 SG_ RoadGradient : 0|16@1- (0.01,0) [-90|90] "deg" ECU
 SG_ GradientStatus : 16|4@1+ (1,0) [0|15] "" ECU
"""

SIGNALS = """
can:
  dbc: car.dbc
  integrity: {scheme: gradientd, messages: {MUXED: unprotected}}
signals:
  vehicle_speed: {message: MUXED, signal: Speed}
  brake_pressure: {message: MUXED, signal: Brake}
  engine_torque:
    message: MSG
    signal: Value
    subtract: Friction
    valid_signal: Qual
    invalid_values: [1]
  tc_slip: {message: MSG, signal: Slip, sign_signal: Sign}
  gear:
    message: MSG
    signal: Gear
    gears: {0: neutral, 1: 1, 2: 2, 3: 3, 7: reverse}
"""


@dataclasses.dataclass(frozen=True)
class _Drive:
    messages: dict[str, Any]


def _mapping(tmp: Path, signals: str = SIGNALS) -> tuple[Any, Any]:
    (tmp / "car.dbc").write_text(DBC)
    root = parse_yaml(signals, tmp / "car.yaml")
    return parse_can(root.section("can"), root.section("signals"), tmp)


def _series() -> dict[Signal, _Series]:
    t = np.arange(0.0, 4.0, 0.02)
    n = t.size
    torque = np.linspace(-60.0, 300.0, n)
    torque[50:55] = np.nan  # the sender says: invalid
    gear = np.full(n, 2.0)
    gear[100:110] = float(Gear.SHIFTING)  # a shift from 2nd ...
    gear[110:] = 3.0  # ... to 3rd
    return {
        Signal.VEHICLE_SPEED: _Series(t, np.linspace(0.0, 30.0, n), None),
        Signal.BRAKE_PRESSURE: _Series(t, np.linspace(0.0, 20.0, n), None),
        Signal.ENGINE_TORQUE: _Series(t, torque, None),
        Signal.TC_SLIP: _Series(t, np.linspace(-200.0, 200.0, n), None),
        Signal.GEAR: _Series(t, gear, None),
    }


def _roundtrip(tmp: Path, shift_gear: str = "next") -> tuple[dict[Signal, list[Any]], Any]:
    can, smap = _mapping(tmp)
    series = _series()
    encoded = encode_drive(_Drive({}), smap, series=series, shift_gear=shift_gear, db=can.db)
    log = tmp / "car.log"
    config = SimpleNamespace(can=can, signals=smap)
    write_drive_log(encoded, can.db, log, protections=protections(config))
    decoder = FrameDecoder(can.db, smap, can_settings=can)
    out: dict[Signal, list[Any]] = {}
    for t_s, frame_id, ext, data in read_frames(log):
        for s in decoder.decode(frame_id, data, t_s, ext):
            out.setdefault(s.signal, []).append(s)
    assert decoder.rejects == {}, decoder.rejects
    return out, series


def test_every_form_decodes_back_to_its_input(tmp_path: Path) -> None:
    out, series = _roundtrip(tmp_path)
    for signal, resolution in (
        (Signal.VEHICLE_SPEED, 0.01 / 3.6),
        (Signal.BRAKE_PRESSURE, 0.1),
        (Signal.TC_SLIP, 1.0),
        (Signal.ENGINE_TORQUE, 0.5),
    ):
        got = out[signal]
        assert len(got) >= 190  # all but the frames held back at the start of a sequence
        s = series[signal]
        for sample in got:
            want = float(np.interp(sample.t_s, s.t_s, s.value))
            if math.isnan(want):
                assert math.isnan(sample.value)  # invalid stays invalid (the qualifier)
            else:
                assert sample.value == pytest.approx(want, abs=resolution / 2 + 1e-9)
    assert min(s.value for s in out[Signal.TC_SLIP]) < -190  # the sign bit
    torques = [s.value for s in out[Signal.ENGINE_TORQUE] if not math.isnan(s.value)]
    assert min(torques) < -50  # below 0 through `subtract` (Value itself is >= -100)
    assert sum(math.isnan(s.value) for s in out[Signal.ENGINE_TORQUE]) == 5


def test_a_shift_shows_the_gear_being_engaged_or_left(tmp_path: Path) -> None:
    out, _ = _roundtrip(tmp_path, "next")
    gears = {round(s.t_s, 2): s.value for s in out[Signal.GEAR]}
    assert gears[2.0] == 3.0 and gears[1.98] == 2.0  # "next": 3rd from the shift's start
    out, _ = _roundtrip(tmp_path, "last")
    gears = {round(s.t_s, 2): s.value for s in out[Signal.GEAR]}
    assert gears[2.18] == 2.0 and gears[2.2] == 3.0  # "last": 2nd until the shift's end


def test_a_separate_shift_in_progress_bit_is_the_gears_shifting_state(tmp_path: Path) -> None:
    """signals.gear.shifting_signal: a boolean of the gear's message (VW's GE_Schaltablauf)
    makes the gear SHIFTING while it is set, whatever the code; encoded and decoded back."""
    dbc = DBC.replace(' SG_ Qual : 21|1@1+ (1,0) [0|1] "" ECU\n',
                      ' SG_ Qual : 21|1@1+ (1,0) [0|1] "" ECU\n'
                      ' SG_ Shifting : 22|1@1+ (1,0) [0|1] "" ECU\n')  # fmt: skip
    signals = SIGNALS.replace(
        "    gears: {0: neutral, 1: 1, 2: 2, 3: 3, 7: reverse}\n",
        "    gears: {0: neutral, 1: 1, 2: 2, 3: 3, 7: reverse}\n    shifting_signal: Shifting\n",
    )
    (tmp_path / "car.dbc").write_text(dbc)
    root = parse_yaml(signals, tmp_path / "car.yaml")
    can, smap = parse_can(root.section("can"), root.section("signals"), tmp_path)
    (src,) = [s for s in smap.messages["MSG"].sources if s.signal is Signal.GEAR]
    assert src.shift_signal == "Shifting" and src.shift_values == {1.0}
    encoded = encode_drive(_Drive({}), smap, series=_series(), db=can.db)
    assert set(encoded.messages["MSG"].signals["Shifting"]) == {0.0, 1.0}
    log = tmp_path / "car.log"
    config = SimpleNamespace(can=can, signals=smap)
    write_drive_log(encoded, can.db, log, protections=protections(config))
    decoder = FrameDecoder(can.db, smap, can_settings=can)
    gears = {
        round(s.t_s, 2): s.value
        for t_s, fid, ext, data in read_frames(log)
        for s in decoder.decode(fid, data, t_s, ext)
        if s.signal is Signal.GEAR
    }
    assert gears[1.98] == 2.0 and gears[2.0] == float(Gear.SHIFTING) == gears[2.18]
    assert gears[2.2] == 3.0
    gear_line = "    gears: {0: neutral, 1: 1, 2: 2, 3: 3, 7: reverse}\n"
    for text, match in (
        (SIGNALS.replace("    invalid_values: [1]\n", "    invalid_values: [1]\n"
                         "    shifting_signal: Qual\n"), "shifting_signal: applies to the gear"),
        (SIGNALS.replace(gear_line, gear_line + "    shifting_values: [1]\n"),
         "shifting_values: needs shifting_signal"),
        (SIGNALS.replace(gear_line, gear_line + "    shifting_signal: Shiftng\n"),
         r"'Shiftng' is not in message MSG \(did you mean Shifting"),
    ):  # fmt: skip
        root = parse_yaml(text, tmp_path / "car.yaml")
        with pytest.raises(ConfigError, match=match):
            parse_can(root.section("can"), root.section("signals"), tmp_path)


def test_scale_by_needs_the_reference_value(tmp_path: Path) -> None:
    dbc = DBC.replace(
        ' SG_ Friction : 12|8@1+ (1,0) [0|255] "Nm" ECU',
        ' SG_ Friction : 12|8@1+ (10,0) [0|2550] "Nm" ECU',
    ).replace(' SG_ Value : 0|12@1+ (0.5,-100) [-100|1947.5] "Nm" ECU',
              ' SG_ Value : 0|12@1+ (0.05,0) [0|204.75] "%" ECU')  # fmt: skip
    (tmp_path / "car.dbc").write_text(dbc)
    signals = SIGNALS.replace(
        "    subtract: Friction\n    valid_signal: Qual\n    invalid_values: [1]\n",
        "    scale_by: Friction\n",
    )
    _, smap = _mapping_text(tmp_path, signals)
    series = _series()
    series[Signal.ENGINE_TORQUE] = _Series(
        series[Signal.GEAR].t_s, np.linspace(0.0, 300.0, series[Signal.GEAR].t_s.size), None
    )
    with pytest.raises(EncodeError, match="scaled by Friction: give its value"):
        encode_drive(_Drive({}), smap, series=series)
    encoded = encode_drive(_Drive({}), smap, fixed={"Friction": 350.0}, series=series)
    msg = encoded.messages["MSG"]
    assert set(msg.signals["Friction"]) == {350.0}
    # value = Value (%) x 0.01 x Friction (N*m)
    assert msg.signals["Value"][-1] * 0.01 * 350.0 == pytest.approx(300.0 * 199 / 199, rel=1e-6)


def _mapping_text(tmp: Path, signals: str) -> tuple[Any, Any]:
    root = parse_yaml(signals, tmp / "car.yaml")
    return parse_can(root.section("can"), root.section("signals"), tmp)


def test_subtract_form_and_its_errors(tmp_path: Path) -> None:
    can, smap = _mapping(tmp_path)
    src = smap.messages["MSG"].sources[[s.signal for s in smap.messages["MSG"].sources].index(
        Signal.ENGINE_TORQUE)]  # fmt: skip
    assert src.subtract == "Friction" and "Friction" in src.needed
    phys = {"Value": 100.0, "Friction": 30.0, "Qual": 0.0}
    sample = src.sample(1.0, phys)
    assert sample is not None and sample.value == 70.0
    # the compiled extractor says the same
    packer = MessagePacker(can.db.get_message_by_name("MSG"), "gradientd")
    data = packer.pack({"Value": 100.0, "Friction": 30.0, "Gear": 1}, counter=0)
    decoder = FrameDecoder(can.db, smap, can_settings=can, integrity="lenient")
    got = {s.signal: s.value for s in decoder.decode(0x100, data, 0.0)}
    assert got[Signal.ENGINE_TORQUE] == 70.0
    # switched off (no subtract:): the indicated torque alone
    plain = dataclasses.replace(src, subtract=None)
    off = plain.sample(1.0, phys)
    assert off is not None and off.value == 100.0
    bad = SIGNALS.replace("subtract: Friction", "subtract: Slip")
    with pytest.raises(ConfigError, match=r"subtract: Slip is in rpm, Value in Nm: .*same unit"):
        _mapping(tmp_path, bad)
    bad = SIGNALS.replace("subtract: Friction", "subtract: Nope")
    with pytest.raises(ConfigError, match="signal 'Nope' is not in message MSG"):
        _mapping(tmp_path, bad)


def test_packer_packs_only_the_selected_multiplexer_page(tmp_path: Path) -> None:
    (tmp_path / "car.dbc").write_text(DBC)
    db = load_dbc(tmp_path / "car.dbc")
    packer = MessagePacker(db.get_message_by_name("MUXED"), None)
    data = packer.pack({"Page": 1, "Speed": 123.45})
    decoded = db.decode_message("MUXED", data)
    assert decoded["Page"] == 1 and decoded["Speed"] == pytest.approx(123.45)
    data = packer.pack({"Page": 0, "Other": 777})
    assert db.decode_message("MUXED", data)["Other"] == 777


def test_alternative_output_dbc_is_gradientds_output_frame_at_another_id() -> None:
    own = load_dbc(ROOT / "dbc" / "gradientd.dbc").get_message_by_name("GRADIENTD_OUTPUT")
    alt = load_dbc(ROOT / "dbc" / "gradientd-output-0x3a4.dbc").get_message_by_name(
        "GRADIENTD_OUTPUT"
    )
    assert alt.frame_id == 0x3A4 and own.frame_id == 0x3A0
    assert alt.length == own.length and alt.cycle_time == own.cycle_time

    def layout(message: Any) -> list[tuple[Any, ...]]:
        return [
            (s.name, s.start, s.length, s.byte_order, s.is_signed, s.scale, s.offset,
             s.minimum, s.maximum, s.unit, dict(s.choices or {}))
            for s in message.signals
        ]  # fmt: skip

    assert layout(alt) == layout(own)
