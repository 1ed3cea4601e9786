"""Issue #12: the simulator's 8-speed automatic (BMW 330i, ZF 8HP), dual-clutch (Golf DSG7)
and CVT (Civic) cars on the project's DBC, through what a user runs: `gradientd
check-config` of the data-sheet config and of the calibrated one, `gradientd calibrate`
from that car's (shortened) calibration logs, `gradientd replay` of a simulated drive of
that car through the calibrated config (configs/sim-*.yaml, written by
scripts/sim-calibrate.sh CAR). The daemon's HIL test on vcan runs the same configs
(tests/hil/test_live_drive.py)."""

from __future__ import annotations

import contextlib
import csv
import io
from pathlib import Path

import numpy as np
import pytest

from gradientd.can.logs import write_drive_log
from gradientd.config import load_config
from gradientd.sim import build_drive

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
# car: (the data sheet config, the calibrated config, its number of forward gears, the
# bound on the replay's MAE in deg)
CARS = {
    "bmw_330i": ("sim-bmw330i-datasheet.yaml", "sim-bmw330i.yaml", 8, 0.45),
    "golf_dsg": ("sim-golf-dsg-datasheet.yaml", "sim-golf-dsg.yaml", 7, 0.45),
    # the driveline model has no CVT ratio (docs/real-cars.md, "Other gearboxes"): 0.60 measured
    "civic_cvt": ("sim-civic-cvt-datasheet.yaml", "sim-civic-cvt.yaml", 1, 0.8),
}
# A drive of each car it was not calibrated on (another seed); the bound of the stepped
# gearboxes is the paper's (#3: 0.45 deg), the robust method's country road is 0.23-0.33
REPLAY = ("country", 3, 120.0)


def _cli(*argv: str) -> tuple[int, str]:
    from gradientd.commands.cli import main

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(list(argv))
    return code, buf.getvalue()


@pytest.mark.parametrize("car", list(CARS))
def test_the_configs_pass_check_config(car: str) -> None:
    sheet, calibrated, gears, _ = CARS[car]
    for name in (sheet, calibrated):
        code, out = _cli("check-config", "--config", str(CONFIGS / name))
        assert code == 0, out
    cfg = load_config(CONFIGS / calibrated)
    assert cfg.vehicle.forward_gears == gears
    assert cfg.estimator.method == "robust" and cfg.vehicle.driveline is not None


@pytest.mark.slow
@pytest.mark.parametrize("car", list(CARS))
def test_calibrate_from_the_cars_logs(car: str, tmp_path: Path) -> None:
    sheet = CONFIGS / CARS[car][0]
    db = load_config(sheet).can.db
    logs = {}
    for kind, scenario, seconds in (
        ("coastdown", "cal_coastdown", 260.0),
        ("level", "cal_level_mixed", 150.0),
    ):
        logs[kind] = tmp_path / f"{scenario}.log"
        write_drive_log(build_drive(scenario, 0, seconds, car=car), db, logs[kind])
    out = tmp_path / "car.yaml"
    code, text = _cli(
        "calibrate", "--config", str(sheet), "--coastdown", str(logs["coastdown"]),
        "--level", str(logs["level"]), "--out", str(out),
    )  # fmt: skip
    assert code == 0, text
    assert "warning: no braking runs" in text  # none given here
    cfg = load_config(out)
    # the data sheet configs map the ESC accelerometer: calibrate recommends fusion
    # (scripts/sim-calibrate.sh asks for robust, the method configs/sim-*.yaml run)
    assert cfg.estimator.method == "fusion"
    assert cfg.vehicle.driveline is not None and cfg.vehicle.driveline.calibrated
    assert cfg.vehicle.coastdown_a_n != load_config(sheet).vehicle.coastdown_a_n  # fitted
    assert _cli("check-config", "--config", str(out))[0] == 0


@pytest.mark.slow
@pytest.mark.parametrize("car", list(CARS))
def test_replay_of_a_drive_of_the_car(car: str, tmp_path: Path) -> None:
    config = CONFIGS / CARS[car][1]
    scenario, seed, seconds = REPLAY
    drive = build_drive(scenario, seed, seconds, car=car)
    log = tmp_path / "drive.log"
    write_drive_log(drive, load_config(config).can.db, log)
    out = tmp_path / "drive.csv"
    code, text = _cli("replay", str(log), "--config", str(config), "--out", str(out))
    assert code == 0, text
    with out.open() as f:
        rows = [r for r in csv.DictReader(f) if r["valid"] in ("1", "true", "True")]
    assert len(rows) > 0.5 * seconds / 0.02 * 0.5  # valid half the time at least
    t = np.array([float(r["t_s"]) for r in rows])
    grade = np.array([float(r["grade_deg"]) for r in rows])
    mae = float(np.mean(np.abs(grade - np.interp(t, drive.truth.t_s, drive.truth.grade_deg))))
    print(f"{car}: replay MAE {mae:.3f} deg over {len(rows)} valid rows")
    assert mae <= CARS[car][3], mae
