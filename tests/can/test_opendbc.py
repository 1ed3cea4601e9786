"""A real car's database from opendbc (Opel Omega 2001, Motorola signals) through a config only."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import cantools
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gradientd.can.can_section import parse_can
from gradientd.can.codec import FrameDecoder, OutputEncoder
from gradientd.can.logs import LogStats, read_frames
from gradientd.samples import Estimate, Signal, Status
from gradientd.validate import ConfigError, load_yaml, parse_yaml

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "configs" / "opel-omega-2001.yaml"

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("opendbc") is None,
    reason="opendbc is not installed (it is a test dependency: pip install -e '.[test]')",
)


@pytest.fixture(scope="module")
def opel():
    root = load_yaml(CONFIG)
    return parse_can(root.section("can"), root.section("signals"), CONFIG.parent)


def test_config_loads_against_opendbc(opel) -> None:
    can, smap = opel
    assert can.dbc_path.name == "opel_omega_2001.dbc" and "opendbc" in can.dbc_path.parts
    assert can.output_dbc_path.name == "gradientd.dbc"
    assert smap.receive_ids == {0x300, 0x1A0, 0x2E0, 0x3E0, 0x280}
    assert smap.staleness_s[Signal.GEAR] == 0.5
    assert smap.staleness_s[Signal.VEHICLE_SPEED] == 0.5  # staleness_default_s: no cycle time


def test_frames_encoded_with_cantools_decode_to_samples(opel) -> None:
    can, smap = opel
    db = cantools.database.load_file(str(can.dbc_path))  # the car's own encoder, as it were
    decoder = FrameDecoder(can.db, smap, can_settings=can)
    wheels = db.get_message_by_name("ABS_WheelSpeed")
    payload = wheels.encode(
        {
            "FrontLeftWheelSpeed": 72.0,
            "FrontRightWheelSpeed": 72.2,
            "RearLeftWheelSpeed": 71.9,
            "RearRightWheelSpeed": 72.1,
            "FrontLeftWheelErrorFlag": 0,
            "FrontRightWheelErrorFlag": 0,
            "RearLeftWheelErrorFlag": 0,
            "RearRightWheelErrorFlag": 0,
        }
    )
    (speed,) = decoder.decode(wheels.frame_id, payload, 1.0)
    expected = (
        sum(
            wheels.decode(payload)[n]
            for n in (
                "FrontLeftWheelSpeed",
                "FrontRightWheelSpeed",
                "RearLeftWheelSpeed",
                "RearRightWheelSpeed",
            )
        )
        / 4
        / 3.6
    )
    assert speed.signal is Signal.VEHICLE_SPEED
    assert speed.value == pytest.approx(expected, rel=1e-12)
    assert speed.value == pytest.approx(20.0, abs=0.112 / 3.6)

    ecu = db.get_message_by_name("ECU_Data1")
    payload = ecu.encode(
        {"RPM": 2450, "TorqueResponse": 100, "TorqueLost": 0, "APP": 30, "TorqueRequest": 0}
    )
    samples = {s.signal: s.value for s in decoder.decode(ecu.frame_id, payload, 1.01)}
    assert samples == {Signal.ENGINE_SPEED: 2450.0, Signal.ENGINE_TORQUE: pytest.approx(160.0)}

    tcu = db.get_message_by_name("TCU_Data3")
    for name, gear in (("1", 1), ("3", 3), ("4", 4)):
        values = {s.name: 0 for s in tcu.signals} | {"CurrentGear": name}
        (s,) = decoder.decode(tcu.frame_id, tcu.encode(values), 1.02)
        assert (s.signal, s.value) == (Signal.GEAR, float(gear))
    raw_code_2 = tcu.encode({s.name: 0 for s in tcu.signals} | {"CurrentGear": 2})
    assert decoder.decode(tcu.frame_id, raw_code_2, 1.03) == []  # not in the value table
    assert decoder.rejected_total == 0


def test_output_frame_comes_from_gradientd_dbc(opel) -> None:
    can, _ = opel
    encoder = OutputEncoder(can.db, can)
    assert encoder.frame_id == 0x3A0
    payload = encoder.encode(Estimate(0.0, 1.5, True, Status.VALID))
    out = can.output_database.decode_message(0x3A0, payload)
    assert out["RoadGradient"] == pytest.approx(1.5)


def test_candump_log_of_the_car_is_read_with_the_id_prefilter(opel, tmp_path: Path) -> None:
    can, smap = opel
    db = cantools.database.load_file(str(can.dbc_path))
    rpm = db.get_message_by_name("ECU_Data1")
    lines = []
    for k in range(100):
        payload = rpm.encode({s.name: 0 for s in rpm.signals} | {"RPM": 1000 + k})
        lines.append(f"({k * 0.01:.6f}) can0 1A0#{payload.hex().upper()}")
        lines.append(f"({k * 0.01 + 0.001:.6f}) can0 181#0011223344556677")  # SAS: unmapped
    (tmp_path / "omega.log").write_text("\n".join(lines) + "\n")
    decoder = FrameDecoder(can.db, smap, can_settings=can)
    stats = LogStats()
    samples = [
        s
        for t, fid, ext, data in read_frames(tmp_path / "omega.log", decoder.keys, stats)
        for s in decoder.decode(fid, data, t, ext)
    ]
    assert stats.frames == 200 and stats.passed == 100
    rpms = [s.value for s in samples if s.signal is Signal.ENGINE_SPEED]
    assert rpms == [1000.0 + k for k in range(100)]


def test_output_id_collision_with_the_cars_dbc_is_refused(tmp_path: Path) -> None:
    text = CONFIG.read_text().replace(
        "output_message: GRADIENTD_OUTPUT", "output_message: GRADIENTD_OUTPUT\n  x: 1"
    )
    with pytest.raises(ConfigError, match="unknown key"):
        root = parse_yaml(text, tmp_path / "c.yaml")
        parse_can(root.section("can"), root.section("signals"), tmp_path)
    text = CONFIG.read_text().replace("output_dbc: gradientd:gradientd.dbc", "output_dbc: x.dbc")
    (tmp_path / "x.dbc").write_text(
        'VERSION ""\nBO_ 768 GRADIENTD_OUTPUT: 8 X\n'
        ' SG_ RoadGradient : 0|16@1- (0.01,0) [-90|90] "deg" X\n'
        ' SG_ GradientStatus : 16|4@1+ (1,0) [0|15] "" X\n'
    )
    root = parse_yaml(text, tmp_path / "c.yaml")
    with pytest.raises(ConfigError, match="ABS_WheelSpeed's in the car's DBC"):
        parse_can(root.section("can"), root.section("signals"), tmp_path)


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_mapped_signals_round_trip_through_cantools(opel, data) -> None:
    can, smap = opel
    db = can.db
    decoder = FrameDecoder(db, smap, can_settings=can)
    for mm in smap.messages.values():
        message = db.get_message_by_name(mm.name)
        values = {}
        for sig in message.signals:
            bits_lo, bits_hi = (
                (-(2 ** (sig.length - 1)), 2 ** (sig.length - 1) - 1)
                if sig.is_signed
                else (0, 2**sig.length - 1)
            )
            lo, hi = bits_lo, bits_hi  # raw, within the DBC range where it gives one
            if sig.minimum is not None:
                lo = max(lo, math.ceil((sig.minimum - sig.offset) / sig.scale - 1e-9))
            if sig.maximum is not None:
                hi = min(hi, math.floor((sig.maximum - sig.offset) / sig.scale + 1e-9))
            raw = data.draw(st.integers(lo, max(lo, hi)), label=sig.name)
            values[sig.name] = raw * sig.scale + sig.offset
        payload = message.encode(values, strict=False)
        decoded = decoder.decode_physical(mm.frame_id, payload)
        reference = message.decode(payload, decode_choices=False)
        for name in mm.dbc_signals:
            scale = message.get_signal_by_name(name).scale
            assert decoded[name] == pytest.approx(reference[name], abs=1e-9)
            assert abs(decoded[name] - values[name]) <= scale / 2 + 1e-9


# The ten opendbc DBCs cantools refused only for strictness (issue #12, 0.3.1), and the
# message in each that stays unusable.
STRICT_ONLY = {
    "FORD_CADS_64.dbc": "MRR_Detection_022",
    "gm_global_a_lowspeed_1818125.dbc": "Unlock_Key_Store_Crypt_2_LS",
    "gwm_haval_h6_phev_2024.dbc": "CAR_OVERALL_SIGNALS",
    "hongqi_hs5.dbc": "ABS_3",
    "hyundai_i30_2014.dbc": "EMS2",
    "mazda_3_2019.dbc": "CAM_KEEP_ALIVE_1",
    "nissan_xterra_2011.dbc": "ABS_1",
    "volvo_v40_2017_pt.dbc": "FSM5",
    "vw_mqb.dbc": "PLA_01",
    "vw_pq.dbc": "Slave_1",
}


@pytest.mark.slow
def test_every_opendbc_dbc_loads() -> None:
    from gradientd.can.dbc import read_dbc
    from gradientd.can.dbc_text import opendbc_dir as _opendbc_dir

    folder = _opendbc_dir()
    paths = sorted(folder.glob("*.dbc"))
    assert len(paths) >= 58
    loaded, refused = {}, {}
    for path in paths:
        try:
            loaded[path.name] = read_dbc(path)
        except ConfigError as exc:
            refused[path.name] = str(exc)
    assert refused == {}
    for name, message in STRICT_ONLY.items():
        dbc = loaded[name]
        assert message in dbc.skipped
        assert len(dbc.db.messages) > len(dbc.skipped)
    # gm_global_a_lowspeed: every ID is a 29-bit one written without the extended flag,
    # as opendbc's parser and packer take it: read as the extended frames they are
    lowspeed = loaded["gm_global_a_lowspeed.dbc"]
    assert lowspeed.skipped == {} and len(lowspeed.db.messages) == 13
    assert all(m.is_extended_frame and m.frame_id > 0x7FF for m in lowspeed.db.messages)
    assert any("29-bit" in note for note in lowspeed.notes)
    # the mapped messages of real cars load strictly even where the file has broken parts
    assert "ESP_05" not in loaded["vw_mqb.dbc"].skipped
    assert "EMS11" not in loaded["hyundai_kia_generic.dbc"].skipped
