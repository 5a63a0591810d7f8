"""Bad GPS logs (NMEA, GPX, CSV). A bad record is a data fault: skipped (or its value made
unknown), counted in ingest/stats.json, and survived. A log left with no usable fix is an input
error: one line naming the file, exit 2, no ingest output."""
from __future__ import annotations

import datetime as dt
import json
from pathlib import Path

import numpy as np
import pynmea2
import pytest

from conftest import ORIGIN, VIDEO_START, assert_clean_failure, nmea_epoch, write_nmea
from stages.gps import read_gps

BASE_T_S = np.arange(-1.0, 2.0, 0.5)
"""make_clip's fixes: six, every half second around its 1 s video."""
EXTRA_T_S = 0.25
"""The time of the one faulty record each test adds, inside the video."""
LAT, LON = "4722.61400", "00832.50200"  # the origin, 47.3769 N 8.5417 E, as NMEA (d)ddmm.mmmm


def ingest(cli, clip: Path, out: Path):
    return cli("--quiet", "run", clip, "--out", out, "--until", "ingest")


def stats(out: Path) -> dict:
    return json.loads((out / "ingest" / "stats.json").read_text())


def gps_table(out: Path) -> np.ndarray:
    return np.genfromtxt(out / "ingest" / "gps.csv", delimiter=",", names=True)


def assert_refused(cli, clip: Path, tmp_path: Path, *fragments: str) -> None:
    out = tmp_path / "out"
    assert_clean_failure(ingest(cli, clip, out), *fragments)
    assert not (out / "ingest").exists()
    assert not list(out.glob(".ingest*"))


def survives(cli, clip: Path, tmp_path: Path, counter: str, count: int, fixes: int) -> Path:
    """Ingest succeeds, counting ``count`` faults of ``counter`` and keeping ``fixes`` fixes."""
    out = tmp_path / "out"
    result = ingest(cli, clip, out)
    assert result.code == 0, result.lines
    found = stats(out)
    assert found["gps_faults"][counter] == count, found["gps_faults"]
    assert found["gps_fixes"] == fixes
    return out


# -- NMEA -------------------------------------------------------------------------------------
EXTRA_TIME = (VIDEO_START + dt.timedelta(seconds=EXTRA_T_S)).strftime("%H%M%S.%f")[:9]


def rmc(time=EXTRA_TIME, status="A", lat=LAT, ns="N", lon=LON, ew="E", speed="0.00", course="0.0", date="140526"):
    return str(pynmea2.RMC("GP", "RMC", (time, status, lat, ns, lon, ew, speed, course, date, "", "", "A")))


def gga(time=EXTRA_TIME, lat=LAT, ns="N", lon=LON, ew="E", quality="1", hdop="1.0", alt="408.00"):
    return str(pynmea2.GGA("GP", "GGA", (time, lat, ns, lon, ew, quality, "08", hdop, alt, "M", "0.0", "M", "", "")))


def write_lines(path: Path, lines: list[str]) -> Path:
    path.write_text("\n".join(lines) + "\n")
    return path


def nmea_clip(make_clip, extra_lines):
    clip = make_clip()
    with (clip / "gps.nmea").open("a") as f:
        f.write("\n".join(extra_lines) + "\n")
    return clip


@pytest.mark.parametrize(
    "lines, counter, count, fixes",
    [
        pytest.param([rmc(lat="4761.00000"), gga(lat="4761.00000")], "out_of_range", 2, 6, id="lat_minutes_61"),
        pytest.param([rmc(lon="00860.00000"), gga(lon="00860.00000")], "out_of_range", 2, 6, id="lon_minutes_60"),
        pytest.param([rmc(lat="9100.00000"), gga(lat="9100.00000")], "out_of_range", 1, 6, id="lat_91_deg"),
        pytest.param([rmc(lon="18100.00000"), gga(lon="18100.00000")], "out_of_range", 1, 6, id="lon_181_deg"),
        pytest.param([rmc(date="320526")], "unparsable", 1, 6, id="date_32_may"),
        pytest.param([rmc(date="311326")], "unparsable", 1, 6, id="date_month_13"),
        pytest.param([rmc(date="000526")], "unparsable", 1, 6, id="date_day_0"),
        pytest.param([rmc(time="256199.00")], "unparsable", 1, 6, id="time_25h"),
        pytest.param([rmc(ns="X")], "unparsable", 1, 6, id="hemisphere_x"),
        pytest.param([rmc(lat="47AB.000")], "unparsable", 1, 6, id="lat_not_a_number"),
        pytest.param([rmc(date="320526"), gga()], "unparsable", 1, 7, id="bad_rmc_good_gga_keeps_the_fix"),
        pytest.param([rmc(lat="", ns="", lon="", ew="")], "no_fix", 1, 6, id="no_position"),
        pytest.param([rmc(), gga(hdop="0.0")], "bad_values", 1, 7, id="hdop_0"),
        pytest.param([rmc(), gga(hdop="-1.0")], "bad_values", 1, 7, id="hdop_negative"),
        pytest.param([rmc(), gga(hdop="x")], "bad_values", 1, 7, id="hdop_not_a_number"),
        pytest.param([rmc(speed="-3.0"), gga()], "bad_values", 1, 7, id="speed_negative"),
        pytest.param([rmc(speed="inf"), gga()], "bad_values", 1, 7, id="speed_infinite"),
        pytest.param([rmc(course="-inf"), gga()], "bad_values", 1, 7, id="course_infinite"),
        pytest.param([rmc(), gga(alt="1e9")], "bad_values", 1, 7, id="altitude_in_orbit"),
    ],
)
def test_nmea_data_faults_are_skipped_and_counted(cli, make_clip, tmp_path, lines, counter, count, fixes):
    survives(cli, nmea_clip(make_clip, lines), tmp_path, counter, count, fixes)


def test_a_bad_hdop_is_written_as_unknown(cli, make_clip, tmp_path):
    out = survives(cli, nmea_clip(make_clip, [rmc(), gga(hdop="0.0")]), tmp_path, "bad_values", 1, 7)
    gps = gps_table(out)
    assert np.isnan(gps["hdop"][gps["t_s"] == EXTRA_T_S]).all()
    assert np.isfinite(np.delete(gps["hdop"], np.flatnonzero(gps["t_s"] == EXTRA_T_S))).all()


def test_a_sentence_without_a_position_is_not_put_on_null_island(cli, make_clip, tmp_path):
    out = survives(cli, nmea_clip(make_clip, [rmc(lat="", ns="", lon="", ew="")]), tmp_path, "no_fix", 1, 6)
    assert np.all(np.abs(gps_table(out)["lat"] - ORIGIN.lat) < 0.01)


def test_minutes_of_60_are_not_read_as_the_next_degree(cli, make_clip, tmp_path):
    clip = nmea_clip(make_clip, [rmc(lat="4660.00000"), gga(lat="4660.00000")])
    out = survives(cli, clip, tmp_path, "out_of_range", 2, 6)
    assert EXTRA_T_S not in gps_table(out)["t_s"]


def test_bad_checksums_are_skipped_and_counted(cli, make_clip, tmp_path):
    good = nmea_epoch(VIDEO_START, 47.3769, 8.5417, 408.0)
    corrupted = [line[:-2] + ("00" if line[-2:] != "00" else "11") for line in good]
    clip = nmea_clip(make_clip, corrupted + ["$GPGGA,garbage"])
    survives(cli, clip, tmp_path, "bad_checksum", 3, 6)  # two corrupted sentences and one without a checksum


def test_out_of_order_and_duplicated_fixes_are_sorted_and_dropped(cli, make_clip, tmp_path):
    t_s = np.array([0.0, 0.5, 0.5, 0.25, 0.75, 1.0])
    clip = make_clip()
    write_nmea(clip / "gps.nmea", t_s, 4 * t_s, 0 * t_s)
    out = survives(cli, clip, tmp_path, "duplicate_time", 1, 5)
    assert stats(out)["gps_faults"]["out_of_order"] == 1
    gps = gps_table(out)
    assert np.all(np.diff(gps["t_s"]) > 0)
    assert np.allclose(gps["e"], 4 * gps["t_s"], atol=0.03)


def test_a_gga_only_epoch_past_midnight_takes_the_next_day(tmp_path):
    lines = [rmc(time="235959.50", date="130526"), gga(time="235959.50"), gga(time="000000.50")]
    log = read_gps(write_lines(tmp_path / "midnight.nmea", lines))
    assert np.allclose(np.diff(log.fixes.utc_s), 1.0)


def test_a_gga_only_epoch_out_of_order_keeps_its_day(tmp_path):
    lines = [rmc(time="093001.00"), gga(time="093001.00"), gga(time="093000.00")]
    log = read_gps(write_lines(tmp_path / "late.nmea", lines))
    assert np.allclose(np.diff(log.fixes.utc_s), 1.0)
    assert log.faults.out_of_order == 1


def test_nmea_with_every_fix_out_of_range(cli, make_clip, tmp_path):
    times = [(VIDEO_START + dt.timedelta(seconds=t)).strftime("%H%M%S.00") for t in range(3)]
    lines = [s for t in times for s in (rmc(time=t, lat="9130.00000"), gga(time=t, lat="9130.00000"))]
    assert_refused(cli, make_clip(gps_lines=lines), tmp_path, "gps.nmea", "no valid GPS fix")


def test_nmea_without_a_valid_fix(cli, make_clip, tmp_path):
    lines = nmea_epoch(VIDEO_START, 47.3769, 8.5417, 408.0, quality=0) + ["$GPGSV,1,1,00*79"]
    assert_refused(cli, make_clip(gps_lines=lines), tmp_path, "gps.nmea", "no valid GPS fix")


def test_a_single_fix_is_not_enough(cli, make_clip, tmp_path):
    assert_refused(cli, make_clip(gps_t_s=[0.2]), tmp_path, "gps.nmea", "need at least two")


def test_gps_that_does_not_overlap_the_video(cli, make_clip, tmp_path):
    clip = make_clip(gps_t_s=np.arange(100.0, 110.0))
    assert_refused(cli, clip, tmp_path, "gps.nmea", "does not overlap", "100.0..109.0 s")


# -- GPX --------------------------------------------------------------------------------------
def gpx_point(t_s: float, lat=ORIGIN.lat, lon=ORIGIN.lon, ele: float | None = 408.0, hdop: float | None = 1.0) -> str:
    time = (VIDEO_START + dt.timedelta(seconds=t_s)).isoformat(timespec="milliseconds").replace("+00:00", "Z")
    ele_tag = "" if ele is None else f"<ele>{ele}</ele>"
    hdop_tag = "" if hdop is None else f"<hdop>{hdop}</hdop>"
    return f'<trkpt lat="{lat}" lon="{lon}">{ele_tag}<time>{time}</time>{hdop_tag}</trkpt>'


def write_gpx(path: Path, points: list[str]) -> Path:
    path.write_text(
        '<?xml version="1.0"?><gpx version="1.1" creator="test" xmlns="http://www.topografix.com/GPX/1/1">'
        f"<trk><trkseg>{''.join(points)}</trkseg></trk></gpx>"
    )
    return path


def gpx_clip(make_clip, points: list[str]):
    clip = make_clip(scene_extra={"gps": "gps.gpx"})
    write_gpx(clip / "gps.gpx", points)
    return clip


def base_gpx(**fields) -> list[str]:
    return [gpx_point(t, lat=ORIGIN.lat + 1e-5 * t, **fields) for t in BASE_T_S]


@pytest.mark.parametrize(
    "point, counter, count, fixes",
    [
        pytest.param(gpx_point(EXTRA_T_S, lat=95.0), "out_of_range", 1, 6, id="lat_95"),
        pytest.param(gpx_point(EXTRA_T_S, lon=-200.0), "out_of_range", 1, 6, id="lon_minus_200"),
        pytest.param(gpx_point(EXTRA_T_S, hdop=0.0), "bad_values", 1, 7, id="hdop_0"),
        pytest.param(gpx_point(EXTRA_T_S, hdop=-2.0), "bad_values", 1, 7, id="hdop_negative"),
        pytest.param(gpx_point(EXTRA_T_S, ele=1e7), "bad_values", 1, 7, id="ele_in_orbit"),
        pytest.param(gpx_point(EXTRA_T_S, lat="nan"), "no_fix", 1, 6, id="lat_nan"),
    ],
)
def test_gpx_data_faults_are_skipped_and_counted(cli, make_clip, tmp_path, point, counter, count, fixes):
    survives(cli, gpx_clip(make_clip, [*base_gpx(), point]), tmp_path, counter, count, fixes)


def test_a_gpx_log_without_elevation(cli, make_clip, tmp_path):
    out = survives(cli, gpx_clip(make_clip, base_gpx(ele=None, hdop=None)), tmp_path, "bad_values", 0, 6)
    gps = gps_table(out)
    assert np.isnan(gps["alt"]).all()
    assert np.allclose(gps["u"], 0.0, atol=0.01)  # at the origin's height


def test_a_gpx_log_with_every_point_out_of_range(cli, make_clip, tmp_path):
    clip = gpx_clip(make_clip, [gpx_point(t, lat=95.0) for t in BASE_T_S])
    assert_refused(cli, clip, tmp_path, "gps.gpx", "no valid GPS fix")


def test_a_gpx_log_with_a_single_point(cli, make_clip, tmp_path):
    assert_refused(cli, gpx_clip(make_clip, [gpx_point(0.5)]), tmp_path, "gps.gpx", "need at least two")


def test_a_gpx_log_that_is_not_xml(cli, make_clip, tmp_path):
    clip = make_clip(scene_extra={"gps": "gps.gpx"})
    (clip / "gps.gpx").write_text("<gpx><trk>")
    assert_refused(cli, clip, tmp_path, "gps.gpx", "not a readable GPX file")


# -- CSV --------------------------------------------------------------------------------------
CSV_HEADER = "utc,lat,lon,alt,hdop,speed,course"


def csv_row(t_s: float, **fields) -> str:
    utc = (VIDEO_START + dt.timedelta(seconds=t_s)).isoformat().replace("+00:00", "Z")
    values = {"lat": ORIGIN.lat + 1e-5 * t_s, "lon": ORIGIN.lon, "alt": 408.0, "hdop": 1.0, "speed": 1.1, "course": 0.0}
    values.update(fields)
    columns = ("lat", "lon", "alt", "hdop", "speed", "course")
    return ",".join([str(fields.get("utc", utc)), *(str(values[k]) for k in columns)])


def csv_clip(make_clip, rows: list[str], header: str = CSV_HEADER):
    clip = make_clip(scene_extra={"gps": "gps.csv"})
    (clip / "gps.csv").write_text("\n".join([header, *rows]) + "\n")
    return clip


@pytest.mark.parametrize(
    "fields, counter, count, fixes",
    [
        pytest.param({"lat": 91.0}, "out_of_range", 1, 6, id="lat_91"),
        pytest.param({"lon": -180.5}, "out_of_range", 1, 6, id="lon_minus_180_5"),
        pytest.param({"lat": "inf"}, "out_of_range", 1, 6, id="lat_inf"),
        pytest.param({"lon": "nan"}, "no_fix", 1, 6, id="lon_nan"),
        pytest.param({"hdop": 0.0}, "bad_values", 1, 7, id="hdop_0"),
        pytest.param({"hdop": "inf"}, "bad_values", 1, 7, id="hdop_inf"),
        pytest.param({"speed": -1.0}, "bad_values", 1, 7, id="speed_negative"),
        pytest.param({"course": "inf"}, "bad_values", 1, 7, id="course_inf"),
        pytest.param({"alt": -5000.0}, "bad_values", 1, 7, id="alt_below_any_road"),
        pytest.param({"utc": "yesterday"}, "unparsable", 1, 6, id="utc_not_a_time"),
    ],
)
def test_csv_data_faults_are_skipped_and_counted(cli, make_clip, tmp_path, fields, counter, count, fixes):
    rows = [*(csv_row(t) for t in BASE_T_S), csv_row(EXTRA_T_S, **fields)]
    survives(cli, csv_clip(make_clip, rows), tmp_path, counter, count, fixes)


def test_a_csv_log_with_every_fix_out_of_range(cli, make_clip, tmp_path):
    clip = csv_clip(make_clip, [csv_row(t, lat=123.0) for t in BASE_T_S])
    assert_refused(cli, clip, tmp_path, "gps.csv", "no valid GPS fix")


def test_a_csv_log_without_a_longitude_column(cli, make_clip, tmp_path):
    clip = csv_clip(make_clip, ["2026-05-14T09:30:00Z,47.3769"], header="utc,lat")
    assert_refused(cli, clip, tmp_path, "gps.csv", "missing column(s) ['lon']")
