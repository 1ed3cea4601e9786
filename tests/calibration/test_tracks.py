"""Tests for gradientd.calibration.tracks: GPX, NMEA and CSV tracks read (and refused with
the file and line named), a sidecar found by name, a track put on a log's clock."""

from __future__ import annotations

import math
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest

from gradientd.calibration.tracks import align_track, read_track, sidecar_track

T0 = datetime(2024, 5, 1, 10, 15, 30, tzinfo=UTC).timestamp()


def nmea(body: str) -> str:
    x = 0
    for ch in body:
        x ^= ord(ch)
    return f"${body}*{x:02X}"


def ddmm(x: float, digits: int) -> str:
    d = int(abs(x))
    return f"{d:0{digits}d}{(abs(x) - d) * 60.0:07.4f}"


def gga(t: float, lat: float, lon: float, alt: float, q: int = 1, talker: str = "GP") -> str:
    tm = datetime.fromtimestamp(t, UTC)
    hms = f"{tm:%H%M%S}.{round(tm.microsecond / 1e4):02d}"
    ns, ew = ("N" if lat >= 0 else "S"), ("E" if lon >= 0 else "W")
    return nmea(f"{talker}GGA,{hms},{ddmm(lat, 2)},{ns},{ddmm(lon, 3)},{ew},{q},09,0.9,"
                f"{alt:.1f},M,47.0,M,,")  # fmt: skip


def rmc(t: float) -> str:
    tm = datetime.fromtimestamp(t, UTC)
    return nmea(f"GPRMC,{tm:%H%M%S}.00,A,5212.0000,N,00136.0000,W,0.0,0.0,{tm:%d%m%y},,,A")


def gpx(points: list[str]) -> str:
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<gpx version="1.1" creator="test" xmlns="http://www.topografix.com/GPX/1/1">\n'
        "<trk><trkseg>\n" + "\n".join(points) + "\n</trkseg></trk>\n</gpx>\n"
    )


def trkpt(t: float, lat: float, lon: float, ele: float | None = 100.0, fix: str = "") -> str:
    tm = datetime.fromtimestamp(t, UTC).isoformat().replace("+00:00", "Z")
    e = f"<ele>{ele:.2f}</ele>" if ele is not None else ""
    f = f"<fix>{fix}</fix>" if fix else ""
    return f'  <trkpt lat="{lat:.7f}" lon="{lon:.7f}">{e}<time>{tm}</time>{f}</trkpt>'


def test_gpx(tmp_path: Path) -> None:
    p = tmp_path / "drive.gpx"
    pts = [trkpt(T0 + 0.1 * k, 52.2 + 1e-5 * k, -1.6, 100.0 + 0.1 * k) for k in range(50)]
    pts[10] = trkpt(T0 + 1.0, 52.2001, -1.6, 101.0, fix="none")
    p.write_text(gpx(pts))
    fx = read_track(p)
    assert len(fx) == 50
    assert fx.t_s[0] == pytest.approx(T0)
    assert fx.alt_m[49] == pytest.approx(104.9)
    assert fx.fix[10] == 0.0 and len(fx.good()) == 49


@pytest.mark.parametrize(
    ("point", "message"),
    [
        ('  <trkpt lat="52.2"><ele>1</ele><time>2024-05-01T10:00:00Z</time></trkpt>',
         "without lat and lon"),
        ('  <trkpt lat="52.2" lon="-1.6"><ele>1</ele></trkpt>', "without <time>"),
        ('  <trkpt lat="52.2" lon="-1.6"><ele>high</ele><time>2024-05-01T10:00:00Z</time>'
         "</trkpt>", "<ele> 'high' is not a number"),
        ('  <trkpt lat="95" lon="-1.6"><ele>1</ele><time>2024-05-01T10:00:00Z</time></trkpt>',
         "lat 95 outside"),
        ('  <trkpt lat="52.2" lon="-1.6"><ele>1</ele><time>noon</time></trkpt>',
         "not ISO 8601"),
        ("  <trkpt lat='52.2' lon='-1.6'><ele>1</ele>", "not GPX"),
    ],
)  # fmt: skip
def test_gpx_bad_input_names_file_and_line(tmp_path: Path, point: str, message: str) -> None:
    p = tmp_path / "bad.gpx"
    good = [trkpt(T0 + k, 52.2, -1.6) for k in range(3)]
    p.write_text(gpx([*good, point, *good]))
    with pytest.raises(ValueError, match=message) as exc:
        read_track(p)
    text = str(exc.value)
    assert text.startswith(f"{p}:") and "\n" not in text
    if "not GPX" not in message:
        assert text.startswith(f"{p}:7:")  # the bad point's line


def test_gpx_without_elevation(tmp_path: Path) -> None:
    p = tmp_path / "flat.gpx"
    p.write_text(gpx([trkpt(T0 + k, 52.2, -1.6, ele=None) for k in range(20)]))
    with pytest.raises(ValueError, match="no altitude"):
        read_track(p)


def test_nmea(tmp_path: Path) -> None:
    lines = []
    for k in range(40):
        t = T0 + 0.1 * k
        lines += [gga(t, 52.2 + 1e-5 * k, -1.6, 120.0 + 0.1 * k, q=2, talker="GN"), rmc(t)]
    lines[4] = lines[4][:-2] + "00"  # a bad checksum: skipped
    lines.insert(7, "garbage from the serial line")
    no_fix = gga(T0 + 0.35, 0.0, 0.0, 0.0, q=0)
    lines.insert(9, no_fix.replace(",0000.0000,N,00000.0000,E,", ",,,,,"))  # no position
    p = tmp_path / "drive.nmea"
    p.write_text("\n".join(lines) + "\n")
    fx = read_track(p)
    assert len(fx) == 39  # one lost to its checksum
    assert fx.t_s[0] == pytest.approx(T0, abs=0.01)
    assert fx.lat_deg[-1] == pytest.approx(52.2 + 39e-5, abs=1e-7)
    assert fx.lon_deg[0] == pytest.approx(-1.6, abs=1e-7)
    assert fx.alt_m[0] == pytest.approx(120.0)
    assert set(fx.fix) == {2.0}


def test_nmea_without_dates_counts_seconds_of_the_day(tmp_path: Path) -> None:
    p = tmp_path / "gga.nmea"
    p.write_text("\n".join(gga(T0 + k, 52.2, -1.6, 100.0) for k in range(5)) + "\n")
    fx = read_track(p)
    assert fx.t_s[0] == pytest.approx((10 * 60 + 15) * 60 + 30, abs=0.01)


@pytest.mark.parametrize(
    ("sentence", "message"),
    [
        (nmea("GPGGA,101530.00,52xx.000,N,00136.0000,W,1,09,0.9,100.0,M,47.0,M,,"),
         "is not a number"),
        (nmea("GPGGA,101530.00,5212.0000,X,00136.0000,W,1,09,0.9,100.0,M,47.0,M,,"),
         "is not ddmm.mmmm"),
        (nmea("GPGGA,101530.00,5212.0000,N"), "GGA with 4 fields"),
        (nmea("GPGGA,1015,5212.0000,N,00136.0000,W,1,09,0.9,100.0,M,47.0,M,,"),
         "is not hhmmss"),
        (nmea("GPRMC,101530.00,A,5212.0000,N,00136.0000,W,0.0,0.0,991324,,,A"),
         "is not ddmmyy"),
    ],
)  # fmt: skip
def test_nmea_bad_input_names_file_and_line(tmp_path: Path, sentence: str, message: str) -> None:
    p = tmp_path / "bad.nmea"
    good = [gga(T0 + k, 52.2, -1.6, 100.0) for k in range(3)]
    p.write_text("\n".join([*good, sentence, *good]) + "\n")
    with pytest.raises(ValueError, match=message) as exc:
        read_track(p)
    assert str(exc.value).startswith(f"{p}:4:")


def test_nmea_with_nothing_usable(tmp_path: Path) -> None:
    p = tmp_path / "empty.nmea"
    p.write_text("$GPGGA,garbage*00\nhello\n")
    with pytest.raises(ValueError, match=r"no GGA sentence with a fix \(1 with a bad checksum"):
        read_track(p)


def test_csv(tmp_path: Path) -> None:
    p = tmp_path / "drive.track.csv"
    rows = ["t_s,latitude_deg,longitude_deg,altitude_m,fix"]
    rows += [f"{0.1 * k:.1f},{52.2 + 1e-5 * k:.7f},-1.6,{100 + k},{0 if k == 3 else 1}"
             for k in range(30)]  # fmt: skip
    p.write_text("\n".join(rows) + "\n")
    fx = read_track(p)
    assert len(fx) == 30 and len(fx.good()) == 29
    p2 = tmp_path / "iso.csv"
    p2.write_text(
        "time,latitude_deg,longitude_deg,altitude_m\n"
        "2024-05-01T10:15:30Z,52.2,-1.6,100\n"
        "2024-05-01T10:15:31.5Z,52.2,-1.6,101\n"
    )
    assert read_track(p2).t_s[1] == pytest.approx(T0 + 1.5)


@pytest.mark.parametrize(
    ("text", "line", "message"),
    [
        ("t_s,lat,lon\n0,1,2\n", 1, "expected CSV columns"),
        ("t_s,latitude_deg,longitude_deg,altitude_m\n0,52,-1,100\n1,52,-1,x\n", 3,
         "altitude_m 'x' is not a number"),
        ("t_s,latitude_deg,longitude_deg,altitude_m\n0,52,-1,100\n1,52,-200,100\n", 3,
         "longitude_deg -200 outside"),
        ("time,latitude_deg,longitude_deg,altitude_m\nsoon,52,-1,100\n", 2, "not ISO 8601"),
    ],
)  # fmt: skip
def test_csv_bad_input_names_file_and_line(
    tmp_path: Path, text: str, line: int, message: str
) -> None:
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(ValueError, match=message) as exc:
        read_track(p)
    assert str(exc.value).startswith(f"{p}:{line}:")


def test_a_missing_track_is_an_os_error(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        read_track(tmp_path / "nowhere.gpx")
    with pytest.raises(OSError, match="directory"):
        read_track(tmp_path)


def test_sidecar_by_name(tmp_path: Path) -> None:
    log = tmp_path / "commute.log"
    log.write_text("")
    assert sidecar_track(log) is None
    (tmp_path / "commute.nmea").write_text("")
    assert sidecar_track(log) == tmp_path / "commute.nmea"
    (tmp_path / "commute.gpx").write_text("")
    assert sidecar_track(log) == tmp_path / "commute.gpx"  # GPX first


def speed_profile(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A town drive's wheel speed at 50 Hz: launches, cruising, stops."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 400.0, 0.02)
    target = np.repeat(rng.uniform(0.0, 16.0, 40), len(t) // 40 + 1)[: len(t)]
    target[target < 4.0] = 0.0  # stops
    v = np.zeros(len(t))
    for i in range(1, len(t)):
        v[i] = v[i - 1] + np.clip(target[i] - v[i - 1], -2.5 * 0.02, 1.5 * 0.02)
    return t, v


def track_of(t: np.ndarray, v: np.ndarray, t_start: float, seed: int):
    from gradientd.calibration.gnss import GnssFixes

    rng = np.random.default_rng(seed)
    s = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))))
    tf = np.arange(0.0, t[-1], 0.1)
    sf = np.interp(tf, t, s)
    heading = sf / 300.0  # a wide curve
    east = np.cumsum(np.sin(heading) * np.diff(sf, prepend=0.0)) + rng.normal(0, 0.3, len(tf))
    north = np.cumsum(np.cos(heading) * np.diff(sf, prepend=0.0)) + rng.normal(0, 0.3, len(tf))
    lat = 52.2 + np.degrees(north / 6_375_410.0)
    lon = -1.6 + np.degrees(east / (6_391_320.0 * math.cos(math.radians(52.2))))
    return GnssFixes(tf + t_start, lat, lon, np.full(len(tf), 100.0), np.ones(len(tf)))


def test_align_a_track_to_a_log_stamped_from_zero() -> None:
    t, v = speed_profile(1)
    # the track in UTC, the log's clock from 0 at its first frame
    fx = track_of(t, v, T0, 2)
    a = align_track(fx, t, v)
    assert a.how == "speed correlation"
    assert a.offset_s == pytest.approx(-T0, abs=0.1)
    assert a.correlation > 0.95
    assert "speed correlation" in a.format("drive.log")


def test_align_on_the_same_clock_finds_a_logger_error() -> None:
    t, v = speed_profile(3)
    fx = track_of(t, v, T0 - 2.4, 4)  # the GNSS logger's clock 2.4 s behind
    a = align_track(fx, t + T0, v)
    assert a.how == "same clock"
    assert a.offset_s == pytest.approx(2.4, abs=0.1)


def test_align_refuses_another_drives_track() -> None:
    t, v = speed_profile(5)
    t2, v2 = speed_profile(6)
    with pytest.raises(ValueError, match="not this drive's track"):
        align_track(track_of(t2, v2, T0, 7), t, v)
