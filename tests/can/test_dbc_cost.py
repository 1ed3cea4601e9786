"""A DBC's parse is bounded by its cost, not only by its size (issue #28), measured in a
fresh process each (peak RSS; time as the process's CPU time, which host load does not
stretch: the parse and the refusal are CPU work, and a loaded host made wall-time bounds
measure the load):

- a DBC just under MAX_DBC_TOKENS loads, within the parse budget (~62 MiB over the
  interpreter's own ~31 MiB) and in seconds;
- one long comment (cantools: ~220 B per character while it reads a string) is refused
  by its length, naming its line;
- one over it, and one of 31 MB (under the 32 MiB file cap: 1.3 GB and 38 s for cantools),
  are refused with one line naming the file, before cantools sees them, in well under a
  second, after reading only a prefix of the file (its size does not matter);
- the largest DBC opendbc ships is well inside the bound;
- the cost estimate (tokens x COST_BYTES_PER_TOKEN) is within 25 % of what the parse took.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from gradientd.can.dbc import read_dbc
from gradientd.can.dbc_bounds import (
    LARGEST_OPENDBC_TOKENS,
    MAX_DBC_TOKENS,
    check_parse_cost,
    count_tokens,
    parse_cost,
)
from gradientd.validate import ConfigError

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these

REPO = Path(__file__).resolve().parents[2]
BASE_RSS_MIB = 31.0  # python + cantools imported, before any DBC (scripts/dbc-cost.py)
BUDGET_MIB = 65.0  # the parse's share of the unit's 256 MiB (gradientd.can.dbc_bounds)


def _script():
    spec = importlib.util.spec_from_file_location("dbc_cost", REPO / "scripts" / "dbc-cost.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("dbc_cost", module)
    spec.loader.exec_module(module)
    return module


def _near_cap(path: Path, share: float) -> Path:
    """A synthetic DBC of `share` x MAX_DBC_TOKENS tokens."""
    dc = _script()
    size = 1 << 20
    dc.write_dbc(path, size, "signals")
    per_byte = count_tokens(path.read_bytes()) / path.stat().st_size
    dc.write_dbc(path, int(share * MAX_DBC_TOKENS / per_byte), "signals")
    return path


def test_a_dbc_just_under_the_bound_loads_within_the_budget(tmp_path) -> None:
    path = _near_cap(tmp_path / "near.dbc", 0.95)
    tokens = count_tokens(path.read_bytes())
    assert 0.85 * MAX_DBC_TOKENS < tokens <= MAX_DBC_TOKENS
    r = _script().measure(path, "bounded")
    grew = r["rss_mib"] - BASE_RSS_MIB
    estimate = parse_cost(path.read_bytes()) / 2**20
    print(f"{tokens:,} tokens, {path.stat().st_size / 2**20:.2f} MiB: peak RSS "
          f"{r['rss_mib']:.0f} MiB, {r['s']:.2f} s ({r['cpu_s']:.2f} s of CPU); estimate "
          f"{estimate:.0f} MiB")  # fmt: skip
    assert r["error"] is None
    assert grew < BUDGET_MIB * 1.1
    assert r["cpu_s"] < 5.0  # within the reload's 10 s (daemon.reload_timeout_s), with margin
    assert abs(estimate - grew) < 0.25 * grew


@pytest.mark.parametrize("size_mib", [4, 31])
def test_a_dbc_over_the_bound_is_refused_fast_with_one_line(tmp_path, size_mib) -> None:
    path = tmp_path / f"big-{size_mib}.dbc"
    _script().write_dbc(path, size_mib << 20, "signals")
    r = _script().measure(path, "bounded")
    print(
        f"{size_mib} MiB: refused in {r['s']:.2f} s ({r['cpu_s']:.2f} s of CPU), peak RSS "
        f"{r['rss_mib']:.0f} MiB: {r['error']}"
    )
    assert r["error"] is not None and "too large to parse within the memory budget" in r["error"]
    assert r["cpu_s"] < 1.5  # 0.27-0.30 s unloaded
    assert r["rss_mib"] < BASE_RSS_MIB + 8  # a prefix read (~1.3 MiB), whatever the size
    with pytest.raises(ConfigError) as info:
        read_dbc(path)
    message = str(info.value)
    assert str(path) in message and "\n" not in message
    assert f"more than {MAX_DBC_TOKENS:,} tokens" in message


def test_one_long_comment_is_refused_fast_with_its_line(tmp_path) -> None:
    """cantools holds ~220 B per character of a string while it reads it: a DBC of one
    2 MiB comment took 447 MiB RSS. Refused by the string's length, with its line."""
    path = tmp_path / "comment.dbc"
    text = (REPO / "dbc" / "gradientd.dbc").read_text()
    path.write_text(text + '\nCM_ BO_ 160 "' + "x" * (2 << 20) + '";\n')
    r = _script().measure(path, "bounded")
    print(f"2 MiB comment: refused in {r['s']:.2f} s ({r['cpu_s']:.2f} s of CPU), peak RSS "
          f"{r['rss_mib']:.0f} MiB")  # fmt: skip
    assert r["error"] is not None and "a quoted string of more than 16,384 bytes" in r["error"]
    assert r["cpu_s"] < 1.5 and r["rss_mib"] < BASE_RSS_MIB + 8
    with pytest.raises(ConfigError) as info:
        read_dbc(path)
    assert info.value.line == text.count("\n") + 2


def test_the_largest_opendbc_dbc_is_well_inside_the_bound() -> None:
    opendbc = pytest.importorskip("opendbc")
    dbc = next(Path(opendbc.__file__).parent.rglob("ford_lincoln_base_pt.dbc"))
    tokens = count_tokens(dbc.read_bytes())
    assert tokens == LARGEST_OPENDBC_TOKENS
    assert tokens < MAX_DBC_TOKENS / 1.8
    check_parse_cost(dbc.read_bytes(), dbc)  # not refused
    assert read_dbc(dbc).db.messages
