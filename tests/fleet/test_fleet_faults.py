"""Faults in a batch: a corrupt log, an empty log, another car's log, a missing log and a
worker killed mid-drive each end with that drive reported, and every other drive's output
complete and the same as in a clean run (local process pool here; Dask in test_fleet_dask)."""

from __future__ import annotations

from pathlib import Path

import pytest
from fleetkit import check_fault_run, fault_manifest

from gradientd.commands.cli import main
from gradientd.fleet.records import read_record
from gradientd.fleet.worker import parquet_path, record_path

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these


def test_faults_on_the_local_pool(source_logs, clean_run, tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    manifest, killer = fault_manifest(source_logs, tmp_path / "in", out)
    killer.start()
    code = main(["batch", str(manifest), "--out", str(out), "--jobs", "2"])
    killer.join(10)
    assert killer.error is None, repr(killer.error)
    assert killer.mid_drive
    check_fault_run(out, clean_run, killer.killed_pid, code, capsys.readouterr().err)


def test_without_the_retry_a_killed_drive_is_reported_failed(source_logs, tmp_path) -> None:
    """--max-attempts 1: the drive whose worker died is failed at once, the rest go on."""
    out = tmp_path / "out"
    manifest, killer = fault_manifest(source_logs, tmp_path / "in", out)
    killer.start()
    code = main(["batch", str(manifest), "--out", str(out), "--jobs", "1", "--quiet",
                 "--max-attempts", "1"])  # fmt: skip
    killer.join(10)
    assert killer.mid_drive
    assert code == 65
    assert killer.killed_pid is not None
    rec = read_record(record_path(out, "k1"))
    assert rec.state == "failed" and "worker died" in rec.error
    assert not parquet_path(out, "k1").exists()
    for d in ("a1", "a2", "u1"):
        assert read_record(record_path(out, d)).state == "ok"
