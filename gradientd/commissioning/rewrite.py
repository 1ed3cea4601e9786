"""The corrected config: the user's YAML text with only the keys a fix changes edited.

ruamel.yaml (round-trip YAML) is not a dependency, and re-emitting the document with
PyYAML would lose every comment (the sources of each value, the reasons for a choice).
So each edit is made on the text: PyYAML's composer gives every key and value node its
start and end position, and an edit replaces exactly one value's characters (the rest of
the line, its comment included, stays), inserts one `key: value` line into a block
mapping (at its keys' indentation, after its last entry) or one `, key: value` into a
flow mapping (`{...}`), or removes one key's line (block) or `key: value` (flow). New
values are written in flow style on one line. After each edit the text is parsed again;
`rewrite` ends with a header comment that lists what changed, and the caller loads the
result as a config (gradientd.config.parse_config) before writing it.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from typing import Any

import yaml

from gradientd.commissioning.findings import DELETE, Edit
from gradientd.commissioning.flow import RewriteError, emit


def _key_text(key: Any) -> str:
    return emit(key)


def _compose(text: str) -> yaml.MappingNode:
    node = yaml.compose(text, Loader=yaml.SafeLoader)
    if not isinstance(node, yaml.MappingNode):
        raise RewriteError("the config is not a mapping")
    return node


def _key_matches(node: yaml.Node, key: str) -> bool:
    return isinstance(node, yaml.ScalarNode) and str(node.value) == str(key)


def _find(node: yaml.MappingNode, key: str) -> tuple[yaml.Node, yaml.Node] | None:
    for k, v in node.value:
        if _key_matches(k, key):
            return k, v
    return None


def _line_end(text: str, index: int) -> int:
    """The index just after the newline ending the line that holds `index`."""
    nl = text.find("\n", index)
    return len(text) if nl < 0 else nl + 1


def _stop(text: str, node: yaml.Node) -> int:
    """Where the value's lines end: the start of the line after its last character (a
    block collection's end mark is already at the next key, after that line's indent)."""
    end = node.end_mark.index
    if isinstance(node, (yaml.MappingNode, yaml.SequenceNode)) and not _is_flow(node):
        start = text.rfind("\n", 0, end) + 1
        if not text[start:end].strip():
            return start
    if end > 0 and text[end - 1] == "\n":
        return end
    return _line_end(text, max(end - 1, 0))


def _nested(path: Sequence[str], value: Any) -> Any:
    for key in reversed(path):
        value = {key: value}
    return value


def _is_flow(node: yaml.Node) -> bool:
    return bool(getattr(node, "flow_style", False))


def _set(text: str, path: Sequence[str], value: Any) -> str:
    node: yaml.Node = _compose(text)
    for depth, key in enumerate(path):
        if not isinstance(node, yaml.MappingNode):
            raise RewriteError(f"{'.'.join(path[:depth])} is not a mapping")
        found = _find(node, key)
        rest = path[depth + 1 :]
        if found is None:
            return _insert(text, node, key, _nested(rest, value))
        k, v = found
        if not rest:
            return _replace(text, k, v, value)
        if not isinstance(v, yaml.MappingNode):
            # e.g. `integrity: toyota` where a mapping is needed: the caller gives the
            # whole new value for such keys; here the scalar is replaced by the mapping
            return _replace(text, k, v, _nested(rest, value))
        node = v
    raise RewriteError("empty path")


def _replace(text: str, key: yaml.Node, old: yaml.Node, value: Any) -> str:
    new = emit(value)
    if isinstance(old, yaml.ScalarNode) or _is_flow(old):
        a, b = old.start_mark.index, old.end_mark.index
        if isinstance(old, yaml.ScalarNode) and old.value == "" and a == b:
            return text[:a] + " " + new + text[b:]  # `key:` with nothing after it
        tail = text[b:]
        m = re.match(r"( +)#", tail)
        if m:  # keep the line's comment in its column where there is room
            pad = max(1, len(m.group(1)) - (len(new) - (b - a)))
            tail = " " * pad + tail[len(m.group(1)) :]
        return text[:a] + new + tail
    # a block collection: `key:` then indented lines; put the new value after the colon
    colon = text.index(":", key.end_mark.index)
    line_end = _line_end(text, colon)
    comment = text[colon + 1 : line_end].rstrip("\n")
    comment = comment if comment.strip().startswith("#") else ""
    return text[: colon + 1] + " " + new + comment + "\n" + text[_stop(text, old) :]


def _insert(text: str, mapping: yaml.MappingNode, key: str, value: Any) -> str:
    entry = f"{_key_text(key)}: {emit(value)}"
    if _is_flow(mapping):
        close = mapping.end_mark.index - 1
        if text[close] != "}":
            raise RewriteError(f"cannot add {key}: the flow mapping does not end in }}")
        inner = text[mapping.start_mark.index + 1 : close].strip()
        sep = ", " if inner else ""
        return text[:close].rstrip() + sep + entry + text[close:]
    if not mapping.value:
        raise RewriteError(f"cannot add {key} to an empty mapping")
    indent = mapping.value[0][0].start_mark.column
    at = _stop(text, mapping.value[-1][1])
    while at > 0:  # not after the blank lines that end the mapping
        prev = text.rfind("\n", 0, at - 1) + 1
        if text[prev:at].strip():
            break
        at = prev
    while at < len(text):  # after a comment that goes on from the last entry's line
        nxt = _line_end(text, at)
        line = text[at:nxt]
        if not line.lstrip().startswith("#") or len(line) - len(line.lstrip()) <= indent:
            break
        at = nxt
    if at == len(text) and not text.endswith("\n"):
        text += "\n"
        at = len(text)
    return text[:at] + " " * indent + entry + "\n" + text[at:]


def _delete(text: str, path: Sequence[str]) -> str:
    node: yaml.Node = _compose(text)
    parent: yaml.MappingNode | None = None
    found = None
    for key in path:
        if not isinstance(node, yaml.MappingNode):
            return text
        found = _find(node, key)
        if found is None:
            return text
        parent, node = node, found[1]
    assert parent is not None and found is not None
    k, v = found
    if _is_flow(parent):
        a, b = k.start_mark.index, v.end_mark.index
        after = text[b:]
        m = re.match(r"\s*,\s*", after)
        if m:
            return text[:a] + after[m.end() :]
        before = text[:a]
        m2 = re.search(r",\s*$", before)
        if m2:
            return before[: m2.start()] + after
        return before + after
    if len(parent.value) == 1:
        raise RewriteError(f"cannot remove {'.'.join(path)}: the only key of its mapping")
    start = text.rfind("\n", 0, k.start_mark.index) + 1
    if text[start : k.start_mark.index].strip():
        raise RewriteError(f"cannot remove {'.'.join(path)}: it does not start its line")
    return text[:start] + text[_stop(text, v) :]


def apply_edit(text: str, edit: Edit) -> str:
    """The text with one edit made."""
    if edit.value is DELETE:
        return _delete(text, edit.path)
    return _set(text, edit.path, edit.value)


def header(lines: Iterable[str], source: str) -> str:
    """The comment put at the top of a corrected config."""
    out = [f"# Corrected by `gradientd check-config --write-config` from {source}:"]
    out += [f"#   {line}" for line in lines]
    out.append("# (every other line as it was)")
    return "\n".join(out) + "\n"


def rewrite(text: str, edits: Sequence[Edit], source: str = "a recording") -> str:
    """The config text with the edits made (in order) and a header saying what changed."""
    done: list[str] = []
    for edit in edits:
        text = apply_edit(text, edit)
        done.append(edit.describe())
    if not done:
        return text
    return header(dict.fromkeys(done), source) + text


def raw_config(text: str) -> dict[str, Any]:
    """The config as plain data (for the checks: which keys the user wrote)."""
    data = yaml.safe_load(text)
    return data if isinstance(data, dict) else {}
