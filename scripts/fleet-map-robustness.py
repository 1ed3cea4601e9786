#!/usr/bin/env python3
"""The road-gradient map against one bad drive (issue #25): before and after the consensus.

    .venv/bin/python scripts/fleet-map-robustness.py [WORKDIR] [--config CFG] [--jobs 2]
        [--no-altitude] [--baseline REV]

Simulates the hilly route (route seed 3, 600 s runs, seeds 0-9: the runs of
scripts/fleet-map-accuracy.sh, byte for byte), run 4 again with its ESC accelerometer
+0.5 m/s^2 off (valid bit set, counters and checksums right), and two runs of another
route (seed 5); batch-replays them with CFG (default configs/sim-xkr-fusion.yaml) plus the
GNSS position, and prints per case the map's per-segment RMS error against the route's
truth, before (every drive combined as it is, on the first drive's road:
roadmap.build_map(robust=False)) and after (gradientd.fleet.consensus, one map per road:
what `gradientd map` does), the map's error in its own sigmas, the drives left out, the
segment means gated out and the roads found:

- clean: runs 0-3, 0-4, 0-9;
- +1 biased: runs 0-3 and the biased run 4;
- one 89 deg row: runs 0-4, one of run 4's valid estimates set to 89 deg, sigma 1e-9;
- one 89 deg drive: runs 0-4, all of run 4's estimates at 89 deg, sigma 1e-9;
- mixed roads: runs 0-3 and the two runs of route 5, listed after them and before them.

With --baseline REV also `gradientd map --truth` of commit REV on the same Parquet files
(e.g. e7d8bc9, before issue #25). Then the false rejections on the clean runs: for every
map of the first k = 3..10 clean drives, the drives left out and the segment means gated
out. WORKDIR (default build/fleet-map-robustness) keeps the logs and the batch output: a
second run reuses them.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "fleet"))  # fleetkit: the fleet tests' simulated drives

ROUTE, OTHER_ROUTE, BIASED, BIAS_MPS2 = 3, 5, 4, 0.5


def _prepare(work: Path, config: Path, jobs: int) -> Path:
    import fleetkit

    logs = work / "logs"
    if not (logs / f"hilly_route{OTHER_ROUTE}-run1.log").exists():
        fleetkit.route_runs(logs, ROUTE, range(10))
        fleetkit.route_runs(logs, ROUTE, [BIASED], accel_bias_mps2={BIASED: BIAS_MPS2})
        fleetkit.route_runs(logs, OTHER_ROUTE, range(2))
    cfg = fleetkit.gnss_config(config, work / "config.yaml")
    out = work / "fleet"
    subprocess.run([sys.executable, "-m", "gradientd", "batch", str(logs), "--out", str(out),
                    "--config", str(cfg), "--jobs", str(jobs), "--quiet"], check=True)  # fmt: skip
    return out


def _edited(out: Path, work: Path, name: str, edit, as_name: str) -> Path:
    """A copy of the drive's Parquet file with `edit` applied to its columns."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pq.read_table(out / "drives" / f"{name}.parquet")
    cols = {c: table.column(c).to_numpy(zero_copy_only=False).copy() for c in table.column_names}
    edit(cols)
    (work / "edited").mkdir(exist_ok=True)
    pq.write_table(pa.table(cols), work / "edited" / f"{as_name}.parquet")
    return work / "edited" / f"{as_name}.parquet"


def baseline(rev: str, work: Path, files: list[Path], truth: Path, extra: list[str]) -> str:
    """`gradientd map --truth` of the commit `rev` (its tree under WORKDIR/baseline-REV) on
    the files: the RMS error of its map.parquet against the truth, or its exit status."""
    import pyarrow.parquet as pq

    from gradientd.fleet import roadmap

    tree = work / f"baseline-{rev}"
    if not (tree / "gradientd").is_dir():
        tree.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True,
                                 capture_output=True).stdout  # fmt: skip
        subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    out = work / "baseline-out"
    proc = subprocess.run([sys.executable, "-m", "gradientd", "map", *map(str, files), "--out",
                           str(out), "--truth", str(truth), *extra], cwd=tree, capture_output=True,
                          text=True, env={**os.environ, "PYTHONPATH": str(tree)})  # fmt: skip
    said = (proc.stderr.strip().splitlines() or [""])[-1][:60]
    if proc.returncode != 0:
        return f"exit {proc.returncode} ({said})"
    t = pq.read_table(out / "map.parquet").to_pydict()
    err = np.array(t["grade_deg"], float) - np.array(t["truth_grade_deg"], float)
    err = err[np.array(t["n_drives"]) > 0]
    ok = np.isfinite(err)
    rms = roadmap.rms(err[ok]) if ok.mean() > 0.5 else float("nan")
    return f"{rms:.3f} ({int(ok.sum())}), exit 0"


def one_row(cols: dict) -> None:
    """One valid estimate in the middle of the drive at 89 deg, sigma 1e-9."""
    i = int(np.flatnonzero(cols["valid"])[cols["valid"].sum() // 2])
    cols["grade_deg"][i], cols["grade_std_deg"][i] = 89.0, 1e-9
    if "lead_deg" in cols:
        cols["lead_deg"][i] = 0.0


def whole_drive(cols: dict) -> None:
    """Every estimate of the drive at 89 deg, sigma 1e-9."""
    cols["grade_deg"][:] = 89.0
    cols["grade_std_deg"][:] = 1e-9
    if "lead_deg" in cols:
        cols["lead_deg"][:] = 0.0


def _maps(tracks, truth_csv: Path, proj, altitude: bool = True) -> dict:
    """Before: one road from the first drive, plain combination. After: roads split, the
    route's road (its first drive's) mapped with the consensus."""
    from gradientd.fleet import mapmatch, roadmap

    opt = mapmatch.MatchSettings()
    line = mapmatch.build_centre_line(list(tracks), opt)
    before = roadmap.build_map(tracks, line, proj, altitude=altitude, robust=False)
    roads = mapmatch.split_roads(list(tracks), opt)
    road = next(r for r in roads if any(t.name.startswith(f"hilly_route{ROUTE}-") for t in r))
    line = mapmatch.build_centre_line(road, opt)
    after = roadmap.build_map(road, line, proj, altitude=altitude)
    res = {"roads": len(roads), "road_drives": len(road)}
    for key, rm in (("before", before), ("after", after)):
        truth = roadmap.truth_by_segment(truth_csv, rm)
        err = (rm.grade_deg - truth)[rm.covered]
        mine = np.isfinite(err)
        res[key] = roadmap.rms(err[mine]) if mine.mean() > 0.5 else float("nan")
        res[key + "_segments"] = int(mine.sum())
        # the sigma's honesty: the RMS of the error in the map's own sigmas (1: honest)
        zs = err[mine] / rm.sigma_deg[rm.covered][mine]
        res[key + "_z"] = roadmap.rms(zs) if mine.mean() > 0.5 else float("nan")
    res["excluded"] = [(v.name, v.bias_deg, v.z) for v in after.excluded]
    res["gated"] = int(after.rejected.sum())
    res["means"] = int(np.isfinite(after.drive_means).sum())
    return res


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("workdir", nargs="?", type=Path, default=ROOT / "build" / "fleet-map-robustness")
    p.add_argument("--config", type=Path, default=ROOT / "configs" / "sim-xkr-fusion.yaml")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--no-altitude", action="store_true", help="maps without the altitude fit")
    p.add_argument("--baseline", metavar="REV", help="also run `gradientd map` of commit REV "
                   "on the same drives (its tree from git archive)")  # fmt: skip
    args = p.parse_args(argv)
    from gradientd.fleet import consensus, mapmatch

    args.workdir.mkdir(parents=True, exist_ok=True)
    out = _prepare(args.workdir, args.config.resolve(), args.jobs)
    truth = args.workdir / "logs" / f"hilly_route{ROUTE}-run0.truth.csv"
    proj = None

    def drive(name: str) -> Path:
        return out / "drives" / f"{name}.parquet"

    def load(path: Path):
        import pyarrow.parquet as pq

        nonlocal proj
        t, proj = mapmatch.track_from_table(path.stem, pq.read_table(path), proj)
        return t

    run = [drive(f"hilly_route{ROUTE}-run{k}") for k in range(10)]
    biased = drive(f"hilly_route{ROUTE}-run{BIASED}-accel")
    other = [drive(f"hilly_route{OTHER_ROUTE}-run{k}") for k in range(2)]
    row = _edited(out, args.workdir, run[BIASED].stem, one_row, run[BIASED].stem)
    liar = _edited(out, args.workdir, run[BIASED].stem, whole_drive, f"{run[BIASED].stem}-89")
    cases = [
        ("clean, runs 0-3", run[:4]),
        ("clean, runs 0-4", run[:5]),
        ("clean, runs 0-9", run),
        (f"runs 0-3 + run 4 with the accelerometer {BIAS_MPS2:+g} m/s^2", [*run[:4], biased]),
        ("runs 0-4, one estimate of run 4 at 89 deg, sigma 1e-9", [*run[:4], row]),
        ("runs 0-4, every estimate of run 4 at 89 deg, sigma 1e-9", [*run[:4], liar]),
        (f"runs 0-3 + 2 runs of route {OTHER_ROUTE} (listed after)", [*run[:4], *other]),
        (f"runs 0-3 + 2 runs of route {OTHER_ROUTE} (listed first)", [*other, *run[:4]]),
    ]
    tracks = {p: load(p) for p in {*run, biased, row, liar, *other}}
    clean = [tracks[p] for p in run]
    alt = not args.no_altitude
    print(f"config {args.config.name} + GNSS, altitude fit {'on' if alt else 'off'}; "
          f"RMS error deg against the truth of route {ROUTE}, 10 m segments")  # fmt: skip
    base = f" | {args.baseline}'s gradientd map: RMS deg (segments)" if args.baseline else ""
    print(f"| case{base} | before: RMS deg (segments) | after: RMS deg (segments) | error / "
          "sigma, RMS: before, after | roads (drives on the route's) | drives left out (bias "
          "deg, sigmas) | segment means gated out |")  # fmt: skip
    print("|---" * (8 if args.baseline else 7) + "|")
    for label, files in cases:
        if args.baseline:
            extra = ["--no-altitude"] if args.no_altitude else []
            label += " | " + baseline(args.baseline, args.workdir, files, truth, extra)
        r = _maps([tracks[f] for f in files], truth, proj, alt)
        left = ", ".join(f"{n} ({b:+.2f}, {z:.1f})" for n, b, z in r["excluded"]) or "none"
        print(f"| {label} | {r['before']:.3f} ({r['before_segments']}) | {r['after']:.3f} "
              f"({r['after_segments']}) | {r['before_z']:.3g}, {r['after_z']:.2g} | "
              f"{r['roads']} ({r['road_drives']}) | {left} | "
              f"{r['gated']} of {r['means']} |")  # fmt: skip
    # false rejections on the clean drives: the maps of the first k
    from gradientd.fleet import roadmap

    opt = mapmatch.MatchSettings()
    line = mapmatch.build_centre_line(clean, opt)
    print(f"\nclean runs 0-9, maps of the first k: drives left out (drive bias gate "
          f"{consensus.DRIVE_BIAS_GATE:g} sigma), segment means gated out (segment gate "
          f"{consensus.SEGMENT_GATE:g} sigma), largest |drive z|")  # fmt: skip
    print("| k | drives left out | segment means gated out | largest abs(z) of a drive |")
    print("|---|---|---|---|")
    total = [0, 0, 0, 0]
    for k in range(3, 11):
        rm = roadmap.build_map(clean[:k], line, proj, altitude=alt)
        zs = [abs(v.z) for v in rm.verdicts or [] if np.isfinite(v.z)]
        gated, have = int(rm.rejected.sum()), int(np.isfinite(rm.drive_means).sum())
        total = [total[0] + len(rm.excluded), total[1] + k, total[2] + gated, total[3] + have]
        print(f"| {k} | {len(rm.excluded)} of {k} | {gated} of {have} "
              f"({100 * gated / have:.2f} %) | {max(zs):.2f} |")  # fmt: skip
    print(f"| all | {total[0]} of {total[1]} | {total[2]} of {total[3]} "
          f"({100 * total[2] / total[3]:.2f} %) | |")  # fmt: skip
    shares = [mapmatch.road_share(tracks[p], mapmatch.trace_line(clean[0], opt), opt) for p in
              [*run[1:], biased, *other]]  # fmt: skip
    other_shares = ", ".join(f"{s:.3f}" for s in shares[10:])
    print(f"\nshare of each drive's distance on run 0's trace (mapmatch.road_share): route "
          f"{ROUTE} runs 1-9 and the biased run {min(shares[:10]):.3f}-"
          f"{max(shares[:10]):.3f}, route {OTHER_ROUTE}: {other_shares} (on the road: "
          f">= {opt.min_road_share:g})")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
