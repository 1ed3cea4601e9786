"""Helpers of the fleet tests: simulated logs, damaged logs, a worker killed mid-drive."""

from __future__ import annotations

import os
import random
import signal
import threading
import time
from pathlib import Path

import cantools
import pyarrow.parquet as pq

from gradientd.config import load_config
from gradientd.fleet.records import read_record
from gradientd.fleet.table import stale_temps
from gradientd.fleet.worker import parquet_path, record_path

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "configs" / "jaguar-xkr.yaml"
FUSION_CONFIG = REPO / "configs" / "sim-xkr-fusion.yaml"
DURATION_S = 20.0


def write_drive(path: Path, scenario: str, seed: int, duration_s: float = DURATION_S) -> Path:
    """A simulated drive as a candump -L log through the project's DBC."""
    from gradientd.can.logs import write_drive_log
    from gradientd.sim import build_drive

    config = load_config(CONFIG)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_drive_log(build_drive(scenario, seed, duration_s), config.can.db, path)
    return path


def route_runs(
    dest: Path,
    route_seed: int,
    seeds,
    duration_s: float | None = None,
    accel_bias_mps2: dict[int, float] | None = None,
    scenario: str = "hilly_route",
) -> dict[int, Path]:
    """Runs of one route as `gradientd simulate --route-seed R` writes them (the log through
    the bundled DBC and the truth CSV), by seed. A seed in `accel_bias_mps2` gets that bias
    added to its ESC accelerometer (LongitudinalAccel, its valid bit set, counter and
    checksum right: a sensor gone wrong, not a broken frame) and `-accel` in its name."""
    from gradientd.can.dbc import bundled_dbc_path, load_dbc
    from gradientd.can.logs import write_drive_log
    from gradientd.commands.simulate import write_truth_csv
    from gradientd.sim import build_drive

    db = load_dbc(bundled_dbc_path())
    dest.mkdir(parents=True, exist_ok=True)
    out = {}
    for seed in seeds:
        drive = build_drive(scenario, seed, duration_s, route_seed=route_seed)
        stem = f"{scenario}{route_seed}-run{seed}"
        bias = (accel_bias_mps2 or {}).get(seed)
        if bias is not None:
            esc = drive.messages["ESC_DATA"].signals
            esc["LongitudinalAccel"] = (esc["LongitudinalAccel"] + bias).clip(-20.0, 20.0)
            stem += "-accel"
        write_drive_log(drive, db, dest / f"{stem}.log")
        write_truth_csv(drive, dest / f"{stem}.truth.csv")
        out[seed] = dest / f"{stem}.log"
    return out


def gnss_config(source: Path, dest: Path) -> Path:
    """The config with the GNSS position mapped as configs/jaguar-xkr.yaml maps it (the map
    needs it; scripts/fleet-map-accuracy.sh does the same to sim-xkr-fusion.yaml)."""
    text = source.read_text()
    if "\n  latitude:" not in text:
        gnss = "".join(
            f"  {name}:\n    message: {msg}\n    signal: {sig}\n"
            for name, msg, sig in (
                ("latitude", "GNSS_POSITION", "Latitude"),
                ("longitude", "GNSS_POSITION", "Longitude"),
                ("altitude", "GNSS_STATUS", "Altitude"),
                ("gnss_fix", "GNSS_STATUS", "FixQuality"),
            )
        )
        assert text.count("\ndaemon:\n") == 1, "no daemon: section after signals:"
        text = text.replace("\ndaemon:\n", "\n" + gnss + "\ndaemon:\n")
    dest.write_text(text)
    return dest


def copy_logs(source: dict[str, Path], dest: Path, names=None) -> dict[str, Path]:
    """Copies of some of the source logs in `dest` (by name)."""
    dest.mkdir(parents=True, exist_ok=True)
    out = {}
    for name in names or list(source):
        target = dest / source[name].name
        target.write_bytes(source[name].read_bytes())
        out[name] = target
    return out


def corrupt(src: Path, dest: Path, seed: int = 0) -> Path:
    """The log with binary garbage spliced into it and cut off in the middle of a line."""
    rng = random.Random(seed)
    data = bytearray(src.read_bytes())
    for _ in range(40):
        at = rng.randrange(len(data) // 2)
        data[at : at + 64] = rng.randbytes(64)
    dest.write_bytes(bytes(data[: int(len(data) * 0.8) + 7]))
    return dest


def other_car_log(dest: Path, duration_s: float = DURATION_S, seed: int = 0) -> Path:
    """A log from another car: every message of opendbc's Opel Omega 2001 DBC at 50 Hz
    with random payloads (that car's bus, through our config: nothing of ours on it)."""
    import opendbc

    dbc = next(Path(opendbc.__file__).parent.rglob("opel_omega_2001.dbc"))
    db = cantools.database.load_file(str(dbc), strict=False)
    rng = random.Random(seed)
    lines = []
    t = 1_700_000_000.0
    for _ in range(int(duration_s / 0.02)):
        t += 0.02
        for m in db.messages:
            ident = f"{m.frame_id:08X}" if m.is_extended_frame else f"{m.frame_id:03X}"
            lines.append(f"({t:.6f}) can0 {ident}#{rng.randbytes(m.length).hex().upper()}\n")
    dest.write_text("".join(lines))
    return dest


def same_table(a: Path, b: Path) -> bool:
    """The two Parquet files hold the same rows (schema metadata, e.g. log paths, aside)."""
    ta = pq.read_table(a).replace_schema_metadata(None)
    tb = pq.read_table(b).replace_schema_metadata(None)
    return ta.equals(tb)


class KillMidDrive(threading.Thread):
    """Kills the worker process of one drive in the middle of that drive: it watches for
    the drive's temporary Parquet file (the worker's pid is in its name), SIGSTOPs that
    worker at once, checks that the drive is not finished, and SIGKILLs it."""

    def __init__(self, out_dir: Path, drive_id: str, timeout_s: float = 120.0) -> None:
        super().__init__(daemon=True)
        self.target = parquet_path(out_dir, drive_id)
        self.timeout_s = timeout_s
        self.killed_pid: int | None = None
        self.mid_drive = False  # the output was not there when the worker was stopped
        self.error: BaseException | None = None
        self.stop = threading.Event()  # set it to give up

    def run(self) -> None:
        try:
            deadline = time.monotonic() + self.timeout_s
            while not (temps := stale_temps(self.target)):
                if time.monotonic() > deadline or self.stop.is_set():
                    raise TimeoutError("the drive never started")
                time.sleep(0.0005)
            pid = int(temps[0].name.rsplit(".", 2)[-2])
            os.kill(pid, signal.SIGSTOP)
            self.mid_drive = not self.target.exists() and temps[0].exists()
            os.kill(pid, signal.SIGKILL)
            self.killed_pid = pid
        except BaseException as exc:  # reported by the test
            self.error = exc


CLEAN = ("a1", "a2", "u1", "k1")


def fault_manifest(
    source_logs: dict[str, Path], root: Path, out: Path
) -> tuple[Path, KillMidDrive]:
    """A manifest of the clean drives and one of each fault: a corrupt log, an empty log,
    another car's log, a log that does not exist, and k1 (a longer drive) whose worker is
    killed mid-drive (the returned thread does it; start it before the batch)."""
    logs = copy_logs(source_logs, root, ["a1", "a2", "u1", "k1"])
    corrupt(source_logs["a2"], root / "corrupt.log")
    (root / "empty.log").write_bytes(b"")
    other_car_log(root / "opel.log")
    killer = KillMidDrive(out, "k1")
    entries = [
        ("k1", logs["k1"].name),  # first, so that it is in flight from the start
        ("a1", logs["a1"].name),
        ("corrupt", "corrupt.log"),
        ("a2", logs["a2"].name),
        ("empty", "empty.log"),
        ("opel", "opel.log"),
        ("missing", "missing.log"),
        ("u1", logs["u1"].name),
    ]
    manifest = root / "fleet.yaml"
    body = "".join(f"  - id: {d}\n    logs: [{f}]\n" for d, f in entries)
    manifest.write_text(f"config: {CONFIG}\ndrives:\n{body}")
    return manifest, killer


def check_fault_run(out: Path, clean: Path, killed_pid: int | None, code: int, err: str) -> None:
    """What every engine must give on the fault manifest (shared with the Dask test)."""
    assert code == 65  # one drive failed (the missing log); the others are done
    assert killed_pid is not None
    rec = {d: read_record(record_path(out, d)) for d in (*CLEAN, "corrupt", "empty", "opel",
                                                          "missing")}  # fmt: skip
    # every clean drive: complete and the same as in the clean run
    for d in CLEAN:
        assert rec[d].state == "ok", (d, rec[d])
        assert same_table(parquet_path(out, d), parquet_path(clean, d)), d
        ref = read_record(record_path(clean, d))
        assert (rec[d].estimates, rec[d].valid_estimates, rec[d].frames) == (
            ref.estimates, ref.valid_estimates, ref.frames,
        )  # fmt: skip
    # the drive whose worker was killed: reported, and done on a second attempt
    assert rec["k1"].attempts >= 2 and any("interrupted" in i for i in rec["k1"].issues)
    assert rec["k1"].worker.split(":")[-1] != str(killed_pid)
    # the damaged ones: reported
    assert rec["corrupt"].state == "ok" and any("skipped" in i for i in rec["corrupt"].issues)
    assert rec["corrupt"].estimates < read_record(record_path(clean, "a2")).estimates
    assert rec["empty"].state == "empty" and rec["empty"].issues == ["empty log"]
    assert rec["opel"].state == "empty" and "another car's log" in rec["opel"].issues[0]
    assert rec["missing"].state == "failed" and "FileNotFoundError" in rec["missing"].error
    assert not parquet_path(out, "missing").exists()
    assert pq.read_table(parquet_path(out, "empty")).num_rows == 0  # schema, no rows
    # nothing half-written anywhere
    assert list((out / "drives").rglob(".*.tmp")) == []
    # one summary row per drive, the report lists the ones to look at
    summary = pq.read_table(out / "fleet_summary.parquet").to_pylist()
    assert [r["drive"] for r in summary] == [
        "k1", "a1", "corrupt", "a2", "empty", "opel", "missing", "u1",
    ]  # fmt: skip
    for d in ("k1", "corrupt", "empty", "opel", "missing"):
        assert f"  {d}: " in err
    assert "failed 1" in err
