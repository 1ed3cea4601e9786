"""DBCs by name (opendbc's generated ones included), includes, and several files per config."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from gradientd.can.can_section import parse_can
from gradientd.can.dbc import read_dbc
from gradientd.can.dbc_sources import SourceError, difference, generated_names, resolve
from gradientd.can.dbc_text import opendbc_dir
from gradientd.validate import ConfigError, parse_yaml

needs_opendbc = pytest.mark.skipif(
    importlib.util.find_spec("opendbc") is None, reason="opendbc is not installed"
)


def _layout(db) -> dict:
    """What decoding depends on, per message: name, length, every signal's layout."""
    return {
        (m.frame_id, bool(m.is_extended_frame)): (
            m.name,
            m.length,
            m.cycle_time,
            sorted(
                (s.name, s.start, s.length, s.byte_order, s.is_signed, s.scale, s.offset,
                 s.minimum, s.maximum, tuple(sorted((s.choices or {}).items())))
                for s in m.signals
            ),
        )
        for m in db.messages
    }  # fmt: skip


@pytest.mark.slow
@needs_opendbc
def test_every_generated_dbc_loads_by_name_as_opendbcs_generator_makes_it() -> None:
    from opendbc import get_generated_dbcs

    generated = get_generated_dbcs()
    assert len(generated) >= 36
    assert set(generated_names()) == {f"{n}.dbc" for n in generated}
    for name, text in sorted(generated.items()):
        source = resolve(f"opendbc:{name}.dbc", ".")
        mine = source.read()
        theirs = read_dbc(Path("/nonexistent") / f"{name}.dbc", text)
        assert _layout(mine.db) == _layout(theirs.db), name
        assert set(mine.skipped) == set(theirs.skipped), name
        assert len(mine.db.messages) > len(mine.skipped) >= 0


@needs_opendbc
def test_a_template_of_opendbcs_generator_loads_with_its_parts() -> None:
    source = resolve("opendbc:generator/toyota/toyota_new_mc_pt.dbc", ".")
    dbc = source.read()
    names = {m.name for m in dbc.db.messages}
    assert {"WHEEL_SPEEDS", "GEAR_PACKET", "BRAKE_MODULE"} <= names  # from _toyota_2017.dbc
    assert [Path(f).name for f in dbc.includes] == [
        "_toyota_2017.dbc",
        "_toyota_adas_standard.dbc",
    ]
    # a message of an included file is located in that file
    assert Path(dbc.files["WHEEL_SPEEDS"]).name == "_toyota_2017.dbc"
    line = dbc.lines["WHEEL_SPEEDS"]
    text = (opendbc_dir() / "generator" / "toyota" / "_toyota_2017.dbc").read_text()
    assert text.splitlines()[line - 1].startswith("BO_ 170 WHEEL_SPEEDS:")


@needs_opendbc
def test_the_ram_made_by_a_generator_script_loads() -> None:
    dbc = resolve("opendbc:chrysler_ram_dt_generated.dbc", ".").read()
    assert dbc.db.get_message_by_name("ESP_8").frame_id == 121  # the Ram's ID, not 284
    assert any("made by opendbc's generator" in f for f in dbc.includes)


@needs_opendbc
def test_unknown_names_are_refused_with_close_matches() -> None:
    with pytest.raises(SourceError, match=r"opendbc has no toyota_nodsu_generated\.dbc "
                       r"\(did you mean toyota_nodsu_pt_generated\.dbc"):  # fmt: skip
        resolve("opendbc:toyota_nodsu_generated.dbc", ".")
    with pytest.raises(SourceError, match="gradientd bundles no"):
        resolve("gradientd:nope.dbc", ".")
    with pytest.raises(SourceError, match="DBC file not found"):
        resolve("nope.dbc", "/tmp")


HEAD = 'VERSION ""\n\nBS_:\n\nBU_: X\n\n'
WHEELS = 'BO_ 256 WHEELS: 8 X\n SG_ SPEED : 0|16@1+ (0.01,0) [0|300] "km/h" X\n\n'


def test_includes_of_own_files_are_followed_with_file_and_line(tmp_path: Path) -> None:
    (tmp_path / "parts").mkdir()
    (tmp_path / "parts" / "chassis.dbc").write_text(HEAD + WHEELS)
    (tmp_path / "car.dbc").write_text(
        'CM_ "IMPORT parts/chassis.dbc";\n'
        + HEAD
        + 'BO_ 512 ENGINE: 8 X\n SG_ RPM : 0|16@1+ (1,0) [0|8000] "rpm" X\n\n'
        + 'VAL_ 256 SPEED 0 "STOP" ;\n'  # a value table for a message of the included file
    )
    dbc = read_dbc(tmp_path / "car.dbc")
    assert {m.name for m in dbc.db.messages} == {"WHEELS", "ENGINE"}
    assert dbc.db.get_message_by_name("WHEELS").get_signal_by_name("SPEED").choices == {0: "STOP"}
    assert dbc.files["WHEELS"].endswith("chassis.dbc") and dbc.lines["WHEELS"] == 7
    assert dbc.lines["ENGINE"] == 8 and "ENGINE" not in dbc.files  # the IMPORT line kept
    # an error in the included file names that file and its line
    (tmp_path / "parts" / "chassis.dbc").write_text(HEAD + WHEELS + "BO_ 300 BAD: 8 X\n SG_ x 1\n")
    dbc = read_dbc(tmp_path / "car.dbc")
    assert dbc.skipped["BAD"].startswith("chassis.dbc line 11: invalid syntax"), dbc.skipped
    (tmp_path / "parts" / "chassis.dbc").write_text("vehicle:\n  mass_kg: 1\n")  # not a DBC
    with pytest.raises(ConfigError) as info:
        read_dbc(tmp_path / "car.dbc")
    assert str(info.value).startswith(f"{tmp_path / 'parts' / 'chassis.dbc'}:1: invalid DBC")
    # a missing include, a cycle
    (tmp_path / "parts" / "chassis.dbc").write_text('CM_ "IMPORT ../car.dbc";\n' + HEAD + WHEELS)
    with pytest.raises(ConfigError, match=r"chassis\.dbc:1: IMPORT \.\./car\.dbc: it includes"):
        read_dbc(tmp_path / "car.dbc")
    (tmp_path / "parts" / "chassis.dbc").unlink()
    with pytest.raises(ConfigError, match=r"car\.dbc:1: IMPORT parts/chassis\.dbc: no such file"):
        read_dbc(tmp_path / "car.dbc")


CONFIG = """
can:
  dbc: [powertrain.dbc, chassis.dbc]
  output_dbc: gradientd:gradientd.dbc
signals:
  vehicle_speed: {message: WHEELS, signal: SPEED}
  engine_torque: {message: ENGINE, signal: TQ}
  gear: {message: ENGINE, signal: GEAR, gears: {1: 1, 2: 2}}
  brake_pressure: {message: BRAKES, signal: PRESSURE}
"""
ENGINE = (
    'BO_ 512 ENGINE: 8 X\n SG_ TQ : 0|16@1- (0.1,0) [-500|1000] "Nm" X\n'
    ' SG_ GEAR : 16|4@1+ (1,0) [0|15] "" X\n\n'
)
BRAKES = 'BO_ 768 BRAKES: 8 X\n SG_ PRESSURE : 0|16@1+ (0.01,0) [0|300] "bar" X\n\n'


def _config(tmp_path: Path, powertrain: str, chassis: str):
    (tmp_path / "powertrain.dbc").write_text(HEAD + powertrain)
    (tmp_path / "chassis.dbc").write_text(HEAD + chassis)
    root = parse_yaml(CONFIG, tmp_path / "car.yaml")
    return parse_can(root.section("can"), root.section("signals"), tmp_path)


def test_several_dbc_files_are_one_database(tmp_path: Path) -> None:
    # WHEELS in both, identically: one message
    can, smap = _config(tmp_path, ENGINE + WHEELS, WHEELS + BRAKES)
    assert set(smap.messages) == {"WHEELS", "ENGINE", "BRAKES"}
    assert [p.name for p in can.dbc_files] == ["powertrain.dbc", "chassis.dbc"]
    assert can.db.get_message_by_name("BRAKES").frame_id == 768


def test_two_files_defining_one_id_differently_are_refused_naming_both(tmp_path: Path) -> None:
    other = WHEELS.replace("(0.01,0)", "(0.1,0)")
    with pytest.raises(ConfigError) as info:
        _config(tmp_path, ENGINE + WHEELS, other + BRAKES)
    text = str(info.value)
    assert "\n" not in text
    assert "powertrain.dbc:11 and chassis.dbc:7 define ID 0x100 differently" in text, text
    assert "signal SPEED laid out or scaled differently" in text
    assert "(from signals.vehicle_speed.message" in text
    # another name on the same ID
    with pytest.raises(ConfigError, match=r"define ID 0x100 differently \(named WHEELS and W2\)"):
        _config(tmp_path, ENGINE + WHEELS, WHEELS.replace("WHEELS", "W2") + BRAKES)
    # a conflict on a message the config does not map: it loads, the message unusable
    spare = 'BO_ 1000 SPARE: 2 X\n SG_ A : 0|8@1+ (1,0) [0|255] "" X\n\n'
    can, _ = _config(tmp_path, ENGINE + WHEELS + spare, BRAKES + spare.replace("2 X", "3 X"))
    assert can.db.get_message_by_name("SPARE").length == 2


def test_difference_names_what_differs() -> None:
    import cantools

    a = cantools.database.load_string(HEAD + WHEELS, database_format="dbc").messages[0]
    b = cantools.database.load_string(HEAD + WHEELS.replace(": 8 X", ": 6 X"), "dbc").messages[0]
    assert difference(a, a) is None
    assert difference(a, b) == "8 and 6 bytes long"


def test_opendbcs_spellings_cantools_refuses_are_read_as_opendbc_reads_them(tmp_path) -> None:
    """`(.25,-500)` (no leading zero: the Ram's ECM_TRQ) and a value table without its `;`
    (the Ram's VAL_ 131: it cost ESP_1 and its brake switch) lose nothing but the table."""
    path = tmp_path / "ram.dbc"
    path.write_text(
        HEAD
        + 'BO_ 181 ECM_TRQ: 8 XXX\n SG_ MAXQ : 4|13@0+ (.25,-500) [-500|1547.5] "NM" XXX\n\n'
        + 'BO_ 131 ESP_1: 8 XXX\n SG_ Brake_Pedal_State : 2|2@1+ (1,0) [0|3] "" XXX\n'
        + ' SG_ ACC_OFF_REQ : 39|2@0+ (1,0) [0|3] "" XXX\n\n'
        + 'VAL_ 131 ACC_OFF_REQ 2 "PERMANENT" 1 "TEMPORARY" 0 "NONE"\n'
        + 'VAL_ 181 MAXQ 0 "ZERO" ;\n'
    )
    dbc = read_dbc(path)
    assert dbc.skipped == {}
    assert dbc.db.get_message_by_name("ECM_TRQ").get_signal_by_name("MAXQ").scale == 0.25
    assert dbc.db.get_message_by_name("ESP_1").get_signal_by_name("ACC_OFF_REQ").choices is None
    assert any("VAL_ statement dropped" in note for note in dbc.notes), dbc.notes
