"""The example DBC: loads strictly, matches the shared types, and is the one bundled."""

from __future__ import annotations

import logging
import re
import subprocess
import sys
from pathlib import Path

import pytest

from gradientd.can.codec import OutputEncoder
from gradientd.can.dbc import bundled_dbc_path, load_dbc, parse_dbc, read_dbc
from gradientd.can.forms import GEAR_PRESETS
from gradientd.samples import Estimate, Gear, Status
from gradientd.validate import ConfigError

REPO = Path(__file__).resolve().parents[2]
DBC = REPO / "dbc" / "gradientd.dbc"


def test_example_dbc_loads_strictly_with_cycle_times() -> None:
    db = load_dbc(DBC)
    for message in db.messages:
        assert message.cycle_time, f"{message.name} has no GenMsgCycleTime"


def test_gradient_status_values_are_the_status_enum() -> None:
    db = load_dbc(DBC)
    status = db.get_message_by_name("GRADIENTD_OUTPUT").get_signal_by_name("GradientStatus")
    assert {int(k): str(v) for k, v in status.choices.items()} == {s.value: s.name for s in Status}


def test_gear_value_table_is_the_paper_preset() -> None:
    db = load_dbc(DBC)
    gear = db.get_message_by_name("TRANSMISSION_DATA").get_signal_by_name("GearPosition")
    names = {int(k): str(v) for k, v in gear.choices.items()}
    paper = GEAR_PRESETS["paper"]
    assert set(paper) <= set(names)
    assert names[next(c for c, g in paper.items() if g == Gear.REVERSE)] == "REVERSE"
    assert names[next(c for c, g in paper.items() if g == Gear.SHIFTING)] == "SHIFT_IN_PROGRESS"


def test_bundled_dbc_is_the_repository_file() -> None:
    # One copy only: the package reads dbc/ of the checkout (the wheel carries it as
    # gradientd/_data/dbc/, tests/test_install.py).
    assert bundled_dbc_path() == DBC
    assert not list((REPO / "gradientd").rglob("*.dbc"))


def test_errors_name_the_file_and_line(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as info:
        load_dbc(tmp_path / "none.dbc")
    assert str(info.value).startswith(f"{tmp_path / 'none.dbc'}: cannot read DBC")
    with pytest.raises(ConfigError, match=r"^x\.dbc:4: invalid DBC: Invalid syntax at line 4"):
        parse_dbc('VERSION ""\n\nBO_ 1 A: 8 X\n SG_ s : 0|8@1+ (1,0) [0|1 "" X\n', "x.dbc")
    with pytest.raises(ConfigError, match=r"^x\.dbc:2: invalid DBC: The signal s does not fit"):
        parse_dbc('VERSION ""\nBO_ 1 A: 1 X\n SG_ s : 0|16@1+ (1,0) [0|1] "" X\n', "x.dbc")
    with pytest.raises(ConfigError, match="defines no messages"):
        parse_dbc('VERSION ""\n', "x.dbc")


def _cantools_decode(log_text: str) -> str:
    result = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", "--single-line", str(DBC)],
        input=log_text,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    return result.stdout


@pytest.mark.slow
def test_cantools_decode_reads_output_frames(jaguar) -> None:
    can, _ = jaguar
    encoder = OutputEncoder(can.db, can)
    lines = []
    for k, est in enumerate(
        [
            Estimate(0.0, 2.34, True, Status.VALID, grade_std_deg=0.2, mass_kg=1950.0),
            Estimate(0.02, -1.5, True, Status.VALID),
            Estimate(0.04, 3.0, False, Status.SHIFT_IN_PROGRESS),
        ]
    ):
        payload = encoder.encode(est).hex().upper()
        lines.append(f"({1700000000 + k * 0.02:.6f}) can0 {encoder.frame_id:03X}#{payload}\n")
    out = _cantools_decode("".join(lines)).splitlines()
    assert len(out) == 3
    assert "GRADIENTD_OUTPUT(RoadGradient: 2.34 deg, GradientStatus: VALID" in out[0]
    assert "GradientStdDev: 0.2 deg, EstimatedMass: 1950 kg" in out[0]
    assert "GradientSource: FORCE_BALANCE" in out[0]
    assert "OutputCounter: 0" in out[0]
    assert "RoadGradient: -1.5 deg, GradientStatus: VALID" in out[1]
    assert "RoadGradient: 0.0 deg, GradientStatus: SHIFT_IN_PROGRESS" in out[2]
    assert "OutputCounter: 2" in out[2]


# -- real files: what the config uses is strict, unrelated broken messages are skipped ------

GOOD = 'BO_ 100 GOOD: 8 X\n SG_ a : 0|8@1+ (1,0) [0|255] "" X\n'
BROKEN = {
    # name: (DBC text of a broken message, what the reason says)
    "OVERLAP": (
        'BO_ 101 OVERLAP: 8 X\n SG_ b : 0|8@1+ (1,0) [0|255] "" X\n'
        ' SG_ c : 4|8@1+ (1,0) [0|255] "" X\n',
        "overlapping",
    ),
    # beyond 29 bits (0x800-0x1FFFFFFF unflagged is opendbc's 29-bit ID: read as extended)
    "WIDE_ID": ('BO_ 1073741824 WIDE_ID: 8 X\n SG_ d : 0|8@1+ (1,0) [0|255] "" X\n', "11 bits"),
    "LONG": ('BO_ 102 LONG: 100000 X\n SG_ e : 0|8@1+ (1,0) [0|255] "" X\n', "64 bytes"),
    "BADSIG": ('BO_ 103 BADSIG: 8 X\n SG_ 0_f : 0|8@1+ (1,0) [0|255] "" X\n', "identifier"),
    "NOFIT": ('BO_ 104 NOFIT: 1 X\n SG_ g : 0|16@1+ (1,0) [0|255] "" X\n', "does not fit"),
}


def broken_dbc() -> str:
    parts = ['VERSION ""\n', GOOD] + [text for text, _ in BROKEN.values()]
    parts.append('CM_ "an unterminated comment\n')  # cantools stumbles on the next keyword
    parts.append('CM_ SG_ 100 a "fine";\n')
    parts.append('VAL_ 100 nosuch 0 "A" 1 "B" ;\n')  # a value table of no signal
    return "".join(parts)


def test_unrelated_broken_messages_are_skipped_with_their_reason(tmp_path: Path) -> None:
    path = tmp_path / "real.dbc"
    path.write_text(broken_dbc())
    dbc = read_dbc(path)
    assert [m.name for m in dbc.db.messages if m.name not in dbc.skipped] == ["GOOD"]
    for name, (_, why) in BROKEN.items():
        assert why in dbc.skipped[name], (name, dbc.skipped)
    text = path.read_text().splitlines()
    assert dbc.lines["WIDE_ID"] == text.index("BO_ 1073741824 WIDE_ID: 8 X") + 1
    warning = dbc.warning(["GOOD"])
    assert warning == (
        f"real.dbc: {len(BROKEN)} message(s) the config does not map cannot be used and are "
        "skipped (listed by `gradientd check-config`, or with --debug)"
    )
    details = dbc.details(["GOOD", "LONG"])
    assert [d.split(" ")[0] for d in details] == [n for n in BROKEN if n != "LONG"]
    assert details[0].startswith(f"OVERLAP (real.dbc:{dbc.lines['OVERLAP']}): The signals")
    dbc.require(["GOOD"])  # the used message is fine
    with pytest.raises(ConfigError) as info:
        dbc.require(["OVERLAP"], {"OVERLAP": "from signals.x.message"})
    assert str(info.value).startswith(f"{path}:{text.index('BO_ 101 OVERLAP: 8 X') + 1}: ")
    assert "message OVERLAP cannot be used" in str(info.value)
    # load_dbc loads what a config could use of the file (it once refused the whole file)
    assert [m.name for m in load_dbc(path).messages] == ["GOOD"]
    with pytest.raises(ConfigError):
        parse_dbc(path.read_text(), path)  # the strict parse of the whole text


def test_a_config_mapping_a_broken_message_is_refused_naming_it(tmp_path: Path, caplog) -> None:
    from gradientd.can.can_section import parse_can
    from gradientd.validate import parse_yaml

    text = DBC.read_text().replace(
        "BO_ 224 INCLINOMETER: 4 INC\n",
        'BO_ 224 INCLINOMETER: 4 INC\n SG_ Bad : 0|8@1+ (1,0) [0|1] "" X\n',
    )  # overlaps InclinationAngle
    (tmp_path / "car.dbc").write_text(text)
    config = (REPO / "configs" / "jaguar-xkr.yaml").read_text()
    config = config.replace("  dbc: gradientd:gradientd.dbc", "  dbc: car.dbc")
    root = parse_yaml(config, tmp_path / "car.yaml")
    with pytest.raises(
        ConfigError,
        match=r"car\.dbc:\d+: message INCLINOMETER cannot be used: "
        r"The signals \w+ and \w+ are overlapping \(from signals\.inclinometer",
    ):
        parse_can(root.section("can"), root.section("signals"), tmp_path)
    # unmapped, the same DBC loads and the skipped message is named in one warning line
    config = re.sub(r"\n  inclinometer:.*\n(    .*\n)+", "\n", config)
    root = parse_yaml(config, tmp_path / "car.yaml")
    with caplog.at_level(logging.DEBUG, logger="gradientd"):
        parse_can(root.section("can"), root.section("signals"), tmp_path)
    (record,) = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert record.getMessage().startswith("car.dbc: 1 message(s) the config does not map")
    (detail,) = [r for r in caplog.records if r.levelno == logging.DEBUG and "skipped" in r.msg]
    assert detail.getMessage().startswith("skipped: INCLINOMETER (car.dbc:")
    assert "\n" not in record.getMessage()


def test_unparseable_dbc_is_one_line_naming_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "x.dbc"
    path.write_text("vehicle:\n  mass_kg: 1950\n")  # a YAML file given as the DBC
    with pytest.raises(ConfigError) as info:
        read_dbc(path)
    assert str(info.value).startswith(f"{path}:")
    assert info.value.line is not None and "\n" not in str(info.value)
    only_broken = tmp_path / "y.dbc"
    only_broken.write_text('VERSION ""\n' + BROKEN["WIDE_ID"][0])
    with pytest.raises(
        ConfigError, match=r"y\.dbc:2: invalid DBC: none of its 1 messages can be used"
    ):
        read_dbc(only_broken)
    fifo = tmp_path / "fifo.dbc"
    import os

    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match="not a regular file"):
        read_dbc(fifo)
