"""The corrected config is the user's text with only the edited keys changed: what YAML
reads back is the edit applied to the data, every other line (comments included) is as it
was, and a header says what changed."""

from __future__ import annotations

import copy
import difflib
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from gradientd.commissioning.findings import DELETE, Edit
from gradientd.commissioning.flow import emit
from gradientd.commissioning.rewrite import apply_edit, rewrite

REPO = Path(__file__).resolve().parents[2]
SHIPPED = sorted((REPO / "configs").glob("*.yaml"))
SONATA = (REPO / "configs" / "hyundai-sonata-lf-6at.yaml").read_text()


def _set(data: dict[str, Any], path: tuple[str, ...], value: Any) -> None:
    for key in path[:-1]:
        if not isinstance(data.get(key), dict):
            data[key] = {}
        data = data[key]
    if value is DELETE:
        data.pop(path[-1], None)
    else:
        data[path[-1]] = value


def _changed(a: str, b: str) -> list[str]:
    return [line for line in difflib.ndiff(a.splitlines(), b.splitlines())
            if line[:1] in "+-"]  # fmt: skip


def _paths(data: Any, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    out = []
    if isinstance(data, dict):
        for k, v in data.items():
            if isinstance(k, str):
                out.append((*prefix, k))
                out += _paths(v, (*prefix, k))
    return out


values = st.one_of(
    st.integers(-1000, 1000),
    st.floats(-1e4, 1e4, allow_nan=False).map(lambda x: round(x, 4)),
    st.sampled_from(["km/h", "m/s^2", "none", "reverse", "TCU13.CF_Tcu_TarGr", "a b", "yes"]),
    st.dictionaries(st.integers(0, 15), st.sampled_from([1, 2, "park", "reverse"]), max_size=4),
    st.lists(st.sampled_from(["WHL_SPD_FL", "WHL_SPD_RR"]), min_size=1, max_size=3),
)


@settings(max_examples=80, deadline=None)
@given(config=st.sampled_from(SHIPPED), pick=st.integers(0, 10_000), new=st.booleans(),
       value=values, delete=st.booleans())  # fmt: skip
@pytest.mark.slow
def test_an_edit_changes_the_data_as_it_says_and_nothing_else(
    config: Path, pick: int, new: bool, value: Any, delete: bool
) -> None:
    text = config.read_text()
    data = yaml.safe_load(text)
    paths = [p for p in _paths(data) if p[0] in ("vehicle", "can", "signals", "daemon")]
    path = paths[pick % len(paths)]
    if new:
        parent = path[:-1] if not isinstance(_get(data, path), dict) else path
        path = (*parent, "commissioning_key")
        delete = False
    if delete:
        parent = _get(data, path[:-1]) if len(path) > 1 else data
        if len(parent) == 1 or isinstance(_get(data, path), dict):
            return  # the only key of its mapping / a whole block: not what fixes remove
        value = DELETE
    out = apply_edit(text, Edit(path, value))
    want = copy.deepcopy(data)
    _set(want, path, value)
    assert yaml.safe_load(out) == want
    # only the edited entry's lines change
    assert len([c for c in _changed(text, out) if c.startswith("+")]) <= 1


def _get(data: Any, path: tuple[str, ...]) -> Any:
    for k in path:
        data = data[k]
    return data


def test_comments_stay_in_their_column() -> None:
    out = apply_edit(SONATA, Edit(("daemon", "listen_only"), False))
    line = next(x for x in out.splitlines() if "listen_only" in x)
    old = next(x for x in SONATA.splitlines() if "listen_only" in x)
    assert line.index("#") == old.index("#") and line.split("#")[1] == old.split("#")[1]


def test_a_key_goes_after_the_comment_that_continues_the_last_entry() -> None:
    out = apply_edit(SONATA, Edit(("daemon", "new_key"), 1))
    lines = out.splitlines()
    i = lines.index("  new_key: 1")
    assert "your car first" in lines[i - 1]  # the listen_only comment's second line


def test_flow_mappings_are_edited_in_place() -> None:
    out = apply_edit(SONATA, Edit(("signals", "engine_speed", "scale"), 0.5))
    assert "  engine_speed: {message: EMS11, signal: N, timeout_s: 0.1, scale: 0.5}" in out
    out = apply_edit(out, Edit(("signals", "engine_speed", "timeout_s"), DELETE))
    assert "  engine_speed: {message: EMS11, signal: N, scale: 0.5}" in out


def test_a_missing_section_is_made_and_a_scalar_becomes_a_mapping() -> None:
    text = "can:\n  dbc: x.dbc\n  integrity: hyundai   # the car's\nsignals: {}\n"
    out = apply_edit(text, Edit(("can", "ranges", "A.B"), "none"))
    assert yaml.safe_load(out)["can"]["ranges"] == {"A.B": "none"}
    value = {"scheme": "hyundai", "messages": {"TCU13": "unprotected"}}
    out = apply_edit(out, Edit(("can", "integrity"), value))
    assert yaml.safe_load(out)["can"]["integrity"] == value
    assert "# the car's" in out


def test_the_header_lists_the_changes_once() -> None:
    edits = [Edit(("vehicle", "tyre_radius_m"), 0.3345), Edit(("vehicle", "tyre_radius_m"), 0.3345)]
    out = rewrite(SONATA, edits, "track.log")
    head = out.split("\n\n")[0].splitlines()
    assert head[0].startswith("# Corrected by `gradientd check-config --write-config` from ")
    assert sum("vehicle.tyre_radius_m: 0.3345" in h for h in head) == 1
    assert rewrite(SONATA, [], "track.log") == SONATA


@pytest.mark.parametrize(
    ("value", "text"),
    [(0.1, "0.1"), (2.0, "2.0"), (-1.0, "-1.0"), (1e-7, "1.0e-07"), (100.3125, "100.3125"),
     ("none", "none"),
     ("yes", '"yes"'), ("m/s^2", '"m/s^2"'), ({0: "park", 1: 1}, "{0: park, 1: 1}"),
     (["A", "B"], "[A, B]"), (True, "true")],
)  # fmt: skip
def test_emit(value: Any, text: str) -> None:
    assert emit(value) == text
    assert yaml.safe_load(f"k: {emit(value)}")["k"] == value
