"""The DBC files a config names, and several of them read as one database.

A config's `can.dbc` (and `can.output_dbc`) is one name or a list of names; each is a path
relative to the config, `gradientd:NAME.dbc` (bundled with gradientd) or `opendbc:NAME.dbc`
(the installed opendbc package: one of its DBCs, a generated one such as
`toyota_nodsu_pt_generated.dbc` read from its generator's template and parts, or a file
under it such as `generator/toyota/toyota_new_mc_pt.dbc`, includes followed either way:
gradientd.can.dbc_text).

Several files (a powertrain and a chassis DBC) are read each on its own and merged: a
message defined in two files identically is one message; two files that define one ID (or
one message name) differently make that message unusable, with a reason that names both
files, their lines and the ID: a config that maps it is refused with that line, one that
does not is told in the skipped-message summary (gradientd.can.dbc).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cantools.database import Database

from gradientd.can.dbc import BUNDLED_DIR, DbcFile, read_dbc
from gradientd.can.dbc_text import generated_by_script, opendbc_dir
from gradientd.validate import close_hint

GENERATED_SUFFIX = "_generated.dbc"


class SourceError(ValueError):
    """A name that names no DBC (the text of the config key's error)."""


class DbcNotFound(SourceError):
    """A DBC path that names no file (a config's error, 78; `gradientd dbc`'s input, 66)."""


class OpendbcMissing(SourceError):
    """An `opendbc:` name where the opendbc package is not installed (a missing extra,
    gradientd[cars]: the commands exit 69, not 78)."""


@dataclass(frozen=True)
class DbcSource:
    """One DBC a config names: the file, or the text opendbc's generator script makes."""

    written: str  # as the config writes it
    path: Path
    made: str | None = None  # a generator script's output (no file of that name exists)

    def read(self) -> DbcFile:
        return read_dbc(self.path, self.made, made=self.made is not None)


def _generator_folders(root: Path) -> list[Path]:
    return sorted(p for p in (root / "generator").glob("*") if p.is_dir())


def generated_names(root: Path | None = None) -> list[str]:
    """Every `*_generated.dbc` name opendbc's generator makes (templates and scripts)."""
    root = root or opendbc_dir()
    if root is None:
        return []
    names = {
        p.stem + GENERATED_SUFFIX
        for folder in _generator_folders(root)
        for p in folder.glob("*.dbc")
        if not p.name.startswith("_")
    }
    for folder in _generator_folders(root):
        for script in folder.glob("*.py"):
            if not script.name.startswith(("_", "test_")):
                names.add(script.stem + GENERATED_SUFFIX)
    return sorted(names)


def _opendbc(value: str, name: str) -> DbcSource:
    root = opendbc_dir()
    if root is None:
        raise OpendbcMissing(
            "needs the opendbc package, which is not installed: "
            "pip install 'gradientd[cars]' (or pip install opendbc)"
        )
    path = root / name
    if path.is_file():
        return DbcSource(value, path)
    if name.endswith(GENERATED_SUFFIX) and "/" not in name:
        base = name[: -len(GENERATED_SUFFIX)] + ".dbc"
        for folder in _generator_folders(root):
            if (folder / base).is_file():
                return DbcSource(value, folder / base)  # the template; its parts follow
        for folder in _generator_folders(root):
            made = generated_by_script(folder, base)
            if made is not None:
                return DbcSource(value, folder / base, made)
    known = sorted(p.name for p in root.glob("*.dbc")) + generated_names(root)
    raise SourceError(f"opendbc has no {name}{close_hint(name, known)}")


def resolve(value: str, config_dir: str | Path) -> DbcSource:
    """The DBC one name of `can.dbc` names (SourceError: the key's error text)."""
    if value.startswith("gradientd:"):
        name = value[len("gradientd:") :]
        path = BUNDLED_DIR / name
        if not path.is_file():
            known = sorted(p.name for p in BUNDLED_DIR.glob("*.dbc"))
            raise SourceError(f"gradientd bundles no {name}{close_hint(name, known)}")
        return DbcSource(value, path)
    if value.startswith("opendbc:"):
        return _opendbc(value, value[len("opendbc:") :])
    path = Path(value).expanduser()
    if not path.is_absolute():
        path = (Path(config_dir) / path).resolve()
    if not path.exists():
        raise DbcNotFound(f"DBC file not found: {value} (looked for {path})")
    return DbcSource(value, path)


def load(sources: Sequence[DbcSource]) -> DbcFile:
    """Read each source (includes followed) and merge them in order into one DbcFile."""
    dbcs = [s.read() for s in sources]
    return dbcs[0] if len(dbcs) == 1 else merge(dbcs)


# -- merging --------------------------------------------------------------------------------


def _signal_key(s: Any) -> tuple[Any, ...]:
    choices = tuple(sorted((int(k), str(v)) for k, v in (s.choices or {}).items()))
    return (
        s.name, s.start, s.length, s.byte_order, s.is_signed, s.is_float, s.scale, s.offset,
        s.minimum, s.maximum, (s.unit or "").strip(), choices, s.is_multiplexer,
        s.multiplexer_signal, tuple(s.multiplexer_ids or ()),
    )  # fmt: skip


def difference(a: Any, b: Any) -> str | None:
    """How two definitions of one CAN message differ (None: they do not, for decoding)."""
    if a.name != b.name:
        return f"named {a.name} and {b.name}"
    if (a.frame_id, bool(a.is_extended_frame)) != (b.frame_id, bool(b.is_extended_frame)):
        return f"ID {_id(a)} and {_id(b)}"
    if a.length != b.length:
        return f"{a.length} and {b.length} bytes long"
    if a.cycle_time and b.cycle_time and a.cycle_time != b.cycle_time:
        return f"cycle times {a.cycle_time} and {b.cycle_time} ms"
    sa = {s.name: _signal_key(s) for s in a.signals}
    sb = {s.name: _signal_key(s) for s in b.signals}
    if set(sa) != set(sb):
        only = sorted(set(sa) ^ set(sb))
        return f"signal(s) {', '.join(only[:4])} in one only"
    for name in sa:
        if sa[name] != sb[name]:
            return f"signal {name} laid out or scaled differently"
    return None


def _id(m: Any) -> str:
    return f"{m.frame_id:#x}" + (" (extended)" if m.is_extended_frame else "")


@dataclass
class _Entry:
    message: Any
    dbc: DbcFile

    @property
    def where(self) -> str:
        name = self.message.name
        line = self.dbc.lines.get(name)
        file = Path(self.dbc.files.get(name, str(self.dbc.path))).name
        return f"{file}:{line}" if line else file


def merge(dbcs: Sequence[DbcFile]) -> DbcFile:
    """Several DBCs as one: identical duplicates once, conflicting ones unusable."""
    first = dbcs[0]
    kept: dict[str, _Entry] = {}
    by_key: dict[tuple[int, bool], str] = {}
    skipped: dict[str, str] = {}
    lines: dict[str, int] = {}
    files: dict[str, str] = {}
    notes: list[str] = []
    includes: list[str] = []
    for dbc in dbcs:
        own_file = str(dbc.path)
        includes.extend(f for f in (own_file, *dbc.includes) if f not in includes)
        notes.extend(f"{dbc.path.name}: {n}" for n in dbc.notes)
        for name, why in dbc.skipped.items():
            if name not in skipped and name not in kept:
                skipped[name] = why
                if name in dbc.lines:
                    lines[name] = dbc.lines[name]
                files[name] = dbc.files.get(name, own_file)
        for m in dbc.db.messages:
            entry = _Entry(m, dbc)
            key = (m.frame_id, bool(m.is_extended_frame))
            other_name = by_key.get(key)
            other = kept.get(m.name) or (kept.get(other_name) if other_name else None)
            if other is None:
                if m.name in skipped and m.name not in dbc.skipped:
                    # broken in an earlier file: which of the two is meant cannot be told
                    skipped[m.name] += f" (in {Path(files[m.name]).name}; {entry.where} has it too)"
                kept[m.name] = entry
                by_key[key] = m.name
                if m.name in dbc.lines:
                    lines[m.name] = dbc.lines[m.name]
                files[m.name] = dbc.files.get(m.name, own_file)
                continue
            differs = difference(other.message, m)
            if differs is None:
                continue  # the same message in both files
            reason = (
                f"{other.where} and {entry.where} define ID {_id(other.message)} differently "
                f"({differs})"
                if other.message.frame_id == m.frame_id
                else f"{other.where} and {entry.where} define {m.name} differently ({differs})"
            )
            skipped[other.message.name] = skipped[m.name] = reason
            if m.name not in lines and m.name in dbc.lines:
                lines[m.name] = dbc.lines[m.name]
                files[m.name] = dbc.files.get(m.name, own_file)
    messages = [e.message for e in kept.values()]
    db = Database(messages=messages, strict=False)
    return DbcFile(
        first.path,
        db,
        skipped,
        lines,
        tuple(notes),
        files={n: f for n, f in files.items() if f != str(first.path)},
        includes=tuple(includes[1:]),
    )
