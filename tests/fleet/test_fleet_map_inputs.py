"""`gradientd map` on inputs it cannot use (issue #28): one line naming the file and a
sysexits code, never a pyarrow traceback."""

from __future__ import annotations

import random
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from gradientd.commands.cli import main
from gradientd.commands.map import MAP_COLUMNS

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these


def drive_table(rows: int = 2000) -> pa.Table:
    """A drive table of the batch's columns (the map's inputs), on a straight road."""
    t = [0.1 * i for i in range(rows)]
    cols = {c: [0.0] * rows for c in MAP_COLUMNS}
    cols["t_s"] = t
    cols["speed_mps"] = [15.0] * rows
    cols["latitude_deg"] = [52.0 + 1.35e-5 * i for i in range(rows)]
    cols["longitude_deg"] = [-1.0] * rows
    cols["gnss_fix"] = [1.0] * rows
    cols["grade_std_deg"] = [0.2] * rows
    cols["valid"] = [True] * rows
    return pa.table(cols)


def _bad(kind: str, path: Path) -> Path:
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "garbage":
        path.write_bytes(random.Random(0).randbytes(5000))
    elif kind == "cut_short":
        pq.write_table(drive_table(), path)
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif kind == "not_a_drive":
        pq.write_table(pa.table({"latitude_deg": [1.0, 2.0], "something": [3, 4]}), path)
    return path


@pytest.mark.parametrize("kind", ["empty", "garbage", "cut_short", "not_a_drive"])
def test_a_bad_parquet_is_one_line_naming_it(tmp_path, capsys, kind) -> None:
    drives = tmp_path / "fleet" / "drives"
    drives.mkdir(parents=True)
    pq.write_table(drive_table(), drives / "good.parquet")
    bad = _bad(kind, drives / "bad.parquet")
    code = main(["map", str(tmp_path / "fleet"), "--out", str(tmp_path / "map")])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 65, err
    assert len(lines) == 1 and str(bad) in lines[0] and "Traceback" not in err, err
    assert not (tmp_path / "map" / "map.parquet").exists()


def test_the_good_table_alone_makes_a_map(tmp_path, capsys) -> None:
    """(the bad-input tests' good drive is one the map takes)"""
    drives = tmp_path / "fleet" / "drives"
    drives.mkdir(parents=True)
    pq.write_table(drive_table(), drives / "good.parquet")
    assert main(["map", str(tmp_path / "fleet"), "--out", str(tmp_path / "map")]) == 0
    assert (tmp_path / "map" / "map.parquet").is_file()


def test_missing_inputs_bad_arguments_and_a_bad_truth_csv(tmp_path, capsys) -> None:
    assert main(["map", str(tmp_path / "nope"), "--out", str(tmp_path / "m")]) == 66
    drives = tmp_path / "fleet" / "drives"
    drives.mkdir(parents=True)
    pq.write_table(drive_table(), drives / "good.parquet")
    fleet, out = str(tmp_path / "fleet"), str(tmp_path / "m")
    assert main(["map", fleet, "--out", out, "--segment-m", "0"]) == 64
    assert main(["map", fleet, "--out", out, "--truth", str(tmp_path / "none.csv")]) == 66
    truth = tmp_path / "truth.csv"
    truth.write_text("a,b\n1,2\n")
    assert main(["map", fleet, "--out", out, "--truth", str(truth)]) == 65
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["map", fleet, "--out", str(blocker / "m")]) == 73
    for line in capsys.readouterr().err.strip().splitlines():
        assert line.startswith(("gradientd", "map:")), line
