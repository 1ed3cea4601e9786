"""DBC files that include others: `CM_ "IMPORT other.dbc";`, as opendbc composes them.

opendbc builds 36 of its DBCs (Toyota `*_pt_generated`, Honda, Subaru, Chrysler/Ram,
Nissan, GM powertrain, Hyundai CAN-FD) from templates under `opendbc/dbc/generator/<make>/`
that name shared parts in comment statements `CM_ "IMPORT _part.dbc";`. Its generator
(generator.py) writes each included file whole, in the order named, before the template
itself with the IMPORT statements taken out, so that the template's own statements (value
tables, comments, attributes of included messages) come after what they refer to. A few
parts (the Ram's `_stellantis_common_ram_*_generated.dbc`, the Tesla and Hyundai radar
DBCs) are no file: a generator script next to the templates makes them (`generate()`).

Two more of opendbc's spellings are read as opendbc's own parser reads them: a number of
a signal line without its leading zero (`(.25,-500)`, which cantools' grammar refuses), and
29-bit IDs written without the DBC's extended flag (bit 31 of the BO_ ID):
`gm_global_a_lowspeed.dbc`, the CR-V's body DBC. Its parser and packer use the number as
the address and the panda sends it as an extended frame; a standard ID has 11 bits, so a
number from 0x800 to 0x1FFFFFFF can only mean that. `flag_extended_ids` sets the flag on
such a BO_ and on every statement that refers to it (gradientd reads the frame as the
extended one it is); an ID beyond 29 bits stays what it was (a broken message).

`compose(path)` does what opendbc's generator does, for any DBC file: includes resolved
next to the including file (or, inside opendbc's generator folder, made by its generator
scripts), followed recursively, each file once, cycles refused; an IMPORT statement is
blanked (not removed) so the template's lines keep their numbers. The result keeps where every line
came from (`Composed.locate`), so that an error in a composed DBC names the real file and
line. gradientd.can.dbc's `read_dbc` calls it.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import re
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

from gradientd.files import describe, read_regular
from gradientd.validate import ConfigError

MAX_INCLUDE_DEPTH = 8  # opendbc's deepest is 1 (a template and its parts)
MAX_INCLUDES = 64  # files in one composed DBC (opendbc's largest: 8)

# One statement per line, as opendbc writes it (its generator's own pattern, less strict
# about spaces): the name may be a relative path.
IMPORT_RE = re.compile(
    r'^[ \t]*CM_[ \t]+"IMPORT[ \t]+([^"\n]+?)[ \t]*"[ \t]*;[ \t]*$', re.MULTILINE
)
_LINE_RE = re.compile(r"\bline (\d+)\b")
EXTENDED_FLAG = 0x80000000
# The statements that name a message by its ID, and the ID (group 2).
_ID_REF_RE = re.compile(
    r'^([ \t]*(?:BO_|CM_[ \t]+(?:BO_|SG_)|BA_[ \t]+"[^"]*"[ \t]+(?:BO_|SG_)|VAL_|SIG_VALTYPE_'
    r"|BO_TX_BU_|SG_MUL_VAL_|SIG_GROUP_)[ \t]+)(\d+)\b",
    re.MULTILINE,
)
_BO_ID_RE = re.compile(r"^[ \t]*BO_[ \t]+(\d+)[ \t]", re.MULTILINE)


def opendbc_dir() -> Path | None:
    """The DBC folder of the installed `opendbc` package (found without importing it)."""
    try:
        spec = importlib.util.find_spec("opendbc")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations))) / "dbc"


# A number of a signal line written without its leading zero, `(.25,-500)`: opendbc's
# parser reads it, cantools' grammar does not (the Ram's ECM_TRQ was lost for it).
_BARE_NUMBER_RE = re.compile(r"([(,|\[])([+-]?)\.(\d)")


def leading_zeros(text: str) -> str:
    """`text` with `.25` in signal lines written `0.25` (opendbc's spelling, cantools' grammar)."""
    if _BARE_NUMBER_RE.search(text) is None:
        return text

    def fix(m: re.Match[str]) -> str:
        return _BARE_NUMBER_RE.sub(r"\g<1>\g<2>0.\g<3>", m.group(0))

    return re.sub(r"(?m)^[ \t]*SG_ [^\n]*$", fix, text)


def flag_extended_ids(text: str) -> tuple[str, int]:
    """`text` with opendbc's unflagged 29-bit IDs flagged extended; and how many there were."""
    wide = {
        int(m.group(1))
        for m in _BO_ID_RE.finditer(text)
        if len(m.group(1)) <= 10 and 0x7FF < int(m.group(1)) <= 0x1FFFFFFF
    }
    if not wide:
        return text, 0

    def flag(m: re.Match[str]) -> str:
        number = int(m.group(2)) if len(m.group(2)) <= 10 else -1
        return m.group(1) + str(number | EXTENDED_FLAG) if number in wide else m.group(0)

    return _ID_REF_RE.sub(flag, text), len(wide)


@dataclass(frozen=True)
class Segment:
    """Lines `first`..`first + count - 1` of the composed text are lines `line`.. of `file`."""

    first: int
    count: int
    file: str
    line: int = 1


@dataclass(frozen=True)
class Composed:
    """A DBC's text with its includes in place, and where each of its lines came from."""

    path: Path  # the file named (for a generator script's output: where it would be)
    text: str
    segments: tuple[Segment, ...]
    files: tuple[str, ...] = field(default=())  # every file read, the named one first
    flagged: int = 0  # 29-bit IDs written without the extended flag, read as extended

    @property
    def included(self) -> bool:
        return len(self.files) > 1

    def locate(self, line: int | None) -> tuple[str, int | None]:
        """(file, line in that file) of a line of the composed text."""
        if line is not None:
            for seg in self.segments:
                if seg.first <= line < seg.first + seg.count:
                    return seg.file, seg.line + line - seg.first
        return str(self.path), line

    def relabel(self, text: str) -> str:
        """`line N` (of the composed text) in a message -> `FILE line M`."""

        def one(m: re.Match[str]) -> str:
            file, line = self.locate(int(m.group(1)))
            return f"{Path(file).name} line {line}"

        return _LINE_RE.sub(one, text)

    def relocate(self, exc: ConfigError) -> ConfigError:
        """The error of a parse of the composed text, naming the real file and line."""
        if not self.included:
            return exc
        file, line = self.locate(exc.line)
        return ConfigError(self.relabel(exc.message), file=file, line=line, key=exc.key)

    def relabel_dbc(self, dbc: Any) -> Any:
        """A DbcFile read from the composed text with each message's file and line its own."""
        if self.flagged:
            note = f"{self.flagged} 29-bit ID(s) written without the extended flag read as extended"
            dbc = dataclasses.replace(dbc, notes=(*dbc.notes, note))
        if not self.included:
            return dbc
        lines, files = {}, {}
        for name, line in dbc.lines.items():
            file, lines[name] = self.locate(line)
            if file != str(self.path):
                files[name] = file
        return dataclasses.replace(
            dbc,
            skipped={n: self.relabel(why) for n, why in dbc.skipped.items()},
            lines=lines,
            files=files,
            notes=tuple(self.relabel(n) for n in dbc.notes),
            includes=self.files[1:],
        )


@cache
def _script_outputs(folder: str) -> dict[str, str]:
    """What the generator scripts of one of opendbc's generator folders make (by name)."""
    root = opendbc_dir()
    out: dict[str, str] = {}
    if root is None or Path(folder).parent != (root / "generator").resolve():
        return out
    for script in sorted(Path(folder).glob("*.py")):
        if script.name.startswith("test_") or script.stem == "__init__":
            continue
        module_name = f"opendbc.dbc.generator.{Path(folder).name}.{script.stem}"
        try:
            module: Any = importlib.import_module(module_name)
            made = module.generate() if hasattr(module, "generate") else {}
        except Exception as exc:  # a third-party script: whatever it raises is its problem
            raise ConfigError(
                f"opendbc's generator script failed: {type(exc).__name__}: {exc}", file=script
            ) from None
        out.update({str(k): str(v) for k, v in dict(made).items()})
    return out


def generated_by_script(folder: Path, name: str) -> str | None:
    """The text opendbc's generator scripts in `folder` make for file `name`, or None."""
    return _script_outputs(str(folder.resolve())).get(name)


def _read(path: Path, budget: list[int]) -> str:
    try:
        data = read_regular(path, budget[0])
    except OSError as exc:
        raise ConfigError(f"cannot read DBC: {describe(exc)}", file=path) from None
    budget[0] -= len(data)
    return data.decode("utf-8", errors="replace")


class _Composer:
    def __init__(self, max_bytes: int) -> None:
        self.budget = [max_bytes]  # bytes left for every file together
        self.parts: list[tuple[str, str, int]] = []  # (file, text, first line in file)
        self.seen: set[str] = set()

    def add(self, path: Path, text: str | None, chain: tuple[str, ...], made: bool = False) -> None:
        """Add `path` (its `text` if already read, or `made` by a generator script) after
        its includes."""
        key = f"{path}#made" if made else str(path.resolve())
        if key in self.seen:
            return  # included twice (a diamond): once is what is meant
        self.seen.add(key)
        if len(self.seen) > MAX_INCLUDES:
            raise ConfigError(f"more than {MAX_INCLUDES} DBC files included", file=path)
        label = _script_label(path) if made else str(path)
        if text is None:
            text = _read(path, self.budget)
        else:
            self.budget[0] -= len(text)
        if self.budget[0] < 0:
            raise ConfigError("the DBC and its includes are too large together", file=label)
        for m in IMPORT_RE.finditer(text):
            line = text.count("\n", 0, m.start()) + 1
            name = m.group(1)
            if len(chain) > MAX_INCLUDE_DEPTH:
                raise ConfigError(
                    f"IMPORT {name}: includes nested more than {MAX_INCLUDE_DEPTH} deep",
                    file=label,
                    line=line,
                )
            target = (path.parent / name).resolve()
            if str(target) in chain:
                raise ConfigError(
                    f"IMPORT {name}: it includes this file again", file=label, line=line
                )
            if target.is_file():
                self.add(target, None, (*chain, str(target)))
                continue
            generated = generated_by_script(path.parent, name)
            if generated is None:
                raise ConfigError(
                    f"IMPORT {name}: no such file (looked for {target})", file=label, line=line
                )
            self.add(path.parent / name, generated, (*chain, str(target)), made=True)
        self.parts.append((label, IMPORT_RE.sub("", text), 1))


def _script_label(path: Path) -> str:
    return f"{path} (made by opendbc's generator)"


def compose(
    path: str | Path, max_bytes: int, text: str | None = None, made: bool = False
) -> Composed:
    """The DBC at `path` with every include in place (`text`: its text, already read, or
    `made` by a generator script). A file without includes comes back as it is."""
    path = Path(path)
    composer = _Composer(max_bytes)
    composer.add(path, text, (str(path.resolve()),), made)
    parts = composer.parts
    segments: list[Segment] = []
    chunks: list[str] = []
    first = 1
    for label, body, line in parts:
        if body and not body.endswith("\n"):
            body += "\n"
        count = body.count("\n")
        segments.append(Segment(first, count, label, line))
        chunks.append(body)
        first += count
    files = (parts[-1][0], *(p[0] for p in parts[:-1]))
    text, flagged = flag_extended_ids(leading_zeros("".join(chunks)))
    return Composed(path, text, tuple(segments), files, flagged)
