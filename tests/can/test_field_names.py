"""Counter and checksum signals under every naming convention opendbc's DBCs use, and a
declared scheme never leaving a mapped message silently unchecked (issue #26 item 2)."""

from __future__ import annotations

import importlib.util
import random
from pathlib import Path
from types import SimpleNamespace

import cantools
import pytest

from gradientd.can.can_section import parse_can
from gradientd.can.field_names import candidates, find, words
from gradientd.can.integrity import Protection, ProtectionSpec, detect_fields
from gradientd.commands.check_config import describe
from gradientd.validate import ConfigError, parse_yaml

needs_opendbc = pytest.mark.skipif(
    importlib.util.find_spec("opendbc") is None, reason="opendbc is not installed"
)


def _sig(name: str, bits: int = 8, start: int = 56, signed: bool = False) -> SimpleNamespace:
    return SimpleNamespace(
        name=name, length=bits, start=start, is_signed=signed, is_float=False,
        multiplexer_ids=None, byte_order="little_endian", scale=1, offset=0,
    )  # fmt: skip


def _role(name: str, bits: int = 8, start: int = 56, length: int = 8) -> str | None:
    found = find(SimpleNamespace(signals=[_sig(name, bits, start)], length=length, name="M"))
    return next((role for role, fs in found.items() if fs), None)


# (signal name, bits, role): every line a name a DBC of opendbc 0.3.1 uses
NAMES = [
    ("CHECKSUM", 8, "checksum"), ("ESP_21_CRC", 8, "checksum"), ("CR_Yrs_Crc1", 8, "checksum"),
    ("Checksumme_Motor_6", 8, "checksum"), ("CF_Mdps_Chksum", 8, "checksum"),
    ("PathCrtnChcksm", 11, "checksum"), ("TirePress_Frame_CkSum", 8, "checksum"),
    ("Check_Sum", 8, "checksum"), ("CHKSM_TORQ_2_DME", 8, "checksum"),
    ("LWI_01_CHK", 8, "checksum"), ("VehVActlEng_No_Cs", 8, "checksum"),
    ("ENGF07SM", 8, "checksum"), ("VSC03SUM", 8, "checksum"), ("SM1D3", 8, "checksum"),
    ("COUNTER", 4, "counter"), ("WHL_SPD_AliveCounter_LSB", 2, "counter"),
    ("VehVActlEng_No_Cnt", 4, "counter"), ("CF_Ems_Alive2", 4, "counter"),
    ("ADAS_CMD_AlvCnt50Val", 8, "counter"), ("ALIV_TORQ_1_DME", 4, "counter"),
    ("CF_Mdps_MsgCount2", 8, "counter"), ("FrtVsnRollCnt2", 2, "counter"),
    ("ESP_21_BZ", 4, "counter"), ("BR1_Zaehler", 4, "counter"), ("CTR", 4, "counter"),
    ("MC_STW_ACTN_RQ", 4, "counter"), ("DSCOUNT", 8, "counter"),
    ("P230_Com_ctGbxCnt2", 4, "counter"), ("CAN_SEQUENCE_NUMBER", 16, "counter"),
    # not a counter or checksum: letters inside other words, flags, sums of other things
    ("P299_Com_bCrCtlInhib", 8, None), ("RmClmCtrlRcrcSetReq", 3, None),
    ("CrsCntAtv", 4, None), ("MsgCntrDsplyOp_D_Rq", 3, None), ("HU_AliveStatus", 2, None),
    ("ApplicationFlashChecksumFault", 1, None), ("DistRollCntAvgDrvn", 8, None),
    ("WheelRotationCnt", 8, None), ("DGN_Verlernzaehler", 8, None), ("SUMMERTM", 8, None),
    ("CF_Clu_ParityBit1", 1, None), ("CTR_CDN_OBD", 16, None),
]  # fmt: skip


@pytest.mark.parametrize(("name", "bits", "role"), NAMES)
def test_naming_conventions(name: str, bits: int, role: str | None) -> None:
    assert _role(name, bits) == role


def test_toyota_reference_checksums_sit_in_the_last_byte() -> None:
    assert _role("VWPSUMFL", 8, start=8) is None  # a wheel-pulse sum in byte 1
    assert _role("ENGF07SM", 8, start=8) is None
    assert _role("ENGF07SM", 8, start=56) == "checksum"
    assert words("CF_Mdps_MsgCount2") == ["cf", "mdps", "msg", "count", "2"]


@needs_opendbc
def test_toyotas_reference_names_are_openpilots_checksums_and_compute_as_opendbc() -> None:
    """Where toyota_2017_ref_pt and openpilot's Toyota DBC describe one ID, the field
    openpilot calls CHECKSUM (or COUNTER) is the one found under its reference name, and
    gradientd's Toyota scheme gives opendbc's Toyota checksum on it."""
    from opendbc.car.toyota.toyotacan import toyota_checksum

    from gradientd.can.dbc_sources import resolve

    ref = resolve("opendbc:toyota_2017_ref_pt.dbc", ".").read().db
    op = resolve("opendbc:toyota_nodsu_pt_generated.dbc", ".").read().db
    rng = random.Random(7)
    pairs = 0
    for m in op.messages:
        try:
            r = ref.get_message_by_frame_id(m.frame_id)
        except KeyError:
            continue
        counter, checksum = detect_fields(r)
        for s in m.signals:
            if s.name not in ("CHECKSUM", "_COUNTER", "COUNTER"):
                continue
            fields = checksum if s.name == "CHECKSUM" else counter
            assert len(fields) == 1, (r.name, s.name)
            mine = r.get_signal_by_name(fields[0])
            assert (mine.start, mine.length) == (s.start, s.length), (r.name, fields)
            pairs += 1
        if checksum:
            prot = Protection(ProtectionSpec("toyota", counter, checksum), r)
            for _ in range(20):
                data = bytearray(rng.randrange(256) for _ in range(r.length))
                filled = prot.fill(data, 0)
                assert filled[-1] == toyota_checksum(r.frame_id, None, bytearray(filled))
                assert prot.checksum_ok(filled)
    assert pairs >= 7


DBC = """VERSION ""
BO_ 100 SPEED: 8 X
 SG_ V : 0|16@1+ (0.01,0) [0|300] "km/h" X
 SG_ CRCX : 56|8@1+ (1,0) [0|255] "" X
BO_ 101 ENGINE: 8 X
 SG_ TQ : 0|16@1- (0.1,0) [-500|1000] "Nm" X
 SG_ GEAR : 16|4@1+ (1,0) [0|15] "" X
 SG_ ENG01SUM : 56|8@1+ (1,0) [0|255] "" X
BO_ 102 BRAKE: 8 X
 SG_ P : 0|16@1+ (0.01,0) [0|300] "bar" X
BO_ 928 GRADIENTD_OUTPUT: 8 X
 SG_ RoadGradient : 0|16@1- (0.01,0) [-90|90] "deg" X
 SG_ GradientStatus : 16|4@1+ (1,0) [0|15] "" X
"""
CONFIG = """
can:
  dbc: car.dbc
  integrity: {scheme: toyota}
signals:
  vehicle_speed: {message: SPEED, signal: V}
  engine_torque: {message: ENGINE, signal: TQ}
  gear: {message: ENGINE, signal: GEAR, gears: {1: 1, 2: 2}}
  brake_pressure: {message: BRAKE, signal: P}
"""


def _parse(tmp_path: Path, text: str):
    (tmp_path / "car.dbc").write_text(DBC)
    root = parse_yaml(text, tmp_path / "car.yaml")
    return parse_can(root.section("can"), root.section("signals"), tmp_path)


def test_a_declared_scheme_refuses_a_message_it_finds_nothing_to_check_on(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as info:
        _parse(tmp_path, CONFIG)
    text = str(info.value)
    assert "\n" not in text and info.value.key == "can.integrity.scheme"
    assert "message SPEED: can.integrity.scheme declares scheme toyota, but no signal" in text
    assert "candidates: CRCX (8 bits at bit 56)" in text
    assert "can.integrity.messages.SPEED: {checksum: SIGNAL, counter: SIGNAL}" in text
    assert "SPEED: unprotected" in text
    # named in the config, the checksum is checked; BRAKE has nothing and must be declared
    named = CONFIG.replace(
        "{scheme: toyota}",
        "{scheme: toyota, messages: {SPEED: {checksum: CRCX, counter: none}}}",
    )
    with pytest.raises(ConfigError, match=r"message BRAKE: .*\(no signal of it looks like one\)"):
        _parse(tmp_path, named)
    ok = named.replace("counter: none}}", "counter: none}, BRAKE: unprotected}")
    can, _ = _parse(tmp_path, ok)
    assert can.protection_label("SPEED") == "toyota"
    assert can.protection_reasons["SPEED"].startswith("checksum CRCX: named in the config")
    # found under Toyota's reference name: no need to name it
    assert can.protection_label("ENGINE") == "toyota"
    assert "checksum ENG01SUM: Toyota's reference name" in can.protection_reasons["ENGINE"]
    assert can.protection_label("BRAKE") == "unprotected (dbc)"
    assert "declared unprotected in the config" in can.protection_reasons["BRAKE"]
    # without any scheme nothing was promised: used unchecked, and check-config says why
    bare = CONFIG.replace("  integrity: {scheme: toyota}\n", "")
    bare_dbc = DBC.replace(' SG_ ENG01SUM : 56|8@1+ (1,0) [0|255] "" X\n', "")
    (tmp_path / "bare.dbc").write_text(bare_dbc)
    root = parse_yaml(bare.replace("car.dbc", "bare.dbc"), tmp_path / "bare.yaml")
    can, _ = parse_can(root.section("can"), root.section("signals"), tmp_path)
    why = can.protection_reasons["SPEED"]
    assert why == "no counter or checksum in the DBC, and no scheme declared"


def test_check_config_says_what_protects_each_message_and_why() -> None:
    from gradientd.config import load_config

    repo = Path(__file__).resolve().parents[2]
    lines = describe(load_config(repo / "configs" / "vw-golf-mk7-dsg.yaml"))
    esp = next(line for line in lines if " ESP_21:" in line)
    assert "integrity vw_mqb+counter (checksum CHECKSUM: named checksum; counter COUNTER: " \
        "named counter)" in esp  # fmt: skip
    motor = next(line for line in lines if " Motor_11:" in line)
    assert "UNPROTECTED (declared unprotected in the config: counter and checksum not" in motor


def test_candidates_name_loose_names_and_edge_bytes() -> None:
    db = cantools.database.load_string(
        'VERSION ""\nBO_ 1 M: 8 X\n SG_ A : 0|8@1+ (1,0) [0|255] "" X\n'
        ' SG_ B : 8|16@1+ (0.1,0) [0|255] "" X\n SG_ XSUM2 : 24|8@1+ (1,0) [0|255] "" X\n',
        database_format="dbc",
    )
    assert candidates(db.messages[0]) == ["A (8 bits at bit 0)", "XSUM2 (8 bits at bit 24)"]
