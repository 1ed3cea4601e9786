"""Which DBC signals are a message's rolling counter and checksum, by the names DBCs use.

The conventions below come from a survey of every signal of every DBC opendbc 0.3.1 ships,
generated ones included (scripts/integrity-names-survey.py prints each convention's hits,
and the messages that have a checksum but no counter or the other way round, where a
missed name would show). A name is cut into words at `_`, lower-to-upper case changes and
letter/digit changes (`CF_Mdps_MsgCount2` -> cf mdps msg count 2), so that a convention
matches whole words: `crc` is the word CRC (`ESP_02_CRC`, `CR_Yrs_Crc1`), not the letters in
`P299_Com_bCrCtlInhib` or `RmClmCtrlRcrcSetReq`; `cnt` alone means "control" in GM's names
(`CrsCntAtv`), so it counts only as its own word or after alive, msg or roll.

Each convention also bounds the field: 2-32 bits for a checksum, 2-16 for a counter (a
1-bit "ChecksumFault" or "RollingCount" flag is no such field), unsigned, no float, not
multiplexed. Toyota's reference names need the frame's last byte (where every Toyota
checksum sits): `VSC03SUM` is checksum, `VWPSUMFL` (a wheel-pulse sum) is not.

`find(message)` gives, per role, the signals and the convention that named each;
gradientd.can.integrity's `detect_fields` picks from them. `candidates(message)` lists the
signals that might be one under some name the table does not know, for the error that asks
a config to name them.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

Role = Literal["counter", "checksum"]

_PART_RE = re.compile(r"_?(LSB|MSB)$", re.I)
_WORD_RE = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+")


def words(name: str) -> list[str]:
    """`CF_Mdps_MsgCount2` -> ['cf', 'mdps', 'msg', 'count', '2']."""
    return [w.lower() for part in name.split("_") for w in _WORD_RE.findall(part)]


def _any_word(*choices: str) -> Callable[[str, list[str]], bool]:
    wanted = frozenset(choices)
    return lambda name, ws: any(w in wanted for w in ws)


def _after(before: frozenset[str], word: frozenset[str]) -> Callable[[str, list[str]], bool]:
    """A word of `word` right after one of `before` (check sum, Chk Sum)."""
    return lambda name, ws: any(a in before and b in word for a, b in itertools.pairwise(ws))


def _ends(before: frozenset[str], word: frozenset[str]) -> Callable[[str, list[str]], bool]:
    """The name ends in one of `before` and one of `word` (digits after them aside): msg
    count, rolling cnt 2, but not GM's distance DistRollCntAvgDrvn."""

    def test(name: str, ws: list[str]) -> bool:
        core = list(ws)
        while core and core[-1].isdigit():
            core.pop()
        return len(core) >= 2 and core[-2] in before and core[-1] in word

    return test


def _alive(ws: list[str]) -> bool:
    """alive or alv as the last word, or before a digit or a count word (not AliveStatus)."""
    for i, w in enumerate(ws):
        if w in ("alive", "alv"):
            nxt = ws[i + 1] if i + 1 < len(ws) else ""
            if not nxt or nxt.isdigit() or nxt in ("cnt", "count", "counter"):
                return True
    return False


def _regex(pattern: str, flags: int = 0) -> Callable[[str, list[str]], bool]:
    rx = re.compile(pattern, flags)
    return lambda name, ws: rx.search(name) is not None


@dataclass(frozen=True)
class Convention:
    """One naming convention for a counter or checksum signal, and where it was seen."""

    role: Role
    label: str  # what check-config says
    seen: str  # where the survey found it: names, DBCs, makes
    matches: Callable[[str, list[str]], bool]
    min_bits: int
    max_bits: int
    last_byte: bool = False  # the field must sit in the frame's last byte

    def fits(self, signal: Any, length: int) -> bool:
        # one part of a field split in two (Hyundai's *_LSB/_MSB) may be a single bit
        low = 1 if _PART_RE.search(signal.name) else self.min_bits
        if not (low <= signal.length <= self.max_bits):
            return False
        if signal.is_signed or signal.is_float or signal.multiplexer_ids:
            return False
        # a byte-aligned 8-bit field's DBC start bit (LSB, Intel; MSB, Motorola) is in its byte
        if self.last_byte and (signal.length != 8 or signal.start // 8 != length - 1):
            return False
        return self.matches(signal.name, words(signal.name))


_SUM = frozenset({"sum", "sm"})
_C: Role = "checksum"
_N: Role = "counter"
# role, label (check-config prints it), where the survey saw it, the name test, bits
CONVENTIONS: tuple[Convention, ...] = (
    Convention(_C, "named checksum", "CHECKSUM, *_Checksum, Checksumme, CHKSUM, *Chksum: "
               "opendbc, VW, Hyundai, GM, Tesla, Rivian", _regex(r"checksum|chksum", re.I), 2, 32),
    Convention(_C, "named CRC", "*_CRC, CRC_*, *Crc1: VW MQB, Tesla, Hyundai, E2E",
               _any_word("crc"), 2, 32),
    Convention(_C, "named Chksm/CkSum/Check_Sum", "GM, BMW, Ford, Hyundai, PSA",
               lambda n, ws: bool({"chksm", "chcksm", "cksum"} & set(ws))
               or _after(frozenset({"check", "chk", "ck"}), _SUM)(n, ws), 2, 32),
    Convention(_C, "named CHK", "VW MLB/MEB *_CHK, Ford *_No_Chk", _any_word("chk"), 4, 32),
    Convention(_C, "Ford's *_No_Cs", "Ford: the checksum of a signal group",
               _regex(r"_No_Cs$"), 8, 8),
    Convention(_C, "Toyota's reference name (...SUM, ...SM in the last byte)",
               "toyota_2017_ref_pt: ENG01SUM, ENGF07SM, VSC03SUM, SM1D3 (openpilot: CHECKSUM)",
               _regex(r"^(?:[A-Z][A-Z0-9]*(?:SUM|SM)|SM[0-9A-F]{2,3})$"), 8, 8, last_byte=True),
    Convention(_N, "named counter", "COUNTER, *_Counter, AliveCounter: opendbc, most makes",
               _regex(r"counter", re.I), 2, 16),
    Convention(_N, "named CNT", "CNT, *_No_Cnt, *_Msg_Cnt: Ford, Hyundai, Honda",
               _regex(r"(?:^|_)CNT(?:$|_)", re.I), 2, 16),
    Convention(_N, "alive counter", "*_Alive, *AliveCnt, *AlvCnt, ALIV_*: Hyundai, BMW, GM",
               lambda n, ws: _alive(ws) or n.startswith("ALIV_"), 2, 16),
    Convention(_N, "message or rolling count",
               "MsgCount, Msg_Count, MsgCnt, RollCnt, RollingCount: Hyundai, GM, Ford",
               _ends(frozenset({"msg", "message", "roll", "rolling"}),
                     frozenset({"cnt", "count", "counter"})), 2, 16),
    Convention(_N, "VW's Botschaftszaehler", "*_BZ (MQB, MLB, MEB), *_Zaehler (PQ)",
               _any_word("bz", "zaehler"), 2, 16),
    Convention(_N, "sequence number", "SEQUENCE_NUMBER, *SeqNum: Ford radar, GM wheel sensors",
               _ends(frozenset({"seq", "sequence"}), frozenset({"num", "number"})), 2, 16),
    Convention(_N, "PSA's ct...Cnt", "P230_Com_ctGbxCnt2, P335_Com_ctDyn5CMMCntr",
               _regex(r"_ct[A-Z][A-Za-z0-9]*?Cntr?\d*$"), 2, 8),
    Convention(_N, "Mazda's CTR", "CTR, CTR1, CTR_2", _regex(r"^CTR\d?(?:_\d)?$"), 2, 8),
    Convention(_N, "Tesla's MC_<MESSAGE>", "MC_STW_ACTN_RQ", _regex(r"^MC_[A-Z0-9_]+$"), 2, 8),
    Convention(_N, "Toyota's reference name (...COUNT)", "toyota_2017_ref_pt: DSCOUNT "
               "(openpilot: _COUNTER)", _regex(r"^[A-Z][A-Z0-9]*COUNT$"), 2, 8),
)  # fmt: skip


@dataclass(frozen=True)
class Found:
    """A signal a convention names as the message's counter or checksum."""

    signal: str
    convention: Convention


def find(message: Any) -> dict[Role, list[Found]]:
    """Per role, the message's signals some convention names (first convention that fits)."""
    out: dict[Role, list[Found]] = {"counter": [], "checksum": []}
    for sig in message.signals:
        for conv in CONVENTIONS:
            if conv.fits(sig, message.length):
                out[conv.role].append(Found(sig.name, conv))
                break
    return out


def why(message: Any, name: str) -> str:
    """The convention that names signal `name` of `message` (for check-config)."""
    sig = message.get_signal_by_name(name)
    conv = next((c for c in CONVENTIONS if c.fits(sig, message.length)), None)
    return conv.label if conv is not None else "named in the config"


_LOOSE = frozenset({
    "sum", "sm", "cs", "crc", "chk", "cnt", "count", "ctr", "cntr", "seq", "alive", "alv",
    "parity", "zaehler", "bz", "checksum", "counter", "chksum", "xor",
})  # fmt: skip


def _where(sig: Any) -> str:
    return f"{sig.name} ({sig.length} bits at bit {sig.start})"


def candidates(message: Any, taken: Sequence[str] = ()) -> list[str]:
    """Signals that may be a counter or checksum under a name no convention knows: a loose
    name (…SUM, …CNT, …Cs, parity, …) or an unsigned 4- or 8-bit raw field in the first or
    the last byte. For the error that asks the config to name them."""
    out = []
    for sig in message.signals:
        if sig.name in taken or sig.is_float or sig.multiplexer_ids or not 2 <= sig.length <= 32:
            continue
        ws = words(sig.name)
        loose = bool(_LOOSE & set(ws)) or re.search(r"(SUM|SM|CNT|CS)\d*$", sig.name)
        byte = sig.start // 8
        edge = (
            sig.length in (4, 8)
            and not sig.is_signed
            and sig.scale == 1
            and sig.offset == 0
            and byte in (0, message.length - 1)
        )
        if loose or edge:
            out.append(_where(sig))
    return out[:6]
