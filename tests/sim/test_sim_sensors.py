"""CAN traces of the simulator: DBC agreement, lossless encoding, timing, determinism."""

from pathlib import Path

import cantools
import numpy as np
import pytest

from gradientd.sim import build_drive
from gradientd.sim.sensors import MESSAGES

DBC = Path(__file__).resolve().parents[2] / "dbc" / "gradientd.dbc"


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(DBC), strict=True)


@pytest.fixture(scope="module")
def drive():
    return build_drive("urban", seed=3, duration_s=40.0)


def test_message_specs_match_the_dbc(db):
    for name, spec in MESSAGES.items():
        msg = db.get_message_by_name(name)
        assert msg.cycle_time == round(spec.period_s * 1000)
        for sig_name, s in spec.signals.items():
            sig = msg.get_signal_by_name(sig_name)
            assert sig.scale == s.scale and sig.offset == 0
            assert sig.minimum == s.minimum and sig.maximum == s.maximum


def test_every_value_survives_encoding_through_the_dbc(db, drive):
    for name, trace in drive.messages.items():
        msg = db.get_message_by_name(name)
        other = [s.name for s in msg.signals if s.name not in trace.signals]
        for i in range(0, len(trace), 7):
            values = {k: float(v[i]) for k, v in trace.signals.items()}
            values.update(dict.fromkeys(other, 0))
            decoded = msg.decode(msg.encode(values, strict=True), decode_choices=False)
            for k, v in trace.signals.items():
                assert decoded[k] == v[i], (name, k, v[i], decoded[k])


def test_each_message_has_its_own_period_with_jitter(drive):
    for name, trace in drive.messages.items():
        dt = np.diff(trace.t_s)
        assert np.all(dt > 0)
        period = MESSAGES[name].period_s
        assert abs(np.median(dt) - period) < 0.05 * period
        assert dt.std() > 1e-5  # jittered, not a perfect clock


def test_wheel_speeds_are_quantised_and_differ_per_wheel(drive):
    ws = drive.messages["WHEEL_SPEEDS"].signals
    fl, rr = ws["WheelSpeedFL"], ws["WheelSpeedRR"]
    assert np.allclose(np.round(fl / 0.01) * 0.01, fl)
    moving = fl > 20
    assert moving.sum() > 100
    assert abs(np.mean(fl[moving] - rr[moving])) > 0.01


def test_same_seed_same_drive_other_seed_other_drive():
    a = build_drive("motorway", seed=5, duration_s=20.0)
    b = build_drive("motorway", seed=5, duration_s=20.0)
    c = build_drive("motorway", seed=6, duration_s=20.0)
    for name in a.messages:
        assert np.array_equal(a.messages[name].t_s, b.messages[name].t_s)
        for k in a.messages[name].signals:
            assert np.array_equal(a.messages[name].signals[k], b.messages[name].signals[k])
    assert not np.array_equal(a.messages["ENGINE_DATA"].t_s, c.messages["ENGINE_DATA"].t_s)


def test_inclinometer_feels_acceleration_and_gradient(drive):
    inc = drive.messages["INCLINOMETER"]
    tr = drive.truth
    accel = np.interp(inc.t_s, tr.t_s, tr.accel_mps2)
    grade = np.interp(inc.t_s, tr.t_s, tr.grade_deg)
    err = inc.signals["InclinationAngle"] - grade
    # the error follows the car's acceleration (about 5.8 deg per m/s^2 plus pitch)
    slope = np.polyfit(accel, err, 1)[0]
    assert 5.0 < slope < 9.0


def test_dropouts_remove_frames():
    import dataclasses

    from gradientd.sim.scenarios import SCENARIOS

    sens = dataclasses.replace(SCENARIOS["motorway"].sensors, dropout_rate=0.05, dropout_bursts=3)
    a = build_drive("motorway", seed=1, duration_s=20.0)
    b = build_drive("motorway", seed=1, duration_s=20.0, sensors=sens)
    n_a = sum(len(m) for m in a.messages.values())
    n_b = sum(len(m) for m in b.messages.values())
    assert n_b < 0.96 * n_a
