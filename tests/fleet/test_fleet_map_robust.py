"""gradientd map against a bad drive (issue #25): simulated fleet drives, method fusion.

Four clean 150 s runs of the hilly route (route seed 3), run 4 with its ESC accelerometer
+0.5 m/s^2 off (valid bit, counter and checksum right: the estimator believes it, VALID
throughout), and two runs of another route (seed 5), batch-replayed with the fusion
config plus GNSS; then `gradientd map` on chosen drives, scored against the truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from fleetkit import FUSION_CONFIG, gnss_config, route_runs

from gradientd.commands.cli import main
from gradientd.fleet import mapmatch, roadmap

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these

ROUTE_S = 150.0
CLEAN = [f"hilly_route3-run{k}" for k in range(4)]
BIASED = "hilly_route3-run4-accel"
OTHER = [f"hilly_route5-run{k}" for k in range(2)]
MARGIN_DEG = 0.005  # the clean map's accuracy may not get worse by more (issue #25)


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    root = tmp_path_factory.mktemp("robust")
    logs = root / "logs"
    route_runs(logs, 3, range(4), ROUTE_S)
    route_runs(logs, 3, [4], ROUTE_S, accel_bias_mps2={4: 0.5})
    route_runs(logs, 5, range(2), ROUTE_S)
    config = gnss_config(FUSION_CONFIG, root / "fusion.yaml")
    out = root / "fleet"
    assert main(["batch", str(logs), "--out", str(out), "--config", str(config),
                 "--jobs", "2", "--quiet"]) == 0  # fmt: skip
    return root


def drive(root: Path, name: str) -> Path:
    return root / "fleet" / "drives" / f"{name}.parquet"


def run_map(root: Path, files: list[Path], out: Path, capsys) -> tuple[int, str]:
    truth = root / "logs" / "hilly_route3-run0.truth.csv"
    code = main(["map", *map(str, files), "--out", str(out), "--truth", str(truth)])
    return code, capsys.readouterr().err


def map_rms(folder: Path) -> float:
    """The map's per-segment RMS error against the truth (map.parquet's truth column)."""
    t = pq.read_table(folder / "map.parquet").to_pydict()
    g = np.array(t["grade_deg"], dtype=float)
    truth = np.array(t["truth_grade_deg"], dtype=float)
    return roadmap.rms(g - truth)


@pytest.fixture(scope="module")
def clean_rms(fleet, tmp_path_factory) -> float:
    out = tmp_path_factory.mktemp("clean_map")
    assert main(["map", *(str(drive(fleet, n)) for n in CLEAN), "--out", str(out), "--truth",
                 str(fleet / "logs" / "hilly_route3-run0.truth.csv")]) == 0  # fmt: skip
    summary = json.loads((out / "map.json").read_text())
    assert summary["excluded"] == []  # no clean drive left out
    assert summary["segment_means_gated_out"] <= 0.01 * summary["segment_means"]
    rms = map_rms(out)
    assert rms < 0.1  # measured 0.082: four short drives
    return rms


def edited(src: Path, dest: Path, rows: slice | int) -> Path:
    """The drive's table with `rows` of its valid estimates at 89 deg, sigma 1e-9."""
    table = pq.read_table(src)
    cols = {c: table.column(c).to_numpy(zero_copy_only=False).copy() for c in table.column_names}
    idx = np.flatnonzero(cols["valid"])[rows]
    cols["grade_deg"][idx] = 89.0
    cols["grade_std_deg"][idx] = 1e-9
    cols["lead_deg"][idx] = 0.0
    pq.write_table(pa.table(cols), dest)
    return dest


def test_a_drive_with_a_biased_accelerometer_is_named_and_left_out(
    fleet, clean_rms, tmp_path, capsys
) -> None:
    code, err = run_map(fleet, [*(drive(fleet, n) for n in CLEAN), drive(fleet, BIASED)],
                        tmp_path, capsys)  # fmt: skip
    assert code == 0
    summary = json.loads((tmp_path / "map.json").read_text())
    assert summary["excluded"] == [BIASED]
    bad = next(d for d in summary["drives"] if d["drive"] == BIASED)
    # asin(0.5 / 9.81) = 2.92 deg, less what the fusion's online offset learning (issue #27
    # item 2) takes out within the drive (1.98 deg left on this 150 s drive)
    assert 1.0 < bad["bias_deg"] < 3.2
    line = next(x for x in err.splitlines() if x.startswith(f"map: drive {BIASED} left out"))
    assert f"{bad['bias_deg']:+.2f} deg" in line
    assert map_rms(tmp_path) <= clean_rms + MARGIN_DEG
    # what it would have done (the combination before issue #25, without the altitude fit,
    # which takes out most of a 150 s drive's offset by itself)
    tracks, proj = [], None
    for name in [*CLEAN, BIASED]:
        t, proj = mapmatch.track_from_table(name, pq.read_table(drive(fleet, name)), proj)
        tracks.append(t)
    line_ = mapmatch.build_centre_line(tracks, mapmatch.MatchSettings())
    before = roadmap.build_map(tracks, line_, proj, robust=False)
    truth = roadmap.truth_by_segment(fleet / "logs" / "hilly_route3-run0.truth.csv", before)
    assert roadmap.rms(before.grade_deg - truth) > 0.4


def test_one_estimate_at_89_deg_with_sigma_1e9_does_not_move_the_map(
    fleet, clean_rms, tmp_path, capsys
) -> None:
    bad = edited(drive(fleet, CLEAN[3]), tmp_path / f"{CLEAN[3]}.parquet", 3000)
    code, _ = run_map(fleet, [*(drive(fleet, n) for n in CLEAN[:3]), bad], tmp_path / "m",
                      capsys)  # fmt: skip
    assert code == 0
    summary = json.loads((tmp_path / "m" / "map.json").read_text())
    assert summary["excluded"] == []  # one bad estimate is not a bad drive
    assert next(d for d in summary["drives"] if d["drive"] == CLEAN[3])["segments_gated_out"] >= 1
    assert map_rms(tmp_path / "m") <= clean_rms + MARGIN_DEG


def test_a_drive_at_89_deg_with_sigma_1e9_everywhere_is_left_out(
    fleet, clean_rms, tmp_path, capsys
) -> None:
    bad = edited(drive(fleet, BIASED), tmp_path / "liar.parquet", slice(None))
    code, err = run_map(fleet, [*(drive(fleet, n) for n in CLEAN), bad], tmp_path / "m", capsys)
    assert code == 0
    assert json.loads((tmp_path / "m" / "map.json").read_text())["excluded"] == ["liar"]
    assert "map: drive liar left out" in err
    assert map_rms(tmp_path / "m") <= clean_rms + MARGIN_DEG


def test_drives_of_two_roads_get_a_map_each(fleet, clean_rms, tmp_path, capsys) -> None:
    """The other route's drives listed first (the first drive used to set the road)."""
    files = [*(drive(fleet, n) for n in OTHER), *(drive(fleet, n) for n in CLEAN)]
    code, err = run_map(fleet, files, tmp_path, capsys)
    assert code == 0
    assert "the drives are on 2 roads" in err
    assert not (tmp_path / "map.json").exists()  # one folder per road
    roads = {k: json.loads((tmp_path / f"road-{k}" / "map.json").read_text()) for k in (1, 2)}
    assert [d["drive"] for d in roads[1]["drives"]] == CLEAN
    assert [d["drive"] for d in roads[2]["drives"]] == OTHER
    assert f"map: road-2: drives {', '.join(OTHER)}" in err
    assert "not a truth of this road" in err  # route 3's truth: scored on road 1 only
    assert map_rms(tmp_path / "road-1") == pytest.approx(clean_rms, abs=MARGIN_DEG)
    assert (tmp_path / "road-2" / "map.geojson").stat().st_size > 1000
