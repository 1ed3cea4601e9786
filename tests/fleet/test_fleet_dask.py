"""gradientd batch on Dask distributed: a real LocalCluster of two worker processes.

The same fault manifest as the local pool's test (corrupt, empty, another car's and a
missing log, and a worker SIGKILLed mid-drive: Dask reschedules that drive on a live
worker): every clean drive's output equals the clean run's, each fault is reported.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from fleetkit import check_fault_run, fault_manifest

from gradientd.commands.cli import main

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these


def test_faults_on_a_dask_local_cluster(source_logs, clean_run, tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    manifest, killer = fault_manifest(source_logs, tmp_path / "in", out)
    killer.start()
    code = main(["batch", str(manifest), "--out", str(out), "--jobs", "2", "--scheduler"])
    killer.join(10)
    assert killer.error is None, repr(killer.error)
    assert killer.mid_drive
    err = capsys.readouterr().err
    assert "on dask distributed at LocalCluster, 2 worker(s)" in err
    check_fault_run(out, clean_run, killer.killed_pid, code, err)
