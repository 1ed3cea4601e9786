"""Build a road-gradient map from many drives: map-matched onto road segments, combined by sigma.

Reads the per-drive Parquet files of `gradientd batch` (a batch output folder, or the
files) whose config maps a GNSS position, matches the drives onto their road (the driven
trace: odometry for the shape, GNSS to anchor it; see gradientd.fleet.mapmatch), cuts the
road into segments of --segment-m, corrects each drive by its own GNSS altitude (its
offset; its scale too unless the drive is fused with the accelerometer) and combines
the drives' valid estimates per segment: by inverse variance where the method reports a
sigma (robust, fusion), else with equal weights (the paper's method; sigma = the spread
between drives / sqrt(n)).

One bad drive does not move the map (gradientd.fleet.consensus; from 3 drives on):
a drive whose estimates are off the other drives' by a bias beyond 3 of its sigmas (an
accelerometer with an offset, a mass far off) is left out of the map, with one line on
stderr naming it and its bias; in each segment a drive's mean more than 5 sigma from
the drives' median (its sigma floored at 0.05 deg, so a reported 1e-9 weighs no more
than a few good drives) is left out of that segment; the sigma widens where the kept
drives disagree more than their sigmas say.

Drives of different roads are not merged: a drive is on a road when its GNSS fixes lie
on that road's trace (within 15 m) over at least half of its distance, and each road
gets a map of its own, in OUT/road-1, OUT/road-2, ... (the roads with the most drives
first; stderr names each road's drives), exit 0: a fleet's folder holds the drives of
many roads, and sorting them is the matcher's job, not the operator's. A drive with
fewer than 3 GNSS fixes is on no road (one line, left out). With one road the files are
in OUT itself. Per road:

  map.geojson   one LineString per segment with grade_deg, sigma_deg, spread_deg,
                n_drives, n_estimates, n_rejected (for a map viewer)
  map.parquet   one row per segment (also the truth with --truth)
  map.json      the summary: the drives, each one's bias against the others, the drives
                left out and the segment means gated out
  map.png       with --plot: the map's gradient vs the truth vs one drive

With --truth (a simulator truth CSV of the route: latitude_deg, longitude_deg,
grade_deg) it prints the map's accuracy against the truth as a function of the number of
drives (maps of the first 1, 2, ... N drives) and each single drive's, for the road the
truth lies on.

Exit status: 0 the map(s) written, 64 a bad argument, 65 an input it cannot use (a 0-byte,
corrupt or cut-short Parquet file, one that is no drive table, a bad truth CSV, no drive
with a GNSS position), 66 an input that does not exist, 73 --out cannot be created. Every
error is one line naming the file.

Example:
  gradientd simulate --scenario hilly_route --route-seed 3 --runs 10 --out route/
  gradientd batch route/ --out fleet/ --config configs/sim-xkr-calibrated.yaml
  gradientd map fleet/ --out map/ --truth route/hilly_route-run0.truth.csv --plot
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gradientd.commands.exits import EX_CANTCREAT, EX_DATAERR, EX_NOINPUT, UsageError

# what a drive's Parquet file must have for the map (gradientd.fleet.table's columns)
MAP_COLUMNS = ("t_s", "speed_mps", "grade_deg", "valid", "grade_std_deg", "latitude_deg",
               "longitude_deg", "altitude_m", "gnss_fix", "gnss_age_s")  # fmt: skip


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "inputs", nargs="+", metavar="INPUT",
        help="a gradientd batch output folder (its drives/*.parquet) or drive Parquet files",
    )  # fmt: skip
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    parser.add_argument(
        "--segment-m", type=float, default=10.0, metavar="M",
        help="segment length along the road (default 10 m)",
    )  # fmt: skip
    parser.add_argument(
        "--lag-s", type=float, default=0.25, metavar="S",
        help="the estimator's group delay: an estimate is placed where the car was this "
        "long before it (default 0.25 s, half the default 0.5 s filter window)",
    )  # fmt: skip
    parser.add_argument(
        "--truth", type=Path, metavar="CSV",
        help="a simulator truth CSV of the route: print the accuracy by number of drives",
    )  # fmt: skip
    parser.add_argument("--plot", action="store_true", help="write OUT/map.png (needs matplotlib)")
    parser.add_argument(
        "--no-altitude", action="store_true",
        help="do not correct each drive by its GNSS altitude (by default its offset, and "
        "its scale too unless the drive is fused with the accelerometer; see "
        "gradientd.fleet.roadmap.altitude_fit)",
    )  # fmt: skip


def _parquet_files(inputs: list[str]) -> list[Path]:
    files: list[Path] = []
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            files += sorted((p / "drives").rglob("*.parquet") if (p / "drives").is_dir()
                            else p.rglob("*.parquet"))  # fmt: skip
        elif p.is_file():
            files.append(p)
        else:
            raise FileNotFoundError(item)
    return files


class BadInput(Exception):
    """An input the map cannot use: one line naming it, exit 65 (EX_DATAERR)."""


def _read_table(path: Path):
    """A drive's Parquet table, or BadInput naming the file (0 bytes, not Parquet, cut
    short: each a pyarrow traceback and exit 1 before, issue #28)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        if path.stat().st_size == 0:
            raise BadInput(f"{path}: empty file (0 bytes), not a drive's Parquet file")
        return pq.read_table(path)
    except (pa.ArrowException, OSError, ValueError) as exc:
        reason = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else type(exc).__name__
        raise BadInput(
            f"{path}: not a readable Parquet file ({reason}): remove it, or run gradientd "
            "batch again for its drive"
        ) from None


def run(args: argparse.Namespace) -> int:
    if not args.segment_m > 0 or not args.lag_s >= 0:
        raise UsageError("--segment-m must be > 0 and --lag-s >= 0")
    from gradientd.commands._checks import require, require_matplotlib

    require("pyarrow", "map")  # before any work: one line, exit 69
    if args.plot:
        require_matplotlib()
    try:
        files = _parquet_files(args.inputs)
    except FileNotFoundError as exc:
        print(f"gradientd: error: {exc}: no such file or folder", file=sys.stderr)
        return EX_NOINPUT
    if args.truth is not None and not args.truth.is_file():
        print(f"gradientd: error: {args.truth}: no such truth CSV", file=sys.stderr)
        return EX_NOINPUT
    try:
        return _map(args, files)
    except BadInput as exc:
        print(f"gradientd map: error: {exc}", file=sys.stderr)
        return EX_DATAERR
    except OSError as exc:  # --out (or a road's folder) cannot be made
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"gradientd map: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EX_CANTCREAT


def _map(args: argparse.Namespace, files: list[Path]) -> int:
    from gradientd.fleet import mapmatch

    opt = mapmatch.MatchSettings(lag_s=args.lag_s)
    tracks = []
    projection = None
    for f in files:
        table = _read_table(f)
        if "latitude_deg" not in table.column_names:
            print(
                f"map: {f.name}: no position (its config maps no GNSS): left out", file=sys.stderr
            )
            continue
        missing = [c for c in MAP_COLUMNS if c not in table.column_names]
        if missing:
            raise BadInput(
                f"{f}: not a gradientd batch drive table (no {', '.join(missing)} column)"
            )
        try:
            track, projection = mapmatch.track_from_table(f.stem, table, projection)
        except ValueError as exc:
            print(f"map: {exc}: left out", file=sys.stderr)
            continue
        tracks.append(track)
    if not tracks:
        print("gradientd: error: no drive with a GNSS position", file=sys.stderr)
        return EX_DATAERR
    assert projection is not None  # set by the first track
    roads = mapmatch.split_roads(tracks, opt)
    placed = {id(t) for road in roads for t in road}
    for t in tracks:
        if id(t) not in placed:
            print(f"map: {t.name}: fewer than 3 GNSS fixes: left out", file=sys.stderr)
    if not roads:
        print("gradientd: error: no drive with 3 GNSS fixes", file=sys.stderr)
        return EX_DATAERR
    if len(roads) > 1:
        print(f"map: the drives are on {len(roads)} roads (a drive is on a road where its GNSS "
              f"trace follows it over half its distance): one map per road, in "
              f"{args.out}/road-1 .. road-{len(roads)}", file=sys.stderr)  # fmt: skip
    for k, road in enumerate(roads, 1):
        out = args.out if len(roads) == 1 else args.out / f"road-{k}"
        own = mapmatch.reproject(road, projection) if len(roads) > 1 else projection
        _map_road(args, road, own, opt, out, "" if len(roads) == 1 else f"road-{k}: ")
    return 0


def _map_road(args, tracks, projection, opt, out: Path, label: str) -> None:
    """One road's map: its centre line, the combination, the outputs, the report."""
    import numpy as np

    from gradientd.fleet import mapmatch, roadmap

    line = mapmatch.build_centre_line(tracks, opt)
    altitude = not args.no_altitude
    rm = roadmap.build_map(tracks, line, projection, args.segment_m, altitude=altitude)
    out.mkdir(parents=True, exist_ok=True)
    try:
        truth = roadmap.truth_by_segment(args.truth, rm) if args.truth else None
    except (ValueError, KeyError, IndexError, TypeError) as exc:
        raise BadInput(f"{args.truth}: not a simulator truth CSV ({exc})") from None
    if truth is not None and np.isfinite(truth[rm.covered]).mean() < 0.5:
        print(f"map: {label}{args.truth.name} is not a truth of this road", file=sys.stderr)
        truth = None
    roadmap.write_geojson(rm, out / "map.geojson")
    roadmap.write_parquet(rm, out / "map.parquet", truth)
    roadmap.write_summary(rm, out / "map.json")
    on_road = [int(np.isfinite(t.s_m).sum()) for t in tracks if t.s_m is not None]
    print(
        f"map: {label}{len(tracks)} drives on a {line.length_m / 1000:.2f} km road, "
        f"{rm.s0_m.size} segments of {args.segment_m:g} m, "
        f"{int(rm.covered.sum())} with data; estimates placed on the road: {sum(on_road):,}",
        file=sys.stderr,
    )
    if label:
        print(f"map: {label}drives {', '.join(t.name for t in tracks)}", file=sys.stderr)
    for v in rm.excluded:
        print(v.line(), file=sys.stderr)
    print(f"map: {label}{roadmap.gate_line(rm)}", file=sys.stderr)
    if truth is not None:
        print(accuracy_table(tracks, line, projection, args.segment_m, truth, altitude))
    if args.plot:
        roadmap.plot(rm, truth, out / "map.png")


def accuracy_table(tracks, line, projection, segment_m: float, truth, altitude: bool) -> str:
    """Per-segment RMS error of maps of the first k drives, k = 1..N, and of each drive."""
    import numpy as np

    from gradientd.fleet import roadmap

    full = roadmap.build_map(tracks, line, projection, segment_m, altitude=altitude)
    common = full.covered & np.isfinite(truth)
    lines = [
        "drives | segments | RMS error deg | MAE deg | max |error| deg | RMS on common segments",
        "---|---|---|---|---|---",
    ]
    first = None
    for k in range(1, len(tracks) + 1):
        rm = roadmap.build_map(tracks[:k], line, projection, segment_m, altitude=altitude)
        err = rm.grade_deg - truth
        mine = rm.covered & np.isfinite(truth)
        both = mine & common
        r = roadmap.rms(err[mine])
        first = r if first is None else first
        lines.append(
            f"{k} | {int(mine.sum())} | {r:.3f} | {np.nanmean(np.abs(err[mine])):.3f} | "
            f"{np.nanmax(np.abs(err[mine])):.2f} | {roadmap.rms(err[both]):.3f}"
        )
    raw = roadmap.build_map(tracks, line, projection, segment_m)  # each drive as it is
    singles = []
    for i in range(len(tracks)):
        err = raw.drive_means[i] - truth
        singles.append(roadmap.rms(err[np.isfinite(err)]))
    fitted = ""
    if altitude:  # the same drives after their own altitude fit (what the map combines)
        own = [roadmap.rms((full.drive_means[i] - truth)[np.isfinite(raw.drive_means[i] - truth)])
               for i in range(len(tracks))]  # fmt: skip
        fitted = f", {np.mean(own):.3f} after their altitude fit"
    lines.append(
        f"single drives: RMS error {np.mean(singles):.3f} deg on average "
        f"({min(singles):.3f}-{max(singles):.3f}{fitted}); the {len(tracks)}-drive map: "
        f"{roadmap.rms((full.grade_deg - truth)[common]):.3f} deg, "
        f"{np.mean(singles) / roadmap.rms((full.grade_deg - truth)[common]):.1f}x smaller"
    )
    return "\n".join(lines)
