"""DBC loading for real files: what the config uses is checked strictly, the rest may be broken.

Real DBCs (opendbc's, a supplier's export) often carry messages that no strict parser
accepts: overlapping signals, a signal that does not fit its message, a standard frame
ID wider than 11 bits, a message or signal name that is not an identifier, a value
table for a signal that does not exist, an unterminated comment. gradientd needs only a
handful of messages from such a file, so `read_dbc` loads what it can:

1. a pre-scan of the text blanks out, line numbers kept, every message that cantools
   would refuse outright (bad ID, length over 64 bytes, a name that is not an
   identifier, a malformed signal line) and every statement that refers to one, and
   value tables of signals that do not exist;
2. cantools parses the rest (non-strict); if it still stops at a syntax error, the
   statement at that line is blanked out and the parse repeated (a bounded number of
   times); a DBC it cannot parse even so is a one-line ConfigError naming file, line
   and what is wrong;
3. each message is then put through cantools' strict checks (overlap, fit) on its own.

Messages that failed any step are listed in `DbcFile.skipped` with the reason and line.
The config side (`gradientd.can.mapping`) refuses to use a skipped message, with that
reason, and counts the others in one warning line. `load_dbc` loads a file the same way
(what a config would use of it); `parse_dbc` parses text whole and strictly, or errs.
"""

from __future__ import annotations

import contextlib
import logging
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import cantools
from cantools.database import Database

from gradientd import bundled
from gradientd.can.dbc_bounds import (
    check_dbc_bounds,
    check_file_parse_cost,
    check_parse_cost,
    signal_problem,
)
from gradientd.can.dbc_text import compose
from gradientd.validate import ConfigError

log = logging.getLogger("gradientd")

BUNDLED_DIR = bundled.dbc_dir()  # dbc/ of the repository, or its copy in the package
MAX_DBC_BYTES = 32 * 1024 * 1024  # the largest opendbc DBC is 0.8 MB
MAX_MESSAGE_BYTES = 64  # CAN FD's largest frame; anything longer is no CAN message
MAX_REPARSES = 16  # syntax errors recovered from by blanking a statement, per file

_LINE_RE = re.compile(r"\bline (\d+)")
_COLUMN_RE = re.compile(r"\bcolumn (\d+)")
_MESSAGE_RE = re.compile(r"in message (\w+)")
_IDENT = r"[A-Za-z_][A-Za-z0-9_]*"
_IDENT_RE = re.compile(rf"^{_IDENT}$")
_BO_RE = re.compile(r"^BO_\s+(\d+)\s+(\S+?)\s*:\s*(\d+)\s+(\S+)\s*$")
_SG_RE = re.compile(r"^\s+SG_\s+(\S+)\s")
_KEYWORD_RE = re.compile(r"^([A-Z_]+)\b")
# Top-level statements that refer to one message by its ID, and where the ID is.
_REF_RES = (
    re.compile(r"^CM_\s+(?:BO_|SG_)\s+(\d+)"),
    re.compile(r"^BA_\s+\"[^\"]*\"\s+(?:BO_|SG_)\s+(\d+)"),
    re.compile(r"^VAL_\s+(\d+)\s"),
    re.compile(r"^SIG_VALTYPE_\s+(\d+)\s"),
    re.compile(r"^BO_TX_BU_\s+(\d+)\s"),
    re.compile(r"^SG_MUL_VAL_\s+(\d+)\s"),
    re.compile(r"^SIG_GROUP_\s+(\d+)\s"),
)
_VAL_RE = re.compile(r"^VAL_\s+(\d+)\s+(\w+)")
# statements whose loss costs a comment or a value table, not the message (the Ram DT's
# VAL_ 131 lacks its ";": ESP_1 and its brake switch were lost with it)
_COMMENT_KEYWORDS = frozenset({"CM_", "VAL_"})


def bundled_dbc_path(name: str = "gradientd.dbc") -> Path:
    """A DBC shipped with gradientd (dbc/ of the repository), e.g. the example powertrain DBC."""
    return BUNDLED_DIR / name


@dataclass(frozen=True)
class DbcFile:
    """A loaded DBC: the messages cantools could parse, and those that cannot be used.

    `skipped[name]` says why a message cannot be used (it is either absent from `db`, or
    present but fails cantools' strict checks); `lines[name]` is its BO_ line.
    """

    path: Path
    db: Database = field(repr=False)
    skipped: Mapping[str, str] = field(default_factory=dict)
    lines: Mapping[str, int] = field(default_factory=dict)
    notes: tuple[str, ...] = ()  # statements dropped that touch no message (e.g. comments)
    # a message defined in another file than `path` (an included one, gradientd.can.dbc_text)
    files: Mapping[str, str] = field(default_factory=dict)
    includes: tuple[str, ...] = ()  # the files `path` includes

    def error(self, name: str, where: str = "") -> ConfigError:
        """The error for using skipped message `name` (where: which config key uses it)."""
        reason = self.skipped.get(name, "not usable")
        suffix = f" ({where})" if where else ""
        return ConfigError(
            f"message {name} cannot be used: {reason}{suffix}",
            file=self.files.get(name, self.path),
            line=self.lines.get(name),
        )

    def require(self, names: Iterable[str], where: Mapping[str, str] | None = None) -> None:
        """Refuse if any of `names` (the messages a config uses) was skipped."""
        for name in names:
            if name in self.skipped:
                raise self.error(name, (where or {}).get(name, ""))

    def unused_skipped(self, used: Iterable[str] = ()) -> list[str]:
        """The skipped messages the config does not use, in file order."""
        return sorted(set(self.skipped) - set(used), key=lambda n: self.lines.get(n, 0))

    def warning(self, used: Iterable[str] = ()) -> str | None:
        """One short line counting the skipped messages the config does not use, or None
        (`details` names them; check-config prints those, --debug logs them)."""
        unused = self.unused_skipped(used)
        if not unused:
            return None
        return (
            f"{self.path.name}: {len(unused)} message(s) the config does not map cannot be "
            "used and are skipped (listed by `gradientd check-config`, or with --debug)"
        )

    def details(self, used: Iterable[str] = ()) -> list[str]:
        """One line per skipped message the config does not use: name, file:line, why."""
        out = []
        for name in self.unused_skipped(used):
            file = Path(self.files.get(name, self.path)).name
            line = self.lines.get(name)
            out.append(f"{name} ({file}{f':{line}' if line else ''}): {self.skipped[name]}")
        return out


def _clean(message: str) -> str:
    message = message.strip()
    if message.startswith("DBC: "):
        message = message[5:]
    if len(message) >= 2 and message[0] == '"' and message[-1] == '"':
        message = message[1:-1]
    return " ".join(message.split())


def _short(reason: str) -> str:
    """cantools' strict-check message without the trailing 'in message X.'."""
    reason = re.sub(r"\s+in message \w+\.?$", "", _clean(reason))
    return reason.rstrip(".")


# -- the text, as statements ---------------------------------------------------------------


@dataclass
class _Statement:
    keyword: str
    first: int  # 0-based line index
    last: int  # inclusive
    message_id: int | None = None  # BO_ blocks, and statements that refer to one message


@dataclass
class _Message:
    frame_id: int
    name: str
    line: int  # 0-based index of the BO_ line
    block: _Statement
    signals: set[str] = field(default_factory=set)
    problem: str | None = None


def _statements(lines: list[str]) -> list[_Statement]:
    """Top-level statements: a keyword at column 0 starts one (a BO_ takes its SG_ lines)."""
    out: list[_Statement] = []
    open_quote = False
    for i, line in enumerate(lines):
        m = None if open_quote else _KEYWORD_RE.match(line)
        if m is not None:
            out.append(_Statement(m.group(1), i, i))
        elif out:
            out[-1].last = i
        open_quote = (open_quote + line.count('"') - line.count('\\"')) % 2 == 1
    return out


def _prescan(lines: list[str]) -> tuple[list[_Message], list[_Statement]]:
    """Every BO_ block as a _Message, with the first problem cantools would refuse it for."""
    statements = _statements(lines)
    messages: list[_Message] = []
    for st in statements:
        if st.keyword != "BO_":
            continue
        m = _BO_RE.match(lines[st.first].rstrip())
        ident = m or re.match(r"^BO_\s+(\d+)\s+(\S+?)\s*:", lines[st.first])
        if ident is None:
            continue  # cantools will name the line
        frame_id, name = int(ident.group(1)), ident.group(2)
        st.message_id = frame_id
        msg = _Message(frame_id, name, st.first, st)
        messages.append(msg)
        if name == "VECTOR__INDEPENDENT_SIG_MSG":
            continue  # Vector's holder of unassigned signals; cantools drops it itself
        if m is None:
            msg.problem = "malformed BO_ line"
        elif not _IDENT_RE.match(name):
            msg.problem = f"message name {name!r} is not a DBC identifier"
        elif not frame_id & 0x80000000 and frame_id > 0x7FF:
            msg.problem = f"standard frame ID {frame_id:#x} has more than 11 bits"
        elif int(m.group(3)) > MAX_MESSAGE_BYTES:
            msg.problem = f"length {int(m.group(3))} is more than {MAX_MESSAGE_BYTES} bytes"
        for i in range(st.first + 1, st.last + 1):
            sg = _SG_RE.match(lines[i])
            if sg is None:
                continue  # not a signal line; cantools judges the syntax
            if not _IDENT_RE.match(sg.group(1)) and msg.problem is None:
                msg.problem = f"line {i + 1}: signal name {sg.group(1)!r} is not a DBC identifier"
            elif msg.problem is None and (why := signal_problem(lines[i])) is not None:
                msg.problem = f"line {i + 1}: {why}"  # before cantools' (slow) strict check
            msg.signals.add(sg.group(1))
    # Two messages with one name or one ID: neither can be trusted to be the one meant.
    for key in ("name", "frame_id"):
        seen: dict[object, _Message] = {}
        for msg in messages:
            other = seen.setdefault(getattr(msg, key), msg)
            if other is not msg:
                what = f"name {msg.name}" if key == "name" else f"frame ID {msg.frame_id:#x}"
                for a, b in ((msg, other), (other, msg)):
                    if a.problem is None:
                        a.problem = f"{what} is also {b.name}'s (line {b.line + 1})"
    for st in statements:
        if st.keyword == "BO_":
            continue
        for ref in _REF_RES:
            if (m := ref.match(lines[st.first])) is not None:
                st.message_id = int(m.group(1))
                break
    return messages, statements


def _blank(lines: list[str], st: _Statement) -> None:
    for i in range(st.first, st.last + 1):
        lines[i] = ""


def read_dbc(path: str | Path, text: str | None = None, made: bool = False) -> DbcFile:
    """Load what can be loaded of a DBC file, its includes in place (`CM_ "IMPORT x";`,
    gradientd.can.dbc_text); see the module docstring. Raises ConfigError only when
    cantools cannot parse the file even with the broken parts blanked out. `made`: `text`
    is a generator script's output, not the file's."""
    if text is None:  # the file alone first: a huge one is refused before composing it,
        # after reading little more of it than the bound's worth
        with contextlib.suppress(OSError):  # compose names what is wrong with the file
            check_file_parse_cost(path, MAX_DBC_BYTES)
    composed = compose(path, MAX_DBC_BYTES, text, made)
    try:
        # its includes in place, before cantools sees any of it: bounded by its cost
        check_parse_cost(composed.text, composed.path)
        dbc = _read_one(composed.path, composed.text)
    except ConfigError as exc:
        raise composed.relocate(exc) from None
    return composed.relabel_dbc(dbc)


def _read_one(path: Path, text: str) -> DbcFile:
    lines = text.splitlines()
    messages, statements = _prescan(lines)
    by_id = {m.frame_id: m for m in reversed(messages)}
    by_name = {m.name: m for m in reversed(messages)}
    skipped: dict[str, str] = {}
    lines_of = {n: m.line + 1 for n, m in by_name.items()}
    notes: list[str] = []
    bad_ids: set[int] = set()
    for msg in messages:
        if msg.problem is not None:
            skipped.setdefault(msg.name, msg.problem)
            bad_ids.add(msg.frame_id)
            _blank(lines, msg.block)
    for st in statements:
        if st.keyword == "BO_" or st.message_id is None:
            continue
        if st.message_id in bad_ids:
            _blank(lines, st)
        elif st.keyword == "VAL_" and (m := _VAL_RE.match(lines[st.first])) is not None:
            owner = by_id.get(int(m.group(1)))
            if owner is not None and m.group(2) not in owner.signals:
                notes.append(f"line {st.first + 1}: value table of unknown signal {m.group(2)}")
                _blank(lines, st)
    db: Database | None = None
    for attempt in range(MAX_REPARSES + 1):
        try:
            db = _load_dbc("\n".join(lines), strict=False)
            break
        except Exception as exc:  # cantools raises several types (Error, ValueError...)
            message = _clean(str(exc)) or type(exc).__name__
            line = int(m.group(1)) if (m := _LINE_RE.search(message)) else None
            if line is None and (m := _MESSAGE_RE.search(message)) and m.group(1) in by_name:
                line = by_name[m.group(1)].line + 1
            drop = _statement_to_drop(statements, lines, line, message)
            if drop is None or attempt == MAX_REPARSES:
                raise ConfigError(f"invalid DBC: {message}", file=path, line=line) from None
            why = f"line {line}: {_syntax_reason(message)}"
            owner = by_id.get(drop.message_id) if drop.message_id is not None else None
            if owner is not None and drop.keyword not in _COMMENT_KEYWORDS:
                skipped.setdefault(owner.name, why)
                if line is not None:
                    lines_of[owner.name] = line
                _blank(lines, owner.block)
            else:
                notes.append(f"line {drop.first + 1}: {drop.keyword} statement dropped ({why})")
            _blank(lines, drop)
    assert db is not None
    if not db.messages:
        if skipped:
            name, why = next(iter(skipped.items()))
            raise ConfigError(
                f"invalid DBC: none of its {len(skipped)} messages can be used "
                f"(e.g. {name}: {why})",
                file=path,
                line=lines_of.get(name),
            )
        raise ConfigError("invalid DBC: it defines no messages (BO_)", file=path)
    for dbc_msg in db.messages:
        if dbc_msg.name in skipped:
            continue
        try:
            dbc_msg.refresh(strict=True)
        except Exception as exc:
            skipped[dbc_msg.name] = _short(str(exc)) or type(exc).__name__
    return DbcFile(path, db, skipped, lines_of, tuple(notes))


def _load_dbc(text: str, strict: bool) -> Database:
    """cantools' DBC reader (a DBC is always a CAN database, never a diagnostics one)."""
    db = cantools.database.load_string(text, database_format="dbc", strict=strict)
    assert isinstance(db, Database)
    return db


def _syntax_reason(message: str) -> str:
    """'Invalid syntax at line 5, column 3: "..."' -> 'invalid syntax at column 3'."""
    if message.startswith("Invalid syntax"):
        column = _COLUMN_RE.search(message)
        return "invalid syntax" + (f" at column {column.group(1)}" if column else "")
    return message


def _statement_to_drop(
    statements: list[_Statement], lines: list[str], line: int | None, message: str
) -> _Statement | None:
    """The statement a cantools parse error points at (None: nothing safe to drop)."""
    if line is None:
        return None
    index = line - 1
    for k, st in enumerate(statements):
        if st.first <= index <= st.last and lines[st.first]:
            column = int(m.group(1)) if (m := _COLUMN_RE.search(message)) else 0
            if index == st.first and column <= 1:
                # it stumbled on this keyword: the statement before is unterminated
                return next((p for p in reversed(statements[:k]) if lines[p.first]), None)
            return st
    return None


def load_dbc(path: str | Path) -> Database:
    """A DBC file as a config's `can.dbc` loads it (`read_dbc`, includes followed): the
    messages that can be used; the others are left out, counted in one warning line."""
    dbc = read_dbc(path)
    if not dbc.skipped:
        return dbc.db
    if warning := dbc.warning():
        log.warning("%s", warning)
    for line in dbc.details():
        log.debug("skipped: %s", line)
    usable = [m for m in dbc.db.messages if m.name not in dbc.skipped]
    return Database(messages=usable, version=dbc.db.version, strict=False)


def parse_dbc(text: str, path: str | Path = "<dbc>") -> Database:
    """Parse DBC text strictly; errors name `path` and the line where one can be found."""
    check_dbc_bounds(text, path)  # before cantools: its strict check is slow on absurd sizes
    check_parse_cost(text, path)
    try:
        db = _load_dbc(text, strict=True)
    except Exception as exc:  # cantools raises several types (Error, ValueError, KeyError...)
        message = _clean(str(exc)) or type(exc).__name__
        line = None
        if m := _LINE_RE.search(message):
            line = int(m.group(1))
        elif m := _MESSAGE_RE.search(message):
            line = _line_of_message(text, m.group(1))
        raise ConfigError(f"invalid DBC: {message}", file=path, line=line) from None
    if not db.messages:
        raise ConfigError("invalid DBC: it defines no messages (BO_)", file=path)
    return db


def _line_of_message(text: str, name: str) -> int | None:
    pattern = re.compile(rf"^[ \t]*BO_[ \t]+\d+[ \t]+{re.escape(name)}[ \t]*:", re.MULTILINE)
    match = pattern.search(text)
    return text.count("\n", 0, match.start()) + 1 if match else None
