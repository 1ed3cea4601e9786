"""The fault matrix through CAN frames (issue #25 item 4): the fault is in the frames,
with counters and checksums the decoder accepts; replay's CSV is read with or without
the columns issue #25 adds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gradientd.can.codec import FrameDecoder
from gradientd.can.encode import logical_series
from gradientd.can.logs import read_frames
from gradientd.config import load_config
from gradientd.evaluation.fault_can import _faulted_series, read_replay_csv, write_faulted_log
from gradientd.evaluation.fault_matrix import DriveSpec
from gradientd.samples import Signal

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these

ROOT = Path(__file__).resolve().parents[2]
DRIVE = DriveSpec("a_road", duration_s=40.0)


def test_the_can_path_carries_the_fault_in_its_frames(tmp_path) -> None:
    config = load_config(ROOT / "configs" / "sim-xkr-fusion.yaml")
    drive = DRIVE.build()

    series = _faulted_series(logical_series(drive), "brake_stuck_15bar", DRIVE.label, 15.0,
                             25.0, config)  # fmt: skip
    log = tmp_path / "f.log"
    write_faulted_log(drive, config, series, log, accel=False)
    decoder = FrameDecoder(config.can.db, config.signals, can_settings=config.can)
    got = [s for t, fid, ext, data in read_frames(log) for s in decoder.decode(fid, data, t, ext)]
    brake = [s for s in got if s.signal is Signal.BRAKE_PRESSURE]
    assert not any(s.signal is Signal.LONGITUDINAL_ACCEL for s in got)
    assert all(s.value == 15.0 for s in brake if 15.0 <= s.t_s < 25.0)
    assert any(s.value != 15.0 for s in brake if s.t_s < 15.0)
    assert sum(decoder.rejects.values()) == 0  # counters and checksums right


def test_replay_csv_is_read_with_and_without_the_new_columns(tmp_path) -> None:
    p = tmp_path / "a.csv"
    p.write_text("t_s,grade_deg,valid,status,speed_mps\n1.0,2.5,1,VALID,10\n"
                 "1.1,0.0,0,IMPLAUSIBLE_INPUT,10\n")  # fmt: skip
    r = read_replay_csv(p)
    assert list(r.valid) == [True, False] and list(r.suspect) == ["", ""]
    assert np.isnan(r.std_deg).all()
    p.write_text("t_s,grade_deg,valid,status,suspect,grade_std_deg\n"
                 "1.0,0.0,0,IMPLAUSIBLE_INPUT,longitudinal_accel,0.3\n")  # fmt: skip
    r = read_replay_csv(p)
    assert list(r.suspect) == ["longitudinal_accel"] and r.std_deg[0] == 0.3


def test_replay_of_the_faulted_log_scores_as_the_samples_do(tmp_path) -> None:
    from gradientd.evaluation.fault_can import run_can
    from gradientd.evaluation.fault_matrix import ConfigSpec, run_unit

    path = ROOT / "configs" / "sim-xkr-calibrated.yaml"
    config = load_config(path)
    spec = ConfigSpec("xkr-cal", "configs/sim-xkr-calibrated.yaml", True)
    drive = DRIVE.build()
    (can,) = run_can(DRIVE, spec, config, path, "mangan2007", ["brake_stuck_15bar"], tmp_path)
    (direct,) = run_unit(DRIVE, spec, config, ["mangan2007"], ["brake_stuck_15bar"], drive=drive)
    assert can.path == "can" and direct.path == "samples"
    assert direct.wrong_valid > 100  # today's paper method believes the stuck brake
    assert abs(can.wrong_valid - direct.wrong_valid) <= 0.05 * direct.wrong_valid
    assert abs(can.max_wrong_deg - direct.max_wrong_deg) < 0.5
