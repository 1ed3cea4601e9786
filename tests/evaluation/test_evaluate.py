"""Scores of the evaluation suite: metric definitions on known errors, and one short run."""

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from gradientd.evaluation.suite import (
    Score,
    format_table,
    longest_run_s,
    paper_check,
    score_result,
    to_json,
)

ROOT = Path(__file__).resolve().parents[2]


def _fake(t, grade_true, speed, est, valid, accel_flat=None):
    truth = SimpleNamespace(
        t_s=t, grade_deg=grade_true, speed_mps=speed, accel_mps2=np.zeros_like(t)
    )
    drive = SimpleNamespace(truth=truth, duration_s=float(t[-1]))
    result = SimpleNamespace(
        t_s=t,
        grade_deg=est,
        valid=valid,
        accel_flat_mps2=accel_flat if accel_flat is not None else np.zeros_like(t),
    )
    return drive, result


def test_longest_run_counts_consecutive_bad_rows_and_breaks_on_gaps():
    t = np.arange(0, 10, 0.02)
    bad = np.zeros(t.size, bool)
    bad[100:150] = True  # 1.0 s
    bad[300:420] = True  # 2.4 s
    assert math.isclose(longest_run_s(t, bad), 2.4, abs_tol=1e-9)
    assert longest_run_s(t, np.zeros(t.size, bool)) == 0.0
    # a gap in time (invalid rows removed) ends a stretch
    keep = np.ones(t.size, bool)
    keep[360] = False
    keep[361:380] = False
    assert longest_run_s(t[keep], bad[keep]) < 2.4


def test_scores_on_a_known_error():
    t = np.arange(0.0, 100.0, 0.02)
    true = np.where(t < 50, 0.0, 2.0)
    speed = np.where(t < 10, 5.0, 20.0)  # below the 8 m/s gate for the first 10 s
    err = np.where((t > 70) & (t < 73), 1.5, 0.2)  # 3 s of a large error
    valid = speed >= 8.0
    valid[(t > 80) & (t < 85)] = False  # 5 s without an estimate at speed
    drive, result = _fake(t, true, speed, true + err, valid)
    s, _ = score_result("x", drive, result, 8.0)
    e = err[valid]
    assert math.isclose(s.mae_deg, np.mean(np.abs(e)), rel_tol=1e-12)
    assert math.isclose(s.rmse_deg, math.sqrt(np.mean(e**2)), rel_tol=1e-12)
    assert math.isclose(s.max_err_deg, 1.5)
    assert math.isclose(s.within_1deg_pct, 100 * np.mean(np.abs(e) <= 1))
    assert math.isclose(s.within_05deg_pct, s.within_1deg_pct)
    assert math.isclose(s.coverage_pct, 100 * 85 / 90, rel_tol=1e-3)
    assert 2.9 < s.recovery_s < 3.1
    assert s.n_valid == int(valid.sum())


def test_truth_is_interpolated_onto_estimate_times():
    t_truth = np.arange(0.0, 10.0, 0.01)
    grade = t_truth * 0.1  # a ramp
    truth = SimpleNamespace(
        t_s=t_truth,
        grade_deg=grade,
        speed_mps=np.full(t_truth.size, 20.0),
        accel_mps2=np.zeros_like(t_truth),
    )
    drive = SimpleNamespace(truth=truth, duration_s=10.0)
    t_est = np.arange(0.005, 9.9, 0.02)  # between truth samples
    result = SimpleNamespace(
        t_s=t_est,
        grade_deg=t_est * 0.1,
        valid=np.ones(t_est.size, bool),
        accel_flat_mps2=np.zeros(t_est.size),
    )
    s, _ = score_result("ramp", drive, result, 8.0)
    assert s.mae_deg < 1e-9


def test_table_json_and_paper_check_report_misses():
    good = Score("motorway", 300, 1000, 0.2, 0.3, 1.2, 0.25, 0.05, 99.0, 90.0, 97.0, 1.0, 0.04, 1)
    bad = Score("a_road", 300, 1000, 0.6, 0.7, 3.0, 0.4, 0.5, 80.0, 50.0, 90.0, 4.0, 0.1, 1)
    table = format_table([good, bad])
    assert table.count("\n") == 3 and "| a_road | 0.60 |" in table
    lines = paper_check([good, bad])
    assert lines[0] == "motorway: meets the paper's figures"
    assert "MAE 0.60 > 0.45" in lines[1] and "recovery 4.0 s > 2 s" in lines[1]
    js = to_json([good, bad], {"seed": 0})
    assert '"meets_paper": true' in js and '"meets_paper": false' in js


@pytest.mark.slow
def test_a_short_scenario_end_to_end(tmp_path):
    pytest.importorskip("matplotlib")
    from gradientd.config import load_config
    from gradientd.evaluation.suite import plot_run, run_scenario

    cfg = load_config(ROOT / "configs" / "jaguar-xkr.yaml")
    run = run_scenario("motorway", cfg, seed=0, duration_s=40.0, with_benchmark=False)
    s = run.score
    assert s.n_valid > 500
    assert 0.0 < s.mae_deg < 2.0 and 0 < s.coverage_pct <= 100
    assert run.true_grade_deg.shape == np.asarray(run.result.t_s).shape
    plot_run(run, tmp_path / "m.png")
    assert (tmp_path / "m.png").stat().st_size > 10000


def test_evaluate_command_json(capsys):
    import json

    from gradientd.commands.cli import main

    cfg = str(ROOT / "configs" / "jaguar-xkr.yaml")
    argv = ["evaluate", "--config", cfg, "--scenario", "dual_carriageway_acc"]
    rc = main([*argv, "--duration", "20", "--json", "--batch", "--no-benchmark"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    row = out["scenarios"][0]
    assert row["scenario"] == "dual_carriageway_acc" and out["path"] == "batch"
    assert row["n_valid"] > 500 and row["meets_paper"] in (True, False)
    assert row["bench_mae_deg"] is None  # --no-benchmark


def test_default_config_is_the_calibrated_one_and_loads():
    from gradientd.commands.evaluate import CALIBRATED
    from gradientd.config import load_config

    cfg = load_config(CALIBRATED)
    base = load_config(ROOT / "configs" / "jaguar-xkr.yaml")
    assert cfg.vehicle.eta_mps2 != base.vehicle.eta_mps2  # fitted, not the representative
    assert "calibrated with gradientd calibrate" in CALIBRATED.read_text()
