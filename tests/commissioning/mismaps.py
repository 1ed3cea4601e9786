"""Deliberately mis-mapped configs of a real car, and the recording they are checked on.

A `Mismap` starts from a shipped real-car config: `bus` edits it into the config that is
right for the bus the test records (by default the shipped one; e.g. a gear signal that
counts from 0), a simulated drive of a car of its kind is encoded through that config
(its DBC, its counters and checksums: gradientd.can.encode), and `fault` edits the right
config into the wrong one (`dbc`: the wrong config's own copy of the DBC, e.g. with a
placeholder range). `check-config --log` on the wrong config must name the fault
(`expect`: the check and words of its line) and its `--write-config` output must replay
the recording within 0.05 deg of the right config.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from gradientd.commissioning.findings import DELETE, Edit
from gradientd.commissioning.rewrite import apply_edit
from gradientd.config import parse_config
from gradientd.replay import replay
from tests.realcars import cars

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"
DRIVE_S = 90.0
SEED = 1
MAE_LIMIT_DEG = 0.05  # issue #26: the corrected config replays within 0.05 deg of the right one

SONATA = ("hyundai-sonata-lf-6at.yaml", "hyundai_kia_generic.dbc")
RPM_TO_MPS = 2.0 * math.pi * 0.334 / 60.0  # the Sonata's wheel rpm -> m/s (0.334 m tyre)


def opendbc_text(name: str) -> str:
    import opendbc

    return (Path(opendbc.__file__).parent / "dbc" / name).read_text(encoding="utf-8",
                                                                    errors="replace")  # fmt: skip


def _message_id(text: str, message: str) -> str:
    m = re.search(rf"^BO_ (\d+) {re.escape(message)}\s*:", text, re.M)
    assert m, message
    return m.group(1)


def set_signal(message: str, signal: str, **what: str) -> Callable[[str], str]:
    """A DBC edit of one signal's line: factor=(scale,offset) text, range=[lo|hi], unit."""

    def edit(text: str) -> str:
        start = re.search(rf"^BO_ \d+ {re.escape(message)}\s*:.*$", text, re.M)
        assert start, message
        end = text.find("\n\n", start.end())
        block = text[start.end() : end]
        pat = re.compile(rf"^(\s*SG_ {re.escape(signal)} : [^(]*)\(([^)]*)\) \[([^\]]*)\] "
                         r'"([^"]*)"', re.M)  # fmt: skip
        m = pat.search(block)
        assert m, signal
        new = (f"{m.group(1)}({what.get('factor', m.group(2))}) [{what.get('range', m.group(3))}]"
               f' "{what.get("unit", m.group(4))}"')  # fmt: skip
        block = block[: m.start()] + new + block[m.end() :]
        return text[: start.end()] + block + text[end:]

    return edit


def rename_signal(message: str, old: str, new: str) -> Callable[[str], str]:
    """A DBC edit: one signal of one message renamed, everywhere the DBC names it."""

    def edit(text: str) -> str:
        ident = _message_id(text, message)
        start = re.search(rf"^BO_ {ident} {re.escape(message)}\s*:.*$", text, re.M)
        assert start
        end = text.find("\n\n", start.end())
        block = re.sub(rf"(SG_ ){re.escape(old)}( :)", rf"\g<1>{new}\g<2>",
                       text[start.end() : end])  # fmt: skip
        text = text[: start.end()] + block + text[end:]
        return re.sub(rf"(SG_ {ident} ){re.escape(old)}\b", rf"\g<1>{new}", text)

    return edit


@dataclass(frozen=True)
class Mismap:
    name: str
    fault: tuple[Edit, ...]  # right config -> wrong config
    expect: tuple[str, str]  # (check, words of the finding's line)
    bus: tuple[Edit, ...] = ()  # shipped config -> the right config for the recorded bus
    dbc: Callable[[str], str] | None = None  # the wrong config's DBC (from the bus's)
    base: tuple[str, str] = SONATA

    @property
    def car(self) -> Any:
        return cars.SONATA_6AT


S = ("signals",)
# the accelerometer's faults with the method that uses it (the force balance + ESC
# accelerometer, issue #13); mangan2007 (the shipped config's) ignores it
FUSION = (Edit(("estimator", "method"), "fusion"),)
GEAR_FROM_0 = {0: 1, 1: 2, 2: 3, 3: 4, 4: 5, 5: 6, 14: "reverse", 15: "park"}
MISMAPS: tuple[Mismap, ...] = (
    Mismap("accelerometer sign flipped",
           (Edit((*S, "longitudinal_accel", "scale"), -1.0),),
           ("accel", "sign flipped"),
           bus=FUSION),
    Mismap("gear codes off by one",
           (Edit((*S, "gear", "gears"),
                 {0: "park", 1: 1, 2: 2, 3: 3, 4: 4, 5: 5, 6: 6, 14: "reverse"}),),
           ("gear", "off by 1"),
           bus=(Edit((*S, "gear", "gears"), GEAR_FROM_0),)),
    Mismap("gear signal stuck at 0, the real gear elsewhere",
           (Edit((*S, "gear", "message"), "TCU11"), Edit((*S, "gear", "signal"), "G_SEL_DISP")),
           ("gear", "TCU13.CF_Tcu_TarGr tracks them")),
    Mismap("km/h read as m/s",
           (Edit((*S, "vehicle_speed", "unit"), "m/s"),),
           ("speed", "in km/h")),
    Mismap("mph read as km/h",
           (Edit((*S, "vehicle_speed", "unit"), "km/h"),),
           ("speed", "in mph"),
           bus=(Edit((*S, "vehicle_speed", "unit"), "mph"),)),
    Mismap("torque x10",
           (Edit((*S, "engine_torque", "scale"), 24.1),),
           ("torque", "reads 10x")),
    Mismap("wheel rpm read as km/h",
           (Edit((*S, "vehicle_speed", "unit"), "km/h"),
            Edit((*S, "vehicle_speed", "scale"), DELETE)),
           ("speed", "in wheel rpm"),
           bus=(Edit((*S, "vehicle_speed", "unit"), DELETE),
                Edit((*S, "vehicle_speed", "scale"), RPM_TO_MPS))),
    Mismap("checksum signal under a reference name",
           (),
           ("integrity", "TCU13SUM holds as the hyundai checksum"),
           bus=(Edit(("can", "integrity", "messages", "TCU13"), DELETE),),
           dbc=rename_signal("TCU13", "CF_Tcu_ChkSum3", "TCU13SUM")),
    Mismap("missing counter",
           (),
           ("integrity", "CF_Tcu_Roll3 counts"),
           bus=(Edit(("can", "integrity", "messages", "TCU13"), DELETE),),
           dbc=rename_signal("TCU13", "CF_Tcu_Alive3", "CF_Tcu_Roll3")),
    Mismap("wrong checksum scheme",
           (Edit(("can", "integrity", "messages", "WHL_SPD11"), "hyundai_nibble"),),
           ("integrity", "holds as the hyundai checksum")),
    Mismap("placeholder DBC range on the gear",
           (),
           ("range", "is a placeholder"),
           dbc=set_signal("TCU13", "CF_Tcu_TarGr", range="0|1")),
    Mismap("missing cycle time (DBC has none, no timeout_s)",
           tuple(Edit((*S, k, "timeout_s"), DELETE) for k in
                 ("vehicle_speed", "engine_torque", "gear", "brake_pressure")),
           ("timing", "the 1 s default")),
    Mismap("brake pressure scale x10",
           (Edit((*S, "brake_pressure", "scale"), 10.0),),
           ("brake", "10x")),
    Mismap("engine speed x2",
           (Edit((*S, "engine_speed", "scale"), 2.0),),
           ("rotation", "twice the speed")),
    Mismap("final drive wrong",
           (Edit(("vehicle", "final_drive_ratio"), 3.2),),
           ("driveline", "final_drive_ratio: 3.6")),
    Mismap("tyre radius 5 % off",
           (Edit(("vehicle", "tyre_radius_m"), 0.351),),
           ("driveline", "tyre_radius_m: 0.33")),
    Mismap("accelerometer in g read as m/s^2",
           (Edit((*S, "longitudinal_accel", "unit"), DELETE),),
           ("accel", "g read as m/s^2"),
           bus=(*FUSION, Edit((*S, "longitudinal_accel", "unit"), "g"))),
    Mismap("a wheel speed mapped from the wrong signal",
           (Edit((*S, "vehicle_speed", "signal"),
                 ["WHL_SPD_FL", "WHL_SPD_FR", "WHL_SPD_RL", "WHL_SPD_AliveCounter_LSB"]),),
           ("wheels", "WHL_SPD_AliveCounter_LSB reads")),
)  # fmt: skip


def edited(text: str, edits: tuple[Edit, ...]) -> str:
    for e in edits:
        text = apply_edit(text, e)
    return text


@dataclass(frozen=True)
class Case:
    """One mismap written out: the bus's config and log, the wrong config."""

    mismap: Mismap
    right: Path
    wrong: Path
    log: Path


def write_case(m: Mismap, tmp: Path) -> Case:
    """The right config, its recording (cached per bus), and the wrong config, in `tmp`."""
    tmp.mkdir(parents=True, exist_ok=True)
    shipped = (CONFIGS / m.base[0]).read_text()
    right_text = edited(shipped, m.bus)
    right = tmp / "right.yaml"
    right.write_text(right_text)
    wrong_text = edited(right_text, m.fault)
    if m.dbc is not None:
        (tmp / "car.dbc").write_text(m.dbc(opendbc_text(m.base[1])))
        wrong_text = apply_edit(wrong_text, Edit(("can", "dbc"), "car.dbc"))
    wrong = tmp / "wrong.yaml"
    wrong.write_text(wrong_text)
    return Case(m, right, wrong, _recording(right_text, m.base[0], str(tmp.parent)))


@cache
def _drive(base: str) -> Any:
    from gradientd.sim import build_drive

    return build_drive("country", SEED, DRIVE_S, car=cars.SONATA_6AT)


@cache
def _recording(right_text: str, base: str, folder: str) -> Path:
    from gradientd.can.encode import write_config_log

    config = parse_config(right_text, CONFIGS / base)
    path = Path(folder) / f"bus-{abs(hash(right_text)) % 10**8}.log"
    write_config_log(_drive(base), config, path)
    return path


def estimates(log: Path, config: Any) -> dict[float, float]:
    """t_s -> grade of every valid estimate of the strict replay."""
    out: dict[float, float] = {}

    def on_estimate(est: Any, incl: float, gear: float, ref: float) -> None:
        if est.valid:
            out[round(est.t_s, 6)] = est.grade_deg

    replay([log], config, on_estimate=on_estimate)
    return out


def compare(right: dict[float, float], other: dict[float, float]) -> tuple[float, float]:
    """(mean |difference| in deg where both are valid, other's valid count / right's)."""
    common = sorted(set(right) & set(other))
    if not common:
        return math.inf, len(other) / max(len(right), 1)
    diff = np.array([abs(right[t] - other[t]) for t in common])
    return float(diff.mean()), len(other) / max(len(right), 1)


def mae_vs_truth(est: dict[float, float]) -> float:
    drive = _drive(SONATA[0])
    t = np.array(sorted(est))
    if not t.size:
        return math.nan
    g = np.array([est[x] for x in t])
    return float(np.mean(np.abs(g - np.interp(t, drive.truth.t_s, drive.truth.grade_deg))))
