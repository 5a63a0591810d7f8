"""Geodesy round trips and the three GPS readers agreeing on the same fixes."""
from __future__ import annotations

import datetime as dt

import numpy as np
import pytest

from conftest import ORIGIN, VIDEO_START, write_nmea
from stages.errors import InputError
from stages.geodesy import EnuFrame
from stages.gps import read_gps
from stages.trajectory import read_trajectory


@pytest.mark.parametrize("origin", [ORIGIN, EnuFrame(-33.8688, 151.2093, 58.0), EnuFrame(64.1466, -21.9426, 10.0)])
def test_geodetic_enu_geodetic_round_trip_is_within_a_millimetre(origin):
    rng = np.random.default_rng(3)
    e, n, u = rng.uniform(-5000, 5000, 200), rng.uniform(-5000, 5000, 200), rng.uniform(-50, 50, 200)
    lat, lon, alt = origin.to_geodetic(e, n, u)
    e2, n2, u2 = origin.to_enu(lat, lon, alt)
    assert np.max(np.abs(np.stack([e2 - e, n2 - n, u2 - u]))) < 1e-3


def test_enu_is_not_a_flat_earth_approximation():
    # 5 km east the ellipsoid has dropped ~2 m below the tangent plane.
    _, _, u = ORIGIN.to_enu(*ORIGIN.to_geodetic(5000.0, 0.0, 0.0)[:2], ORIGIN.alt)
    assert u == pytest.approx(-5000.0**2 / (2 * 6.378e6), rel=0.01)


def gps_fixture_files(tmp_path):
    t_s = np.arange(0.0, 5.0)
    e, n = 3.0 * t_s, -2.0 * t_s
    lat, lon, alt = ORIGIN.to_geodetic(e, n, np.full_like(e, 1.5))
    times = [VIDEO_START + dt.timedelta(seconds=float(t)) for t in t_s]
    write_nmea(tmp_path / "g.nmea", t_s, e, n)
    points = "".join(
        f'<trkpt lat="{la:.9f}" lon="{lo:.9f}"><ele>{al:.3f}</ele><time>{tm.strftime("%Y-%m-%dT%H:%M:%SZ")}</time>'
        f"<hdop>1.0</hdop></trkpt>"
        for la, lo, al, tm in zip(lat, lon, alt, times)
    )
    (tmp_path / "g.gpx").write_text(
        '<?xml version="1.0"?><gpx version="1.1" creator="test" xmlns="http://www.topografix.com/GPX/1/1">'
        f"<trk><trkseg>{points}</trkseg></trk></gpx>"
    )
    rows = "".join(f"{tm.isoformat().replace('+00:00', 'Z')},{la:.9f},{lo:.9f},{al:.3f},1.0\n" for la, lo, al, tm in zip(lat, lon, alt, times))
    (tmp_path / "g.csv").write_text("utc,lat,lon,alt,hdop\n" + rows)
    return t_s, e, n


@pytest.mark.parametrize("suffix", ["nmea", "gpx", "csv"])
def test_every_reader_gives_the_same_fixes(tmp_path, suffix):
    t_s, e, n = gps_fixture_files(tmp_path)
    log = read_gps(tmp_path / f"g.{suffix}")
    assert log.format == suffix
    assert np.allclose(log.fixes.utc_s - VIDEO_START.timestamp(), t_s)
    e2, n2, _ = ORIGIN.to_enu(log.fixes.lat, log.fixes.lon, log.fixes.alt)
    assert np.max(np.hypot(e2 - e, n2 - n)) < 0.02  # NMEA carries 1e-5 arc-minutes: ~1.9 cm
    assert np.allclose(log.fixes.hdop, 1.0)


def test_nmea_speed_is_converted_from_knots(tmp_path):
    from conftest import nmea_epoch

    (tmp_path / "s.nmea").write_text(
        "\n".join(nmea_epoch(VIDEO_START, 47.0, 8.0, 400.0, speed_m_s=10.0, course=90.0)
                  + nmea_epoch(VIDEO_START + dt.timedelta(seconds=1), 47.0, 8.0001, 400.0, speed_m_s=10.0))  # fmt: skip
    )
    log = read_gps(tmp_path / "s.nmea")
    assert log.fixes.speed == pytest.approx([10.0, 10.0], abs=0.01)
    assert log.fixes.course[0] == pytest.approx(90.0)


def test_unknown_gps_suffix_is_an_input_error(tmp_path):
    (tmp_path / "g.kml").write_text("<kml/>")
    with pytest.raises(InputError, match="unknown GPS file type"):
        read_gps(tmp_path / "g.kml")


def test_trajectory_csv_derives_heading_and_speed(tmp_path):
    t = np.linspace(0, 10, 101)
    x, y = 10 * np.cos(t / 10) * 10, 10 * np.sin(t / 10) * 10
    (tmp_path / "t.csv").write_text("t_s,x,y\n" + "".join(f"{a},{b},{c}\n" for a, b, c in zip(t, x, y)))
    traj = read_trajectory(tmp_path / "t.csv")
    assert np.allclose(traj.speed[1:-1], 10.0, rtol=1e-3)
    assert np.allclose(traj.yaw[1:-1], t[1:-1] / 10 + np.pi / 2, atol=1e-3)


def test_trajectory_gpx_is_put_in_the_given_frame(tmp_path):
    t_s, e, n = gps_fixture_files(tmp_path)
    traj = read_trajectory(tmp_path / "g.gpx", ORIGIN)
    assert np.allclose(traj.t_s, t_s)
    assert np.max(np.hypot(traj.x - e, traj.y - n)) < 1e-3
