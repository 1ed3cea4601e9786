"""The XKR's existing scenarios must not change when the simulator grows.

The accuracy tables of docs/accuracy.md are computed from these drives, so new cars and sensors draw
from their own random streams and leave every existing message, time and truth array as it
was. This test pins a digest of a few drives taken before the new models were added: the
messages and signals that existed then (new messages and signals are ignored) and the truth
arrays that existed then. Values are hashed as integers: DBC signals as their raw value
(value / scale), times in nanoseconds, truth arrays in micro-units, so that a last-bit
difference in a libm or numpy version does not read as a change while any real one does.
"""

import hashlib

import numpy as np
import pytest

from gradientd.sim import build_drive
from gradientd.sim.sensors import MESSAGES

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these

# what existed before issue #12/#13/#16's simulator work
OLD_SIGNALS = {
    "ENGINE_DATA": ("EngineTorque", "EngineSpeed", "AccelPedalPosition"),
    "WHEEL_SPEEDS": ("WheelSpeedFL", "WheelSpeedFR", "WheelSpeedRL", "WheelSpeedRR"),
    "TRANSMISSION_DATA": ("GearPosition", "TurbineSpeed", "TcSlip"),
    "BRAKE_DATA": ("BrakePressure", "BrakeSwitch"),
    "INCLINOMETER": ("InclinationAngle", "InclinometerValid"),
}
OLD_TRUTH = (
    "t_s",
    "speed_mps",
    "accel_mps2",
    "grade_deg",
    "elevation_m",
    "distance_m",
    "mass_kg",
    "gear",
    "brake_force_n",
    "engine_torque_nm",
    "wheel_torque_nm",
    "wind_mps",
    "pedal",
    "brake_bar",
    "engine_speed_rpm",
    "turbine_speed_rpm",
    "lockup",
    "pitch_deg",
    "ecu_side_torque_nm",
    "gear_engaged",
)

# (scenario, seed, seconds) -> sha256 of the drive, taken on the simulator before the change
PINNED = {
    ("a_road", 0, 60.0): ("a7b4de84950b79f04a8f90077770f1b55ff22e1a31c16f3c157918136afc4906"),
    ("a_road_dropouts", 1, 60.0): (
        "92d216a862c2c13fd7b8f625d3f3adc46b1d871e349c50915b272491bd3b04a6"
    ),
    ("cal_coastdown", 0, 100.0): (
        "9cd943400a0afe10d3aaf2abad574cc7565a4a97a56c2ef86d29cc34cc2a351c"
    ),
    ("cal_mixed_urban", 2, 40.0): (
        "7407cba9f5ca2b573e4d972fc8a7f17aa011aa52221ffd4a4a5b954f6202b795"
    ),
    ("dual_carriageway_acc", 4, 30.0): (
        "a25e8fb253b82c96bb92d4321ce0c6c507913692a201f1ace05fd5046f44810b"
    ),
    ("long_mixed", 0, 30.0): ("d464a3ec87058b1197b51f55f0221ffb940c7dbad9c01af6bce1e6d1e1ecb398"),
    ("mass_change", 0, 400.0): ("3c29190463f6a6398b047367796deca8c50c456d1f2fb5e15179a1c3ffa507c4"),
    ("motorway", 5, 20.0): ("27f3e6320bda4be0ff3661bb5c5ae4832ed2fbd97d76d21c085f0a868b313d7d"),
    ("torque_plus5", 1, 30.0): ("d33ddf8dc1af137148325e652dd07e30fc9fad5d1cf0c6d2856731b9ef122101"),
    ("urban", 3, 40.0): ("a1c3ded71f8c9ec1dcbea8e289eb07fcb504b07264c79a94aa932b6faa27dd63"),
}


def drive_digest(name: str, seed: int, seconds: float) -> str:
    d = build_drive(name, seed, seconds)
    h = hashlib.sha256()
    for msg, signals in OLD_SIGNALS.items():
        if msg not in d.messages:
            h.update(f"{msg}: absent".encode())
            continue
        trace = d.messages[msg]
        h.update(msg.encode())
        h.update(np.round(trace.t_s * 1e9).astype(np.int64).tobytes())
        for sig in signals:
            scale = MESSAGES[msg].signals[sig].scale
            h.update(sig.encode())
            h.update(np.round(trace.signals[sig] / scale).astype(np.int64).tobytes())
    cols = d.truth.columns()
    for col in OLD_TRUTH:
        h.update(col.encode())
        h.update(np.round(np.asarray(cols[col], dtype=float) * 1e6).astype(np.int64).tobytes())
    return h.hexdigest()


@pytest.mark.parametrize("key", sorted(PINNED))
def test_existing_drives_are_bit_identical(key):
    assert drive_digest(*key) == PINNED[key], (
        f"{key} changed: the XKR drives must stay as they were"
    )
