"""gradientd batch on a local process pool: the same estimates as replay, summary, re-runs."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from fleetkit import CONFIG, copy_logs

from gradientd.commands.cli import main
from gradientd.fleet.batch import finish, plan, run_batch
from gradientd.fleet.drives import discover
from gradientd.fleet.engines import LocalPool
from gradientd.fleet.records import read_record
from gradientd.fleet.table import temp_name
from gradientd.fleet.worker import parquet_path, record_path
from gradientd.replay import replay


def batch(*argv: str) -> int:
    return main(["batch", *argv])


def replay_rows(logs, config):
    rows = []

    def keep(est, incl, gear, ref):
        rows.append(
            {
                "t_s": est.t_s,
                "grade_deg": est.grade_deg,
                "valid": est.valid,
                "status": est.status.name,
                "grade_std_deg": est.grade_std_deg,
                "speed_mps": est.speed_mps,
                "gear": None if gear != gear else int(gear),
                "mass_kg": est.mass_kg,
                "inclinometer_deg": None if incl != incl else incl,
                "reference_deg": None if ref != ref else ref,
            }
        )

    summary = replay([str(p) for p in logs], config, on_estimate=keep)
    return rows, summary


@pytest.fixture(scope="module")
def fleet(source_logs, tmp_path_factory):
    """A batch over a directory: a1, a2, u1 one file each, a3 as a drive of two parts."""
    root = tmp_path_factory.mktemp("fleet_in")
    logs = copy_logs(source_logs, root / "single", ["a1", "a2", "u1"])
    lines = source_logs["a3"].read_text().splitlines(keepends=True)
    parts = root / "split" / "a3"
    parts.mkdir(parents=True)
    (parts / "part_1.log").write_text("".join(lines[: len(lines) // 2]))
    (parts / "part_2.log").write_text("".join(lines[len(lines) // 2 :]))
    out = tmp_path_factory.mktemp("fleet_out")
    code = batch(
        str(root / "single"), str(root / "split"), "--group", "dir", "--out", str(out),
        "--config", str(CONFIG), "--jobs", "2", "--quiet",
    )  # fmt: skip
    return root, logs, parts, out, code


@pytest.mark.slow
def test_every_drive_is_written_with_replays_very_estimates(fleet, source_logs, config) -> None:
    root, _logs, _parts, out, code = fleet
    assert code == 0
    # --group dir: the folder "single" is one drive of three logs, "a3" one of two parts
    drives = discover([root / "single", root / "split"], group="dir")
    assert [d.drive_id for d in drives] == ["single", "a3"]
    for drive in drives:
        table = pq.read_table(parquet_path(out, drive.drive_id))
        expected, summary = replay_rows(drive.logs, config)
        got = table.select(list(expected[0])).to_pylist()
        assert got == expected  # bit for bit: the same pipeline
        assert len(got) == summary.estimates > 500
        meta = table.schema.metadata
        assert meta[b"gradientd.drive"].decode() == drive.drive_id


def test_a_drive_of_consecutive_parts_equals_the_whole_log(fleet, source_logs, config) -> None:
    _, _, _parts, out, _ = fleet
    whole, _ = replay_rows([source_logs["a3"]], config)
    table = pq.read_table(parquet_path(out, "a3"))
    assert table.select(list(whole[0])).to_pylist() == whole


def test_fleet_summary_has_a_row_per_drive_with_the_replay_figures(fleet, config) -> None:
    _root, _, _, out, _ = fleet
    summary = pq.read_table(out / "fleet_summary.parquet").to_pylist()
    assert [r["drive"] for r in summary] == ["single", "a3"]
    csv_text = (out / "fleet_summary.csv").read_text().splitlines()
    assert csv_text[0].startswith("drive,state,error,issues,duration_s,distance_m,coverage")
    assert len(csv_text) == 3
    for row in summary:
        rec = read_record(record_path(out, row["drive"]))
        logs = rec.logs
        _, s = replay_rows(logs, config)
        assert row["state"] == "ok" and row["error"] == ""
        assert row["estimates"] == s.estimates and row["valid_estimates"] == s.valid_estimates
        assert row["frames"] == s.log_stats.frames and row["frames_used"] == s.frames_used
        assert row["valid_share"] == pytest.approx(s.valid_estimates / s.estimates)
        assert 0.5 < row["coverage"] <= 1.0
        assert row["benchmark_n"] == s.reference_n
        assert row["benchmark_mae_deg"] == pytest.approx(s.reference_mae_deg)
        assert math.isnan(row["mass_kg"])  # the paper's method learns no mass
        assert row["worker_max_rss_mib"] > 10 and row["attempts"] == 1
    single, a3 = summary
    assert single["duration_s"] == pytest.approx(3 * 20.0, abs=1.0)  # three 20 s drives
    assert single["estimator_restarts"] == 2  # time goes back between them
    assert a3["duration_s"] == pytest.approx(20.0, abs=0.5)
    assert 100.0 < a3["distance_m"] < 600.0  # ~10-20 m/s for 20 s


@pytest.mark.slow
def test_rerun_skips_what_is_done_and_redoes_what_changed(source_logs, tmp_path: Path) -> None:
    logs = copy_logs(source_logs, tmp_path / "in", ["a1", "a2"])
    out = tmp_path / "out"
    args = [str(tmp_path / "in"), "--out", str(out), "--config", str(CONFIG), "--jobs", "1"]
    assert batch(*args, "--quiet") == 0
    first = {d: read_record(record_path(out, d)) for d in ("a1", "a2")}
    drives = discover([tmp_path / "in"])
    p = plan(drives, out, str(CONFIG))
    assert not p.todo and [r.drive for r in p.done] == ["a1", "a2"]

    st = logs["a2"].stat()  # a2 re-recorded (new mtime): redone, a1 not
    os.utime(logs["a2"], ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    p = plan(drives, out, str(CONFIG))
    assert [j.spec.drive_id for j in p.todo] == ["a2"]
    records = list(run_batch(p, LocalPool(1)))
    finish(p, records)
    assert read_record(record_path(out, "a1")).started_at == first["a1"].started_at
    assert read_record(record_path(out, "a2")).fingerprint != first["a2"].fingerprint

    # a Parquet file without its record (killed between the two) is not done
    record_path(out, "a1").unlink()
    assert [j.spec.drive_id for j in plan(drives, out, str(CONFIG)).todo] == ["a1"]
    # and --force redoes everything
    assert len(plan(drives, out, str(CONFIG), force=True).todo) == 2


def test_a_failed_drive_is_retried_by_the_next_run(source_logs, tmp_path: Path) -> None:
    copy_logs(source_logs, tmp_path, ["a1"])
    manifest = tmp_path / "m.csv"
    manifest.write_text("drive,log\na1,a1.log\nlate,late.log\n")
    out = tmp_path / "out"
    args = [str(manifest), "--out", str(out), "--config", str(CONFIG), "--jobs", "1", "--quiet"]
    assert batch(*args) == 65  # late.log is not there yet: that drive failed, a1 is done
    assert read_record(record_path(out, "late")).state == "failed"
    first_a1 = read_record(record_path(out, "a1"))
    (tmp_path / "late.log").write_bytes(source_logs["a2"].read_bytes())
    drives = discover([manifest])
    assert [j.spec.drive_id for j in plan(drives, out, str(CONFIG)).todo] == ["late"]
    assert batch(*args) == 0
    assert read_record(record_path(out, "late")).state == "ok"
    assert read_record(record_path(out, "a1")) == first_a1


def test_a_killed_runs_temporary_file_never_counts_and_is_cleaned(source_logs, tmp_path) -> None:
    copy_logs(source_logs, tmp_path / "in", ["a1"])
    out = tmp_path / "out"
    target = parquet_path(out, "a1")
    target.parent.mkdir(parents=True)
    stale = temp_name(target).with_name(".a1.parquet.otherhost.4242.tmp")
    stale.write_bytes(b"PAR1 half a file")  # what a worker killed mid-drive leaves
    drives = discover([tmp_path / "in"])
    assert [j.spec.drive_id for j in plan(drives, out, str(CONFIG)).todo] == ["a1"]
    assert batch(str(tmp_path / "in"), "--out", str(out), "--config", str(CONFIG),
                 "--jobs", "1", "--quiet") == 0  # fmt: skip
    assert not stale.exists()
    rec = json.loads(record_path(out, "a1").read_text())
    assert rec["attempts"] == 2
    assert any("interrupted" in i for i in rec["issues"])
    assert list(target.parent.glob(".*.tmp")) == []


def test_progress_reports_drives_frames_per_second_and_eta(source_logs, tmp_path, capsys) -> None:
    copy_logs(source_logs, tmp_path / "in", ["a1", "a2"])
    out = tmp_path / "out"
    assert batch(str(tmp_path / "in"), "--out", str(out), "--config", str(CONFIG),
                 "--jobs", "2", "--progress") == 0  # fmt: skip
    err = capsys.readouterr().err
    assert "drive(s) to run on local process pool, 2 worker(s)" in err
    assert "batch: 2/2 drives (0 failed)" in err and "frames/s" in err and "ETA 0:00:00" in err
    assert "drives: 2 (ok 2, empty 0, failed 0; 0 already done, skipped)" in err
    assert batch(str(tmp_path / "in"), "--out", str(out), "--config", str(CONFIG)) == 0
    assert "0 drive(s) to run" in capsys.readouterr().err


def test_inputs_that_do_not_exist_exit_66(tmp_path: Path, capsys) -> None:
    assert batch(str(tmp_path / "missing"), "--out", str(tmp_path / "o")) == 66
    assert "no such file, directory or pattern" in capsys.readouterr().err
