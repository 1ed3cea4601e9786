"""Config validation at the boundary: YAML with line numbers, typed getters, one-line errors.

Every section parser reads its keys through a `Section`, which knows the file, the
dotted key path and the line of each key, so an error reads
``configs/car.yaml:12: vehicle.mass_kg: expected a number > 0, got -5``.
Unused keys are refused by `Section.finish()` with close matches suggested.

Loading is bounded before anything large is built: only a regular file of at most
`MAX_CONFIG_BYTES` is read (gradientd.files), the composer counts nodes, aliases and
nesting depth as it goes, building values counts every value an alias expands to (a
"billion laughs" document is refused after `MAX_YAML_VALUES`, not after gigabytes), and
a number may have at most `MAX_NUMBER_CHARS` characters. A car's config is 4-10 KiB,
300-600 values and 5 levels deep, so the limits leave a wide margin.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import yaml
import yaml.composer
import yaml.parser
import yaml.scanner

from gradientd.files import describe, read_regular

_MISSING: Any = object()

MAX_CONFIG_BYTES = 1 << 20  # a config file (car configs are 4-10 KiB)
MAX_YAML_NODES = 10_000  # nodes the composer may build (about 10 us each)
MAX_YAML_ALIASES = 1_000  # alias uses in the text
MAX_YAML_VALUES = 20_000  # values built, every alias expansion counted again
MAX_YAML_DEPTH = 32  # nesting of mappings and sequences
MAX_NUMBER_CHARS = 40  # digits (and sign, point, exponent) of one number
MAX_MESSAGE_CHARS = 2000  # of one error line (a key or value can be a megabyte)


class ConfigError(ValueError):
    """A config or DBC problem, reported on one line naming the file, line and key."""

    def __init__(
        self,
        message: str,
        *,
        file: str | Path | None = None,
        line: int | None = None,
        key: str | None = None,
    ) -> None:
        self.message = _one_line(message)
        self.file = str(file) if file is not None else None
        self.line = line
        self.key = _one_line(key, 120) if key is not None else None
        super().__init__(str(self))

    def __str__(self) -> str:
        where = ""
        if self.file:
            where = self.file + (f":{self.line}" if self.line else "") + ": "
        key = f"{self.key}: " if self.key else ""
        return f"{where}{key}{self.message}"


class MissingPackage(ConfigError):
    """A config that needs an optional package which is not installed (e.g. opendbc for a
    real car's DBC): the message names the pip extra; the commands exit 69, not 78."""


def _one_line(text: str, limit: int = MAX_MESSAGE_CHARS) -> str:
    """Whitespace (newlines included) collapsed, and at most `limit` characters."""
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


class _LineMap(dict):
    """A dict that remembers the (1-based) line of each key."""

    lines: dict[Any, int]
    line: int


class _LineList(list):
    lines: list[int]
    line: int


_COLLECTION_TAGS = ("tag:yaml.org,2002:map", "tag:yaml.org,2002:seq")
_NUMBER_TAGS = ("tag:yaml.org,2002:int", "tag:yaml.org,2002:float")


try:  # libyaml's scanner and parser (C), where PyYAML was built with it: 50-100x faster
    from yaml._yaml import CParser as _EventSource  # pyright: ignore[reportAssignmentType]
except ImportError:  # pragma: no cover - a pure-Python PyYAML

    class _EventSource(yaml.reader.Reader, yaml.scanner.Scanner, yaml.parser.Parser):  # type: ignore[no-redef]
        def __init__(self, stream: str) -> None:
            yaml.reader.Reader.__init__(self, stream)
            yaml.scanner.Scanner.__init__(self)
            yaml.parser.Parser.__init__(self)


class _BoundedLoader(yaml.composer.Composer, _EventSource, yaml.resolver.Resolver):
    """A safe YAML composer that counts nodes, aliases and depth as it goes, so an
    oversized or deeply nested document is refused before it is built (PyYAML's
    composer recurses once per level: 3,000 levels were a RecursionError). Events come
    from libyaml's C parser where there is one (the pure-Python scanner costs 1-4 us
    per character: a 1 MiB document took seconds); composing stays in Python, here."""

    def __init__(self, stream: str) -> None:
        _EventSource.__init__(self, stream)
        yaml.composer.Composer.__init__(self)
        yaml.resolver.Resolver.__init__(self)
        self._nodes = self._aliases = self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        event: Any = self.peek_event()  # compose_node is only called with an event ahead
        mark = event.start_mark  # libyaml's Mark or PyYAML's: both print as a position
        if isinstance(event, yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_YAML_ALIASES:
                raise yaml.composer.ComposerError(
                    None, None, f"more than {MAX_YAML_ALIASES:,} aliases", mark
                )
            return super().compose_node(parent, index)
        self._nodes += 1
        if self._nodes > MAX_YAML_NODES:
            raise yaml.composer.ComposerError(
                None, None, f"more than {MAX_YAML_NODES:,} values", mark
            )
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                raise yaml.composer.ComposerError(
                    None, None, f"nested deeper than {MAX_YAML_DEPTH} levels", mark
                )
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


class _Builder:
    """Builds plain values (with line numbers) from composed nodes, counting every value
    built: an alias is expanded each time it is used, so nine aliases of nine aliases
    would be 9**9 values ("billion laughs"); the count stops it at MAX_YAML_VALUES."""

    def __init__(self, file: str) -> None:
        self.file = file
        self.built = 0
        self.constructor = yaml.SafeLoader("")  # a SafeConstructor for scalars only

    def _error(self, node: yaml.Node, message: str) -> ConfigError:
        return ConfigError(message, file=self.file, line=node.start_mark.line + 1)

    def build(self, node: yaml.Node, depth: int = 0) -> Any:
        self.built += 1
        if self.built > MAX_YAML_VALUES:
            raise self._error(
                node, f"invalid YAML: aliases expand to more than {MAX_YAML_VALUES:,} values"
            )
        if depth > MAX_YAML_DEPTH:  # an alias inside its own anchor nests for ever
            raise self._error(node, f"invalid YAML: nested deeper than {MAX_YAML_DEPTH} levels")
        if isinstance(node, yaml.MappingNode | yaml.SequenceNode) and (
            node.tag not in _COLLECTION_TAGS
        ):
            # e.g. !!python/object/apply: refused, not silently read as a plain list or mapping
            raise self._error(node, f"invalid YAML: unsupported tag {node.tag!r}")
        if isinstance(node, yaml.MappingNode):
            out = _LineMap()
            out.lines = {}
            out.line = node.start_mark.line + 1
            for key_node, value_node in node.value:
                if not isinstance(key_node, yaml.ScalarNode):
                    raise self._error(key_node, "a mapping key must be a scalar")
                key = self.build(key_node, depth + 1)
                if key in out:
                    raise self._error(key_node, f"duplicate key {_fmt(key)}")
                out[key] = self.build(value_node, depth + 1)
                out.lines[key] = key_node.start_mark.line + 1
            return out
        if isinstance(node, yaml.SequenceNode):
            seq = _LineList(self.build(n, depth + 1) for n in node.value)
            seq.lines = [n.start_mark.line + 1 for n in node.value]
            seq.line = node.start_mark.line + 1
            return seq
        if node.tag in _NUMBER_TAGS and len(node.value) > MAX_NUMBER_CHARS:
            # int('9' * 5000) is refused by Python, 400 digits overflow float()
            raise self._error(
                node,
                f"invalid YAML: a number of {len(node.value):,} characters "
                f"(at most {MAX_NUMBER_CHARS})",
            )
        return self.constructor.construct_object(node, deep=True)


def parse_yaml(text: str, file: str | Path = "<string>") -> Section:
    """Parse YAML text safely (no object tags, bounded) into a root `Section` with lines."""
    file = str(file)
    if len(text) > MAX_CONFIG_BYTES:
        raise ConfigError(
            f"config is {len(text):,} characters, more than the {MAX_CONFIG_BYTES:,} allowed",
            file=file,
        )
    try:
        loader = _BoundedLoader(text)
        try:
            node = loader.get_single_node()
        finally:
            loader.dispose()
        data = {} if node is None else _Builder(file).build(node)
    except ConfigError:
        raise
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        problem = exc.problem or exc.context or "invalid YAML"
        raise ConfigError(f"invalid YAML: {problem}", file=file, line=line) from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"invalid YAML: {exc}", file=file) from None
    except (ValueError, OverflowError, RecursionError, MemoryError) as exc:
        # a scalar the safe constructor cannot build (a date out of range, ...)
        raise ConfigError(f"invalid YAML: {type(exc).__name__}: {exc}", file=file) from None
    if not isinstance(data, dict):
        raise ConfigError("the top level must be a mapping of sections", file=file, line=1)
    if not isinstance(data, _LineMap):
        data = _LineMap()
        data.lines, data.line = {}, 1
    return Section(data, "", file)


def load_yaml(path: str | Path) -> Section:
    """Read and parse a YAML config file; a missing or unreadable file, or one that is not a
    regular file (a directory, FIFO, device: refused without blocking), is a ConfigError."""
    try:
        data = read_regular(path, MAX_CONFIG_BYTES)
    except OSError as exc:
        raise ConfigError(f"cannot read config: {describe(exc)}", file=path) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError("config is not UTF-8 text", file=path) from None
    return parse_yaml(text, path)


def close_hint(name: str, candidates: Iterable[str]) -> str:
    """The hint " (did you mean A, B?)" naming the candidates closest to `name`, or ""."""
    candidates = list(candidates)
    close = difflib.get_close_matches(name, candidates, n=3, cutoff=0.5)
    if not close:
        close = [c for c in candidates if name.lower() in c.lower()][:3]
    return f" (did you mean {', '.join(close)}?)" if close else ""


def _fmt(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


class Section:
    """One YAML mapping with typed, validating getters; call `finish()` when done."""

    def __init__(self, data: _LineMap, path: str, file: str) -> None:
        self._data = data
        self.path = path
        self.file = file
        self._used: set[Any] = set()

    # -- plumbing -------------------------------------------------------------
    def key_path(self, key: Any) -> str:
        return f"{self.path}.{key}" if self.path else str(key)

    def line_of(self, key: Any) -> int:
        return self._data.lines.get(key, getattr(self._data, "line", 0))

    def error(self, key: Any, message: str) -> ConfigError:
        return ConfigError(message, file=self.file, line=self.line_of(key), key=self.key_path(key))

    def __contains__(self, key: Any) -> bool:
        return key in self._data

    def keys(self) -> Iterator[Any]:
        return iter(list(self._data.keys()))

    def raw(self, key: Any, default: Any = _MISSING) -> Any:
        self._used.add(key)
        if key not in self._data or self._data[key] is None:
            if default is _MISSING:
                raise ConfigError(
                    "missing required key",
                    file=self.file,
                    line=getattr(self._data, "line", None),
                    key=self.key_path(key),
                )
            return default
        return self._data[key]

    def finish(self) -> None:
        """Refuse keys nobody asked for, naming the first and suggesting a close match."""
        for key in self._data:
            if key not in self._used:
                known = [str(k) for k in self._used]
                close = difflib.get_close_matches(str(key), known, n=3)
                hint = f" (did you mean {', '.join(close)}?)" if close else ""
                if not close and known:
                    hint = f" (known keys: {', '.join(sorted(known))})"
                raise self.error(key, f"unknown key{hint}")

    def mark_used(self, *keys: Any) -> None:
        self._used.update(keys)

    # -- typed getters -------------------------------------------------------
    def number(
        self,
        key: Any,
        default: Any = _MISSING,
        *,
        gt: float | None = None,
        ge: float | None = None,
        lt: float | None = None,
        le: float | None = None,
    ) -> float:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"expected a number, got {_fmt(value)}")
        value = float(value)
        if not math.isfinite(value):
            raise self.error(key, f"expected a finite number, got {_fmt(value)}")
        for bound, ok, sym in (
            (gt, lambda b: value > b, ">"),
            (ge, lambda b: value >= b, ">="),
            (lt, lambda b: value < b, "<"),
            (le, lambda b: value <= b, "<="),
        ):
            if bound is not None and not ok(bound):
                raise self.error(key, f"expected a number {sym} {bound:g}, got {value:g}")
        return value

    def integer(
        self, key: Any, default: Any = _MISSING, *, ge: int | None = None, le: int | None = None
    ) -> int:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"expected an integer, got {_fmt(value)}")
        if ge is not None and value < ge:
            raise self.error(key, f"expected an integer >= {ge}, got {value}")
        if le is not None and value > le:
            raise self.error(key, f"expected an integer <= {le}, got {value}")
        return value

    def string(self, key: Any, default: Any = _MISSING, *, choices: tuple[str, ...] = ()) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str) or not value:
            raise self.error(key, f"expected a non-empty string, got {_fmt(value)}")
        if choices and value not in choices:
            raise self.error(key, f"expected one of {', '.join(choices)}, got {value!r}")
        return value

    def boolean(self, key: Any, default: Any = _MISSING) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {_fmt(value)}")
        return value

    def numbers(self, key: Any, default: Any = _MISSING, *, min_len: int = 1) -> tuple[float, ...]:
        value = self.raw(key, default)
        if not isinstance(value, list) or len(value) < min_len:
            raise self.error(key, f"expected a list of at least {min_len} numbers")
        out = []
        for item in value:
            if (
                isinstance(item, bool)
                or not isinstance(item, int | float)
                or not math.isfinite(float(item))
            ):
                raise self.error(key, f"expected a list of numbers, found {_fmt(item)}")
            out.append(float(item))
        return tuple(out)

    def strings(self, key: Any, default: Any = _MISSING) -> tuple[str, ...]:
        value = self.raw(key, default)
        if isinstance(value, str):
            return (value,)
        if (
            not isinstance(value, list)
            or not value
            or not all(isinstance(v, str) and v for v in value)
        ):
            raise self.error(key, "expected a string or a list of strings")
        return tuple(value)

    def section(self, key: Any, default: Any = _MISSING) -> Section:
        """A nested mapping; with a default of None an absent key gives an empty section."""
        value = self.raw(key, _LineMap() if default is None else default)
        if not isinstance(value, dict):
            raise self.error(key, f"expected a mapping, got {_fmt(value)}")
        if not isinstance(value, _LineMap):
            lm = _LineMap(value)
            lm.lines, lm.line = {}, self.line_of(key)
            value = lm
        return Section(value, self.key_path(key), self.file)

    def optional_section(self, key: Any) -> Section | None:
        if key not in self._data or self._data[key] is None:
            self._used.add(key)
            return None
        return self.section(key)
