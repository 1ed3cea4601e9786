"""gradientd map: map-matching onto the driven road, combining by sigma, the outputs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from fleetkit import CONFIG

from gradientd.commands.cli import main
from gradientd.fleet import mapmatch, roadmap

ROUTE_S = 150.0


@pytest.fixture(scope="module")
def route(tmp_path_factory):
    """Two runs of the same hilly route (other driver, load, traffic, GNSS errors), with
    GNSS on the bus, through gradientd batch."""
    root = tmp_path_factory.mktemp("route")
    assert main(["simulate", "--scenario", "hilly_route", "--route-seed", "3", "--runs", "2",
                 "--duration", str(ROUTE_S), "--out", str(root / "logs")]) == 0  # fmt: skip
    out = root / "fleet"
    assert main(["batch", str(root / "logs"), "--out", str(out), "--config", str(CONFIG),
                 "--jobs", "2", "--quiet"]) == 0  # fmt: skip
    return root, out


def tracks_of(out: Path):
    tracks, proj = [], None
    for f in sorted((out / "drives").glob("*.parquet")):
        t, proj = mapmatch.track_from_table(f.stem, pq.read_table(f), proj)
        tracks.append(t)
    return tracks, proj


@pytest.mark.slow
def test_batch_carries_the_gnss_position_of_each_estimate(route) -> None:
    _, out = route
    table = pq.read_table(out / "drives" / "hilly_route-run0.parquet")
    for c in ("latitude_deg", "longitude_deg", "altitude_m", "gnss_fix", "gnss_age_s"):
        assert c in table.column_names
    lat = table.column("latitude_deg").to_numpy(zero_copy_only=False)
    age = table.column("gnss_age_s").to_numpy(zero_copy_only=False)
    assert np.isfinite(lat[100:]).all() and 50 < np.nanmean(lat) < 55  # the English Midlands
    assert np.nanmin(age) >= 0.0 and np.nanmedian(age) < 0.11  # a 10 Hz receiver


@pytest.mark.slow
def test_each_estimate_is_placed_on_the_road_within_the_gnss_error(route) -> None:
    """Against the truth: the arc length each estimate is given (lag removed) vs the car's
    true position at that time projected onto the same centre line."""
    root, out = route
    tracks, proj = tracks_of(out)
    opt = mapmatch.MatchSettings(lag_s=0.0)  # compare positions at the estimates' times
    line = mapmatch.build_centre_line(tracks, opt)
    for track in tracks:
        truth = np.genfromtxt(root / "logs" / f"{track.name}.truth.csv", delimiter=",",
                              names=True)  # fmt: skip
        lat = np.interp(track.t_s, truth["t_s"], truth["latitude_deg"])
        lon = np.interp(track.t_s, truth["t_s"], truth["longitude_deg"])
        dist = np.interp(track.t_s, truth["t_s"], truth["distance_m"])
        east, north = proj.to_en(lat, lon)
        true_s = roadmap.place_on_line(line, east, north, dist, 15.0)
        err = track.s_m - true_s
        err = err[np.isfinite(err)]
        assert err.size > 0.8 * track.t_s.size
        assert np.sqrt(np.mean(err**2)) < 3.0, track.name  # GNSS: a metre or two per axis


def test_one_drive_map_equals_that_drives_estimate(route) -> None:
    _, out = route
    tracks, proj = tracks_of(out)
    line = mapmatch.build_centre_line(tracks[:1], mapmatch.MatchSettings())
    rm = roadmap.build_map(tracks[:1], line, proj, 10.0, min_estimates=1)
    t = tracks[0]
    for k in np.flatnonzero(rm.covered)[::7]:
        inside = t.valid & (t.s_m >= k * 10.0) & (t.s_m < (k + 1) * 10.0)
        assert rm.grade_deg[k] == pytest.approx(np.mean(t.grade_deg[inside]), abs=1e-12)
        assert rm.n_drives[k] == 1 and np.isnan(rm.spread_deg[k])


def test_sigma_weights_and_equal_weights() -> None:
    """Two drives over one segment: inverse-variance mean with sigmas, plain mean without."""

    def track(g: float, sigma: float) -> mapmatch.DriveTrack:
        n = 20
        t = np.arange(n, dtype=float)
        tr = mapmatch.DriveTrack("x", t, np.full(n, g), np.ones(n, bool), np.full(n, sigma),
                                 np.ones(n), t, t, t, t)  # fmt: skip
        tr.s_m = np.linspace(0.5, 9.5, n)
        return tr

    line = mapmatch.CentreLine(np.arange(0.0, 11.0), np.arange(0.0, 11.0), np.zeros(11))
    proj = mapmatch.Projection(52.0, -1.5)
    pair = [track(1.0, 0.1), track(2.0, 0.2)]
    rm = roadmap.build_map(pair, line, proj, 10.0, robust=False)
    mean = (1 / 0.01 + 2 / 0.04) / (1 / 0.01 + 1 / 0.04)
    assert rm.grade_deg[0] == pytest.approx(mean)
    assert rm.sigma_deg[0] == pytest.approx(1 / np.sqrt(1 / 0.01 + 1 / 0.04))
    # with the consensus (the default): the same mean, the sigma widened by the Birge ratio
    # (two drives 1 deg apart do not know the grade to 0.09 deg)
    rm = roadmap.build_map(pair, line, proj, 10.0)
    chi2 = (1.0 - mean) ** 2 / 0.01 + (2.0 - mean) ** 2 / 0.04
    assert rm.grade_deg[0] == pytest.approx(mean)
    assert rm.sigma_deg[0] == pytest.approx(np.sqrt(chi2) / np.sqrt(1 / 0.01 + 1 / 0.04))
    rm = roadmap.build_map([track(1.0, 0.0), track(2.0, 0.0)], line, proj, 10.0)
    assert rm.grade_deg[0] == pytest.approx(1.5)
    assert rm.spread_deg[0] == pytest.approx(np.std([1.0, 2.0], ddof=1))
    assert rm.sigma_deg[0] == pytest.approx(rm.spread_deg[0] / np.sqrt(2))


@pytest.mark.slow
def test_map_command_writes_geojson_parquet_png_and_accuracy(route, tmp_path, capsys) -> None:
    root, out = route
    truth = root / "logs" / "hilly_route-run0.truth.csv"
    assert main(["map", str(out), "--out", str(tmp_path), "--truth", str(truth), "--plot"]) == 0
    text = capsys.readouterr().out
    assert "drives | segments | RMS error deg" in text and "\n2 | " in text
    doc = json.loads((tmp_path / "map.geojson").read_text())
    assert doc["type"] == "FeatureCollection" and len(doc["features"]) > 50
    f = doc["features"][10]
    assert f["geometry"]["type"] == "LineString"
    lon, lat = f["geometry"]["coordinates"][0]
    assert 50 < lat < 55 and -5 < lon < 2  # RFC 7946 order: longitude first
    assert set(f["properties"]) >= {"grade_deg", "sigma_deg", "n_drives", "spread_deg"}
    table = pq.read_table(tmp_path / "map.parquet").to_pylist()
    covered = [r for r in table if r["n_drives"] > 0]
    assert covered and all(r["truth_grade_deg"] is not None for r in covered[5:-5])
    err = np.array([r["grade_deg"] - r["truth_grade_deg"] for r in covered[5:-5]])
    assert np.sqrt(np.nanmean(err**2)) < 1.0  # an estimate, matched to the right place
    assert (tmp_path / "map.png").stat().st_size > 10_000


def _hill_track(offset_deg: float, scale: float, source: int, seed: int):
    """A 3 km drive over hills (+/-3 deg, 16 m of relief) whose estimates are the truth
    scaled and shifted, with a GNSS altitude of the true elevation plus metres of noise."""
    rng = np.random.default_rng(seed)
    seg = 10.0
    k = np.arange(300)
    truth = 3.0 * np.sin(2 * np.pi * k / 100)
    s_est = np.repeat(k * seg, 4) + np.tile([1.0, 3.5, 6.0, 8.5], k.size)
    est = scale * np.repeat(truth, 4) + offset_deg
    n = est.size
    t = np.arange(n, dtype=float)
    track = mapmatch.DriveTrack("hill", t, est, np.ones(n, bool), np.full(n, 0.1),
                                np.ones(n), s_est, s_est, s_est, np.zeros(n))  # fmt: skip
    track.s_m = s_est
    track.source = np.full(n, source, dtype=np.int8)
    s_fix = np.arange(0.0, k.size * seg, 2.0)
    h = np.concatenate([[0.0], np.cumsum(np.sin(np.radians(truth)) * seg)])
    track.fix_s_m = s_fix
    track.fix_alt_m = 120.0 + np.interp(s_fix, np.arange(h.size) * seg, h)
    track.fix_alt_m += rng.normal(0.0, 0.5, s_fix.size)
    line = mapmatch.CentreLine(np.arange(0.0, 3001.0), np.arange(0.0, 3001.0), np.zeros(3001))
    return track, line, truth


def test_altitude_fit_takes_out_an_offset_and_only_an_offset_for_a_fused_drive() -> None:
    """A fused drive 0.2 deg high everywhere (its accelerometer offset as calibrated): the
    offset-only fit finds it, and the map built with the altitude has it removed; a force
    balance's drive (source 0: paper, robust) gets its scale fitted too."""
    proj = mapmatch.Projection(52.0, -1.5)
    track, line, truth = _hill_track(0.2, 1.0, source=1, seed=1)
    m, _, _ = roadmap.drive_segment_means(track, truth.size, 10.0)
    c, b = roadmap.altitude_fit(track, m, m, 10.0, scale=False)
    assert c == 1.0
    assert np.degrees(b) == pytest.approx(-0.2, abs=0.02)
    rm = roadmap.build_map([track], line, proj, 10.0, altitude=True)
    assert rm.altitude_fits[0][0] == 1.0  # fused: the scale is not touched
    assert roadmap.rms(rm.grade_deg - truth) < 0.03
    raw = roadmap.build_map([track], line, proj, 10.0)
    assert roadmap.rms(raw.grade_deg - truth) == pytest.approx(0.2, abs=1e-9)
    # a force balance with a 10 % scale error (a load it does not know or learnt wrong)
    paper, line, truth = _hill_track(0.0, 1.1, source=0, seed=2)
    rm = roadmap.build_map([paper], line, proj, 10.0, altitude=True)
    assert rm.altitude_fits[0][0] == pytest.approx(1 / 1.1, abs=0.02)
    assert roadmap.rms(rm.grade_deg - truth) < 0.05


def test_batch_records_where_each_gradient_came_from(route) -> None:
    """The drive table's `source` column (GradientSource): 0 on this config's force balance."""
    _, out = route
    table = pq.read_table(out / "drives" / "hilly_route-run0.parquet")
    source = table.column("source").to_numpy(zero_copy_only=False)
    valid = table.column("valid").to_numpy(zero_copy_only=False)
    assert source.size == valid.size and set(np.unique(source[valid])) <= {0}
    assert not roadmap.fused(tracks_of(out)[0][0])


def test_the_map_takes_the_lag_matched_estimate() -> None:
    """A fused drive's table carries the trend's lead apart (lead_deg): the map places
    grade_deg - lead_deg where the car was the lag ago, never the prediction."""
    import pyarrow as pa

    n = 5
    cols = {
        "t_s": np.arange(n, dtype=float),
        "grade_deg": np.array([1.0, 2.0, 3.0, 4.0, 5.0]),
        "lead_deg": np.array([0.0, 0.5, -0.5, 0.0, 1.0]),
        "valid": np.ones(n, bool),
        "grade_std_deg": np.full(n, 0.1),
        "source": np.ones(n, np.uint8),
        "speed_mps": np.full(n, 10.0),
        "latitude_deg": np.full(n, 52.0),
        "longitude_deg": np.linspace(-1.5, -1.4999, n),
        "altitude_m": np.full(n, 100.0),
        "gnss_fix": np.ones(n, np.int8),
        "gnss_age_s": np.zeros(n),
    }
    track, _ = mapmatch.track_from_table("x", pa.table(cols), None)
    np.testing.assert_array_equal(track.grade_deg, [1.0, 1.5, 3.5, 4.0, 4.0])
    assert roadmap.fused(track)
    del cols["lead_deg"]  # a table written before the column existed: taken as it is
    track, _ = mapmatch.track_from_table("x", pa.table(cols), None)
    np.testing.assert_array_equal(track.grade_deg, cols["grade_deg"])
