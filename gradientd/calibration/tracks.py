"""GNSS tracks recorded beside a CAN log: GPX, NMEA 0183 or CSV, and their place on its clock.

`read_track` reads one (the format from the suffix, else from the first bytes) into
`GnssFixes` with times in seconds: UTC seconds since the epoch for GPX and for NMEA with
RMC sentences (the date), seconds of the day for NMEA with GGA alone, the CSV's own `t_s`
(or its ISO 8601 `time`). Bad input is one line naming the file and the line: a file that
is not what its suffix says, a point without a time or position, a field that is not a
number; an NMEA sentence whose checksum fails is skipped and counted (a serial line's
noise, as a bad CAN frame is), so is a line that is not a sentence.

    GPX   <trkpt lat= lon=> with <ele> (metres) and <time>; <fix> none/2d/3d/dgps/pps
    NMEA  $--GGA (time, position, quality, altitude above mean sea level), $--RMC (date)
    CSV   t_s (or time), latitude_deg, longitude_deg, altitude_m [, fix (0 = no fix)]

`align_track` puts a track on the log's clock: a log stamped in epoch time whose span the
track's times cover is on the same clock up to the logger's error (searched +/-10 s); a
log stamped from 0 (or a track of seconds of the day) is placed where the track's speed
(position differences) matches the wheel speed best, by a normalised cross-correlation
over every offset that leaves a minute of overlap.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from datetime import UTC, date, datetime
from pathlib import Path
from xml.parsers import expat

import numpy as np

from gradientd.calibration.gnss import GnssFixes
from gradientd.files import read_regular

__all__ = ["MAX_TRACK_BYTES", "TRACK_SUFFIXES", "Alignment", "align_track", "read_track",
           "sidecar_track"]  # fmt: skip

MAX_TRACK_BYTES = 1 << 30
TRACK_SUFFIXES = (".gpx", ".nmea", ".track.csv")
GPX_FIX = {"none": 0.0, "2d": 1.0, "3d": 1.0, "dgps": 2.0, "pps": 3.0}


def sidecar_track(log: Path) -> Path | None:
    """The track beside a log by name (LOG's stem + .gpx, .nmea or .track.csv), if any."""
    for suffix in TRACK_SUFFIXES:
        p = log.with_name(log.name.rsplit(".", 1)[0] + suffix) if "." in log.name else None
        if p is not None and p.is_file():
            return p
    return None


def read_track(path: str | Path) -> GnssFixes:
    """The fixes of a GPX, NMEA or CSV track (see the module docstring). ValueError names
    the file and line of what is wrong; OSError when the file cannot be read."""
    path = Path(path)
    data = read_regular(path, MAX_TRACK_BYTES)
    name = path.name.lower()
    head = data.lstrip()[:200]
    if name.endswith(".gpx") or (not name.endswith((".csv", ".nmea")) and head.startswith(b"<")):
        return _read_gpx(path, data)
    text = data.decode("utf-8", errors="replace")
    if name.endswith((".nmea", ".nme", ".log", ".txt")) or head.startswith((b"$", b"!")):
        return _read_nmea(path, text)
    return _read_csv(path, text)


def _fixes(path: Path, rows: list[tuple[float, float, float, float, float]]) -> GnssFixes:
    if len(rows) < 2:
        raise ValueError(f"{path}: {len(rows)} fixes: not a track")
    a = np.array(rows, float)
    o = np.argsort(a[:, 0], kind="stable")
    a = a[o]
    return GnssFixes(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4])


def _parse_time(text: str) -> float:
    """ISO 8601 (a naive time is UTC) -> seconds since the epoch."""
    t = datetime.fromisoformat(text.strip())
    if t.tzinfo is None:
        t = t.replace(tzinfo=UTC)
    return t.timestamp()


def _number(path: Path, line: int, what: str, text: str, lo: float, hi: float) -> float:
    try:
        x = float(text)
    except ValueError:
        raise ValueError(f"{path}:{line}: {what} {text.strip()!r} is not a number") from None
    if not (math.isfinite(x) and lo <= x <= hi):
        raise ValueError(f"{path}:{line}: {what} {x:g} outside {lo:g}..{hi:g}")
    return x


# -- GPX ---------------------------------------------------------------------------------


def _read_gpx(path: Path, data: bytes) -> GnssFixes:
    rows: list[tuple[float, float, float, float, float]] = []
    parser = expat.ParserCreate()
    point: dict[str, object] | None = None
    field: list[str] | None = None
    tag = ""

    def local(name: str) -> str:
        return name.rsplit(":", 1)[-1]

    def start(name: str, attrs: dict[str, str]) -> None:
        nonlocal point, field, tag
        name = local(name)
        if name == "trkpt":
            line = parser.CurrentLineNumber
            if "lat" not in attrs or "lon" not in attrs:
                raise ValueError(f"{path}:{line}: <trkpt> without lat and lon")
            point = {
                "line": line,
                "lat": _number(path, line, "lat", attrs["lat"], -90.0, 90.0),
                "lon": _number(path, line, "lon", attrs["lon"], -180.0, 180.0),
            }
        elif point is not None and name in ("ele", "time", "fix"):
            field, tag = [], name

    def chars(text: str) -> None:
        if field is not None:
            field.append(text)

    def end(name: str) -> None:
        nonlocal point, field
        name = local(name)
        if point is not None and field is not None and name == tag:
            point[tag] = "".join(field).strip()
            field = None
        elif name == "trkpt" and point is not None:
            rows.append(_gpx_row(path, point))
            point = None

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CharacterDataHandler = chars
    try:
        parser.Parse(data, True)
    except expat.ExpatError as exc:
        raise ValueError(f"{path}:{exc.lineno}: not GPX: {expat.ErrorString(exc.code)}") from None
    points = [r for r in rows if math.isfinite(r[3])]
    if rows and not points:
        raise ValueError(f"{path}: no <ele> in any track point: the track has no altitude")
    return _fixes(path, points)


def _gpx_row(path: Path, p: dict[str, object]) -> tuple[float, float, float, float, float]:
    line = int(p["line"])  # type: ignore[call-overload]
    if "time" not in p:
        raise ValueError(f"{path}:{line}: <trkpt> without <time>: it cannot be put on the log")
    try:
        t = _parse_time(str(p["time"]))
    except ValueError:
        raise ValueError(f"{path}:{line}: <time> {p['time']!r} is not ISO 8601") from None
    ele = p.get("ele")
    alt = _number(path, line, "<ele>", str(ele), -1000.0, 20000.0) if ele else math.nan
    fix = str(p.get("fix", "3d")).lower()
    if fix not in GPX_FIX:
        raise ValueError(f"{path}:{line}: <fix> {fix!r}: one of {', '.join(GPX_FIX)}")
    return (t, float(p["lat"]), float(p["lon"]), alt, GPX_FIX[fix])  # type: ignore[arg-type]


# -- NMEA ----------------------------------------------------------------------------------


@dataclass
class _NmeaCounts:
    bad_checksum: int = 0
    other: int = 0


def _checksum_ok(body: str, given: str) -> bool:
    x = 0
    for ch in body:
        x ^= ord(ch)
    try:
        return x == int(given, 16)
    except ValueError:
        return False


def _coord(path: Path, line: int, value: str, hemi: str, degree_digits: int) -> float:
    """ddmm.mmmm / dddmm.mmmm with N/S, E/W -> signed degrees."""
    if len(value) < degree_digits + 2 or hemi not in ("N", "S", "E", "W"):
        raise ValueError(f"{path}:{line}: position {value!r},{hemi!r} is not ddmm.mmmm,N/S/E/W")
    deg = _number(path, line, "degrees", value[:degree_digits], 0.0, 180.0)
    minutes = _number(path, line, "minutes", value[degree_digits:], 0.0, 60.0)
    x = deg + minutes / 60.0
    return -x if hemi in ("S", "W") else x


def _time_of_day(path: Path, line: int, text: str) -> float:
    if len(text) < 6:
        raise ValueError(f"{path}:{line}: time {text!r} is not hhmmss.ss")
    h = _number(path, line, "hours", text[:2], 0, 23)
    m = _number(path, line, "minutes", text[2:4], 0, 59)
    s = _number(path, line, "seconds", text[4:], 0, 60.999)
    return 3600.0 * h + 60.0 * m + s


def _read_nmea(path: Path, text: str) -> GnssFixes:
    counts = _NmeaCounts()
    sentences: list[tuple[int, str, list[str]]] = []
    for line, raw in enumerate(io.StringIO(text), start=1):
        s = raw.strip()
        if not s.startswith("$") or "*" not in s:
            counts.other += bool(s)
            continue
        body, _, given = s[1:].partition("*")
        if not _checksum_ok(body, given[:2]):
            counts.bad_checksum += 1
            continue
        f = body.split(",")
        kind = f[0][2:] if len(f[0]) == 5 else ""
        if kind in ("GGA", "RMC"):
            sentences.append((line, kind, f))
    # the dates: RMC's (a GGA takes the nearest one's, the one before it if any)
    rmc_lines: list[int] = []
    rmc_epochs: list[float] = []
    for line, kind, f in sentences:
        if kind == "RMC" and len(f) > 9 and f[1] and len(f[9]) == 6:
            d = f[9]
            try:
                day = date(2000 + int(d[4:6]), int(d[2:4]), int(d[0:2]))
            except ValueError:
                raise ValueError(f"{path}:{line}: RMC date {d!r} is not ddmmyy") from None
            midnight = datetime(day.year, day.month, day.day, tzinfo=UTC).timestamp()
            rmc_lines.append(line)
            rmc_epochs.append(midnight + _time_of_day(path, line, f[1]))
    rows: list[tuple[float, float, float, float, float]] = []
    last_tod = -math.inf
    rollover = 0
    for line, kind, f in sentences:
        if kind != "GGA":
            continue
        if len(f) < 10:
            raise ValueError(f"{path}:{line}: GGA with {len(f)} fields, 10 needed")
        quality = _number(path, line, "fix quality", f[6] or "0", 0, 9)
        tod = _time_of_day(path, line, f[1]) if f[1] else math.nan
        if quality == 0 or not (f[2] and f[4] and f[9]) or not math.isfinite(tod):
            continue  # no fix: no position to read
        if rmc_epochs:
            k = max(0, int(np.searchsorted(rmc_lines, line, side="right")) - 1)
            ref = rmc_epochs[k]
            t = ref - (ref % 86400.0) + tod  # the RMC's day, this time of day
            t += 86400.0 * round((ref - t) / 86400.0)  # across midnight from the RMC
        else:  # seconds of the day, counted on past midnight
            rollover += tod < last_tod - 43200.0
            t = tod + 86400.0 * rollover
        last_tod = tod
        lat = _coord(path, line, f[2], f[3], 2)
        lon = _coord(path, line, f[4], f[5], 3)
        alt = _number(path, line, "altitude", f[9], -1000.0, 20000.0)
        rows.append((t, lat, lon, alt, quality))
    if not rows:
        raise ValueError(
            f"{path}: no GGA sentence with a fix ({counts.bad_checksum} with a bad checksum, "
            f"{counts.other} other lines)"
        )
    return _fixes(path, rows)


# -- CSV -----------------------------------------------------------------------------------


def _read_csv(path: Path, text: str) -> GnssFixes:
    reader = csv.DictReader(io.StringIO(text))
    cols = set(reader.fieldnames or ())
    need = {"latitude_deg", "longitude_deg", "altitude_m"}
    if not need <= cols or not ({"t_s", "time"} & cols):
        raise ValueError(
            f"{path}:1: expected CSV columns t_s (or time), latitude_deg, longitude_deg, "
            f"altitude_m [, fix]; got {', '.join(reader.fieldnames or ()) or 'none'}"
        )
    rows = []
    for r in reader:
        line = reader.line_num
        if "t_s" in cols:
            t = _number(path, line, "t_s", r["t_s"] or "", -1e12, 1e12)
        else:
            try:
                t = _parse_time(r["time"] or "")
            except ValueError:
                raise ValueError(f"{path}:{line}: time {r['time']!r} is not ISO 8601") from None
        fix = _number(path, line, "fix", r.get("fix") or "1", 0, 15) if "fix" in cols else 1.0
        rows.append((
            t,
            _number(path, line, "latitude_deg", r["latitude_deg"] or "", -90.0, 90.0),
            _number(path, line, "longitude_deg", r["longitude_deg"] or "", -180.0, 180.0),
            _number(path, line, "altitude_m", r["altitude_m"] or "", -1000.0, 20000.0),
            fix,
        ))  # fmt: skip
    return _fixes(path, rows)


# -- on the log's clock ------------------------------------------------------------------


@dataclass(frozen=True)
class Alignment:
    """Where a track sits on the log's clock: log time = track time + offset_s."""

    offset_s: float
    correlation: float  # of track speed and wheel speed at that offset
    how: str  # "same clock" or "speed correlation"

    def format(self, name: str) -> str:
        return (
            f"{name}: track on the log's clock by {self.offset_s:+.2f} s ({self.how}, speed "
            f"correlation {self.correlation:.3f})"
        )


GRID_S = 0.5
MIN_OVERLAP_S = 60.0
MIN_CORRELATION = 0.9


def _track_speed(fixes: GnssFixes, grid: np.ndarray, half_s: float = 1.0) -> np.ndarray:
    """The track's horizontal speed on a time grid: the displacement over +/- half_s
    (a position's noise of decimetres would be metres per second over 0.1 s); NaN where
    that spans a gap of fixes or lies beyond the track."""
    g = fixes.good()
    if len(g) < 3:
        return np.full(len(grid), np.nan)
    e, n = g.east_north_m()
    t0, t1 = grid - half_s, grid + half_s
    v = np.hypot(np.interp(t1, g.t_s, e) - np.interp(t0, g.t_s, e),
                 np.interp(t1, g.t_s, n) - np.interp(t0, g.t_s, n)) / (2.0 * half_s)  # fmt: skip
    gap_before = np.concatenate(([0], np.cumsum(np.diff(g.t_s) > 2.0)))
    k0 = np.clip(np.searchsorted(g.t_s, t0), 0, len(g) - 1)
    k1 = np.clip(np.searchsorted(g.t_s, t1), 0, len(g) - 1)
    bad = (gap_before[k0] != gap_before[k1]) | (t0 < g.t_s[0]) | (t1 > g.t_s[-1])
    return np.where(bad, np.nan, v)


def _xcorr(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalised cross-correlation of a and b (NaN = missing) at every lag L (b[i] with
    a[i + L]), and the overlap (samples) at each lag; lags -(len(b)-1)..len(a)-1."""
    ma, mb = np.isfinite(a), np.isfinite(b)
    x, y = np.where(ma, a, 0.0), np.where(mb, b, 0.0)
    n = len(a) + len(b) - 1
    size = 1 << (n - 1).bit_length()

    def corr(p: np.ndarray, q: np.ndarray) -> np.ndarray:
        r = np.fft.irfft(np.fft.rfft(p, size) * np.conj(np.fft.rfft(q, size)), size)
        return np.concatenate([r[-(len(b) - 1) :] if len(b) > 1 else [], r[: len(a)]])

    fa, fb = ma.astype(float), mb.astype(float)
    cnt = corr(fa, fb)
    sxy = corr(x, y)
    sx, sy = corr(x, fb), corr(fa, y)
    sxx, syy = corr(x * x, fb), corr(fa, y * y)
    c = np.maximum(cnt, 1.0)
    cov = sxy - sx * sy / c
    vx = np.maximum(sxx - sx * sx / c, 1e-12)
    vy = np.maximum(syy - sy * sy / c, 1e-12)
    return cov / np.sqrt(vx * vy), cnt


def align_track(fixes: GnssFixes, t_s: np.ndarray, speed_mps: np.ndarray) -> Alignment:
    """The offset that puts the track on the log's clock (see the module docstring);
    ValueError when no offset makes the speeds agree."""
    g = fixes.good()
    if len(g) < 10 or len(t_s) < 10:
        raise ValueError("too few fixes or speed samples to put the track on the log")
    log_grid = np.arange(t_s[0], t_s[-1], GRID_S)
    v_log = np.interp(log_grid, t_s, np.abs(speed_mps))
    overlap = min(t_s[-1], g.t_s[-1]) - max(t_s[0], g.t_s[0])
    same = overlap >= 0.5 * (t_s[-1] - t_s[0])
    reach = 10.0 if same else None
    tr_grid = np.arange(g.t_s[0], g.t_s[-1], GRID_S)
    v_tr = _track_speed(g, tr_grid)
    rho, cnt = _xcorr(v_log, v_tr)
    lags = np.arange(-(len(v_tr) - 1), len(v_log))
    # offset: log time = track time + offset; b[i] (track at tr_grid[i]) with a[i + L]
    offsets = log_grid[0] - tr_grid[0] + lags * GRID_S
    ok = cnt * GRID_S >= min(MIN_OVERLAP_S, 0.5 * (t_s[-1] - t_s[0]))
    if reach is not None:
        ok &= np.abs(offsets) <= reach
    if not ok.any():
        raise ValueError("the track and the log do not overlap by a minute at any offset")
    score = np.where(ok, rho, -np.inf)
    i = int(np.argmax(score))
    best = float(score[i])
    off = float(offsets[i])
    if 0 < i < len(score) - 1 and np.isfinite(score[i - 1]) and np.isfinite(score[i + 1]):
        den = score[i - 1] - 2.0 * best + score[i + 1]  # parabola through the peak
        if den < 0:
            off += 0.5 * float(score[i - 1] - score[i + 1]) / float(den) * GRID_S
    if best < MIN_CORRELATION:
        raise ValueError(
            f"the track's speed matches the wheel speed at no offset (best correlation "
            f"{best:.2f} at {off:+.1f} s; {MIN_CORRELATION} needed): not this drive's track?"
        )
    return Alignment(off, best, "same clock" if same else "speed correlation")
