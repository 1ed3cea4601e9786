"""The shipped real-car configs (issue #12 item 5), each on a simulated drive of a car of
its kind, encoded through the car's opendbc DBC with the car's counters and checksums
(gradientd.can.encode) and replayed with `gradientd replay`'s library function in strict
integrity:

- the config loads; the replay rejects no frame and is as accurate as the same drive on
  gradientd's own DBC with the same vehicle values (within 0.05 deg mean |error|);
- one corrupted frame (a payload bit flipped under its checksum, or, where the DBC's
  checksum algorithm is unpublished, a broken counter) is rejected, counted, and its
  sample is not used, and that costs at most the frames held when it came;
- switched off: the same frames with gradientd's own checksum scheme (or with counters
  that do not count) are all rejected, and no estimate is valid.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import pytest

from gradientd.can.codec import MessagePacker
from gradientd.can.encode import encode_drive, protections
from gradientd.can.integrity import Protection, ProtectionSpec, SchemeError
from gradientd.can.logs import read_frames, write_drive_log
from gradientd.replay import replay
from gradientd.samples import Signal
from gradientd.sim import build_drive

from . import cars
from .helpers import CONFIGS, load_config, own_dbc_config, replay_scored, write_both

MAE_MARGIN_DEG = 0.05  # issue #12: within 0.05 deg MAE of the same drive on gradientd's DBC
DRIVE_S = 90.0


@dataclasses.dataclass(frozen=True)
class Car:
    config: str
    sim_car: Any  # a gradientd.sim car name or CarSpec
    speed_message: str  # the message corrupted in one frame (where it carries vehicle_speed,
    # its speed raised; else its counter broken)
    checksum: bool  # that message's checksum is checked (else its counter only)
    packer: str = "gradientd"  # who writes the frames: gradientd.can.encode, or "opendbc"'s
    # own packer (tests/realcars/opendbc_pack.py: opendbc's counters and checksums)


CARS = {
    "vw-golf-mk7-dsg": Car("vw-golf-mk7-dsg.yaml", "golf_dsg", "ESP_21", True),
    "hyundai-sonata-lf-6at": Car("hyundai-sonata-lf-6at.yaml", cars.SONATA_6AT, "WHL_SPD11", True),
    "bmw-335i-e90-6hp": Car("bmw-335i-e90-6hp.yaml", cars.BMW_335I_6HP, "Speed", False),
    "audi-a4-b9-8hp": Car("audi-a4-b9-8hp.yaml", cars.AUDI_A4_8HP, "ESP_01", False),
    # issue #26: on generated opendbc DBCs, the frames packed by opendbc itself
    "honda-civic-2016-cvt": Car(
        "honda-civic-2016-cvt.yaml", "civic_cvt", "WHEEL_SPEEDS", True, "opendbc"
    ),
    "toyota-rav4-2017-u760e": Car(
        "toyota-rav4-2017-u760e.yaml", cars.RAV4_U760E, "SPEED", True, "opendbc"
    ),
    "toyota-rav4-2017-u760e-ref": Car(
        "toyota-rav4-2017-u760e-ref.yaml", cars.RAV4_U760E, "VSC1S03", True, "opendbc"
    ),
    "ram-1500-dt-8hp": Car("ram-1500-dt-8hp.yaml", cars.RAM_1500_8HP, "ESP_8", True, "opendbc"),
    "subaru-outback-2015-cvt": Car(
        "subaru-outback-2015-cvt.yaml", cars.OUTBACK_CVT, "Transmission", False, "opendbc"
    ),
}


@dataclasses.dataclass
class Run:
    car: Car
    config: Any
    own: Any
    drive: Any
    real_log: Path
    own_log: Path
    tmp: Path
    _clean: Any = None

    def clean(self) -> Any:
        """The strict replay of the uncorrupted real-car log (once)."""
        if self._clean is None:
            self._clean = replay([self.real_log], self.config)
        return self._clean


@pytest.fixture(scope="module", params=list(CARS))
def run(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Run:
    car = CARS[request.param]
    path = CONFIGS / car.config
    config, own = load_config(path), own_dbc_config(path)
    drive = build_drive("country", 1, DRIVE_S, car=car.sim_car)
    tmp = tmp_path_factory.mktemp(request.param)
    real_log, own_log = write_both(drive, config, own, tmp, packer=car.packer)
    return Run(car, config, own, drive, real_log, own_log, tmp)


@pytest.mark.slow
def test_strict_replay_as_accurate_as_on_gradientds_dbc(run: Run) -> None:
    own_summary, own_mae, own_n = replay_scored(run.own_log, run.own, run.drive.truth)
    summary, mae, n = replay_scored(run.real_log, run.config, run.drive.truth)
    assert summary.integrity == "strict"
    assert summary.frames_rejected == 0, summary.format()
    assert summary.frames_used > 0.99 * summary.log_stats.passed
    # every mapped message arrived and was used (none silently left out of the log)
    assert set(summary.protection) == set(run.config.signals.messages)
    assert n > 0.5 * summary.estimates and own_n > 0.5 * own_summary.estimates
    assert math.isfinite(mae) and math.isfinite(own_mae)
    assert mae <= own_mae + MAE_MARGIN_DEG, (mae, own_mae)


def _corrupt(run: Run, index: int) -> tuple[Path, float]:
    """The real log with frame `index` of the speed message corrupted: its speed raised to
    about 200 km/h, the checksum (or counter) left as it was: its sample must not be used."""
    db = run.config.can.db
    message = db.get_message_by_name(run.car.speed_message)
    src = run.config.signals.messages[run.car.speed_message].sources[0]
    prot = protections(run.config)[message.name]
    assert prot is not None
    lines = run.real_log.read_text().splitlines(keepends=True)
    label = f"{message.frame_id:08X}#" if message.is_extended_frame else f"{message.frame_id:03X}#"
    hits = [i for i, line in enumerate(lines) if f" {label}" in line]
    i = hits[index]
    head, data_hex = lines[i].rstrip("\n").split("#")
    data = bytes.fromhex(data_hex)
    packer = MessagePacker(message, None)  # no integrity: keep counter and checksum bytes
    le, be = int.from_bytes(data, "little"), int.from_bytes(data, "big")
    values = {s.name: packer.codecs[s.name].physical(packer.codecs[s.name].field.extract(le, be))
              for s in message.signals}  # fmt: skip
    fast_mps = 55.0 if src.signal is Signal.VEHICLE_SPEED else 0.0
    for name in src.dbc_signals if fast_mps else ():
        values[name] = (fast_mps - src.offset) / src.scale
    if run.car.checksum:
        bad = packer.pack(values)  # the old checksum over a new payload
    else:
        assert prot.counter is not None
        bad = prot.counter.insert(packer.pack(values), (prot.counter_of(data) + 5) % prot.modulus)
    assert bad != data
    lines[i] = f"{head}#{bad.hex().upper()}\n"
    out = run.tmp / "corrupt.log"
    out.write_text("".join(lines))
    return out, fast_mps


@pytest.mark.slow
def test_corrupted_frame_is_rejected_counted_and_not_used(run: Run) -> None:
    log, fast_mps = _corrupt(run, 2000)
    speeds: list[float] = []
    summary = replay([log], run.config, on_estimate=lambda e, *_: speeds.append(e.speed_mps))
    reason = "bad_checksum" if run.car.checksum else "bad_counter"
    assert summary.rejects[(run.car.speed_message, reason)] == 1, summary.format()
    assert f"{run.car.speed_message} {reason}: 1" in summary.format()
    if fast_mps:
        assert max(speeds) < 0.6 * fast_mps  # the corrupted speed never reached the estimator
    # all that is lost: that frame (a bad checksum is a lost frame for the counter), and
    # after a broken counter the frames held when it came (in_doubt: one stray frame is no
    # second sender; gradientd.can.sequence)
    assert summary.rejects[(run.car.speed_message, "second_sender")] == 0
    assert summary.frames_rejected <= (1 if run.car.checksum else 4), summary.format()
    clean = run.clean()
    assert clean.frames_rejected == 0
    assert clean.frames_used - summary.frames_used == summary.frames_rejected


def _other_scheme(spec: ProtectionSpec, message: Any) -> Protection:
    """The same counter and checksum fields filled by another scheme that fits them."""
    for other in ("gradientd", "hyundai_nibble", "xor"):
        if other != spec.scheme:
            try:
                return Protection(dataclasses.replace(spec, scheme=other, options={}), message)
            except SchemeError:
                continue
    raise AssertionError(f"no other scheme fits {message.name}")


@pytest.mark.slow
def test_switched_off_integrity_rejects_every_frame(run: Run) -> None:
    """The same frames without the car's scheme: gradientd's own checksum in place of the
    manufacturer's, or (counter-only cars) counters that never count."""
    encoded = encode_drive(run.drive, run.config.signals)
    log = run.tmp / "wrong-scheme.log"
    speed = run.car.speed_message
    prots: dict[str, Any] = protections(run.config)
    if run.car.checksum:
        message = run.config.can.db.get_message_by_name(speed)
        prots[speed] = _other_scheme(run.config.can.protections[speed], message)
    else:
        prots[speed] = None
    write_drive_log(encoded, run.config.can.db, log, protections=prots)
    summary = replay([log], run.config)
    used = summary.frames_used
    # no valid estimate; none at all where the message carries the speed (a corrupted gear
    # message gives estimates, all INPUT_MISSING), but for a frame that passes a wrong 4-bit
    # checksum by chance (1 in 16) and continues the sequence as after lost frames
    carries_speed = any(
        s.signal is Signal.VEHICLE_SPEED for s in run.config.signals.messages[speed].sources
    )
    assert summary.valid_estimates == 0, summary.format()
    assert summary.estimates <= 20 or not carries_speed, summary.format()
    rejected = sum(n for (m, _), n in summary.rejects.items() if m == speed)
    frames = sum(1 for f in read_frames(log) if f[1] == run.config.signals.messages[speed].frame_id)
    # all but a few: a wrong checksum matches the right one by chance 1 in 2**bits (a gear
    # message whose counter never counts: rejected as duplicates or held unconfirmed after
    # each gap, and never used: every estimate misses its gear)
    if carries_speed:
        assert rejected >= 0.85 * frames, summary.format()
    else:
        assert summary.status_counts == {"INPUT_MISSING": summary.estimates}, summary.format()
    assert used < summary.log_stats.passed


def test_vw_checksums_agree_with_opendbcs_own(tmp_path: Path) -> None:
    """An outside check of the MQB encoding: opendbc's own CRC (opendbc.car.volkswagen)
    computes the same checksum byte for every protected frame of the log."""
    mqbcan = pytest.importorskip("opendbc.car.volkswagen.mqbcan")
    config = load_config(CONFIGS / "vw-golf-mk7-dsg.yaml")
    drive = build_drive("country", 1, 20.0, car="golf_dsg")
    log = tmp_path / "golf.log"
    from gradientd.can.encode import write_config_log

    write_config_log(drive, config, log)
    ids = {config.can.db.get_message_by_name(n).frame_id for n in config.can.protections}
    checked = 0
    for _, frame_id, _, data in read_frames(log):
        if frame_id in ids:
            assert data[0] == mqbcan.volkswagen_mqb_meb_checksum(frame_id, None, bytearray(data))
            checked += 1
    assert checked > 1000
