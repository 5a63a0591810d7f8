"""GPS logs: NMEA 0183 (RMC + GGA), GPX 1.1 and CSV, read into one table of fixes.

Readers are lenient with data faults a real log has (a corrupted sentence, a duplicated or
out-of-order fix, a fix without a position): each is skipped or repaired and counted in
:class:`GpsFaults`. Faults that leave nothing usable are :class:`InputError`.
"""
from __future__ import annotations

import datetime as dt
import re
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import gpxpy
import gpxpy.gpx
import numpy as np
import pynmea2

from stages.artifacts import read_table
from stages.columns import Columns
from stages.config import ALTITUDE_RANGE_M
from stages.errors import InputError

KNOT_M_S = 1852.0 / 3600.0
FORMATS = ("nmea", "gpx", "csv")


@dataclass
class GpsFaults:
    """Counts of the data faults met while reading a log (written to ingest/stats.json)."""

    bad_checksum: int = 0
    """NMEA sentences whose checksum is wrong or missing: skipped."""
    unparsable: int = 0
    """Lines or records that could not be parsed: skipped."""
    no_fix: int = 0
    """Records flagged as having no valid position (RMC status V, GGA quality 0), or giving none: skipped."""
    duplicate_time: int = 0
    """Fixes with a timestamp already seen: the later one dropped."""
    out_of_order: int = 0
    """Fixes earlier than the fix before them in the file: re-sorted."""
    out_of_range: int = 0
    """Fixes with a latitude outside [-90, 90] or a longitude outside [-180, 180] degrees, and NMEA
    sentences whose coordinate minutes reach 60: skipped."""
    bad_values: int = 0
    """Altitudes, HDOPs, speeds or courses given but unusable (not a number, infinite, altitude
    outside ``ALTITUDE_RANGE_M``, HDOP <= 0, speed < 0): taken as unknown (NaN), the fix kept."""


@dataclass
class GpsFixes(Columns):
    """Fixes in time order. ``utc_s`` is POSIX seconds; NaN marks a value the log did not give."""

    utc_s: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray
    """Height above the WGS84 ellipsoid (m)."""
    hdop: np.ndarray
    fix: np.ndarray
    """Fix quality as in GGA (1 GPS, 2 DGPS, 4 RTK fixed, ...); 1 where the log does not say."""
    speed: np.ndarray
    """Speed over ground (m/s)."""
    course: np.ndarray
    """Course over ground (degrees clockwise from true north)."""



@dataclass
class GpsLog:
    fixes: GpsFixes
    format: str
    records: int
    faults: GpsFaults = field(default_factory=GpsFaults)


def _fixes_from_rows(rows: list[dict]) -> GpsFixes:
    names = [f.name for f in fields(GpsFixes)]
    return GpsFixes(*(np.array([r.get(n, np.nan) for r in rows], dtype=float) for n in names))


def _valid_positions(fixes: GpsFixes, faults: GpsFaults) -> GpsFixes:
    """Fixes with a position on the globe; a missing one is no fix, an impossible one out of range."""
    missing = np.isnan(fixes.lat) | np.isnan(fixes.lon)
    faults.no_fix += int(np.sum(missing))
    on_globe = (np.abs(fixes.lat) <= 90) & (np.abs(fixes.lon) <= 180)
    faults.out_of_range += int(np.sum(~missing & ~on_globe))
    return fixes.take(np.flatnonzero(on_globe))


def _unknown_unless(values: np.ndarray, usable: np.ndarray, faults: GpsFaults) -> np.ndarray:
    """``values`` with those given but not ``usable`` made unknown (NaN), counted."""
    bad = ~np.isnan(values) & ~usable
    faults.bad_values += int(np.sum(bad))
    return np.where(bad, np.nan, values)


def _usable_values(fixes: GpsFixes, faults: GpsFaults) -> GpsFixes:
    alt, hdop, speed, course = fixes.alt, fixes.hdop, fixes.speed, fixes.course
    return replace(
        fixes,
        alt=_unknown_unless(alt, (alt >= ALTITUDE_RANGE_M[0]) & (alt <= ALTITUDE_RANGE_M[1]), faults),
        hdop=_unknown_unless(hdop, np.isfinite(hdop) & (hdop > 0), faults),
        speed=_unknown_unless(speed, np.isfinite(speed) & (speed >= 0), faults),
        course=_unknown_unless(course, np.isfinite(course), faults),
    )


def _clean(path: Path, rows: list[dict], fmt: str, records: int, faults: GpsFaults) -> GpsLog:
    """Keep fixes with a possible position, make unusable values unknown, sort fixes by time,
    drop duplicate timestamps, and require at least two fixes."""
    fixes = _valid_positions(_fixes_from_rows(rows), faults)
    if not len(fixes):
        raise InputError(path, f"no valid GPS fix in {records} {fmt.upper()} record(s)")
    fixes = _usable_values(fixes, faults)
    faults.out_of_order += int(np.sum(np.diff(fixes.utc_s) < 0))
    order = np.argsort(fixes.utc_s, kind="stable")
    fixes = fixes.take(order)
    keep = np.concatenate([[True], np.diff(fixes.utc_s) > 0])
    faults.duplicate_time += int(np.sum(~keep))
    fixes = fixes.take(np.flatnonzero(keep))
    if len(fixes) < 2:
        raise InputError(path, f"only {len(fixes)} valid GPS fix(es); need at least two")
    return GpsLog(fixes, fmt, records, faults)


# -- NMEA 0183 --------------------------------------------------------------------------------
HALF_DAY_S = 12 * 3600.0


def _seconds_of_day(time: dt.time) -> float:
    return time.hour * 3600.0 + time.minute * 60.0 + time.second + time.microsecond / 1e6


def _utc_s(date: dt.date, time: dt.time) -> float:
    return dt.datetime.combine(date, time.replace(tzinfo=None), tzinfo=dt.timezone.utc).timestamp()


class _Skip(Exception):
    """A sentence to skip; ``counter`` is the :class:`GpsFaults` field that counts it."""

    def __init__(self, counter: str):
        self.counter = counter


NMEA_DEGREES_MINUTES = re.compile(r"(\d+)(\d\d(?:\.\d*)?)")


def _nmea_degrees(text: str | None, hemisphere: str | None, signs: str) -> float | None:
    """Signed degrees from NMEA ``(d)ddmm.mmmm`` and its hemisphere (``signs``: positive, negative
    letter); None when the sentence gives no position."""
    if not text and not hemisphere:
        return None
    match = NMEA_DEGREES_MINUTES.fullmatch(text or "")
    if not match or hemisphere not in tuple(signs):
        raise _Skip("unparsable")
    minutes = float(match[2])
    if minutes >= 60:  # pynmea2 reads 4761.0 as 48.0167 degrees
        raise _Skip("out_of_range")
    degrees = int(match[1]) + minutes / 60
    return degrees if hemisphere == signs[0] else -degrees


def _number(value, faults: GpsFaults) -> float:
    """A numeric field: NaN when empty; NaN and counted when it is not a number."""
    if value is None or value == "":
        return np.nan
    try:
        return float(value)
    except ValueError:
        faults.bad_values += 1
        return np.nan


def _sentence_fields(kind: str, msg, faults: GpsFaults) -> dict:
    """What one RMC or GGA sentence says, checked (pynmea2 hands back the raw text of a field it
    cannot convert, e.g. the date 320526); raises :class:`_Skip` for a sentence to skip."""
    if not isinstance(msg.timestamp, dt.time):
        raise _Skip("unparsable")
    lat, lon = _nmea_degrees(msg.lat, msg.lat_dir, "NS"), _nmea_degrees(msg.lon, msg.lon_dir, "EW")
    position = {} if lat is None or lon is None else {"lat": lat, "lon": lon}
    if kind == "RMC":
        if msg.datestamp is not None and not isinstance(msg.datestamp, dt.date):
            raise _Skip("unparsable")
        speed_m_s = _number(msg.spd_over_grnd, faults) * KNOT_M_S
        return {**position, "date": msg.datestamp, "valid": msg.status == "A", "speed": speed_m_s,
                "course": _number(msg.true_course, faults)}  # fmt: skip
    if msg.gps_qual is not None and not isinstance(msg.gps_qual, int):
        raise _Skip("unparsable")
    quality = msg.gps_qual or 0
    # GGA gives height above the geoid; ENU needs height above the ellipsoid.
    alt = _number(msg.altitude, faults) + (_number(msg.geo_sep, faults) if msg.geo_sep else 0.0)
    return {**position, "valid": quality > 0, "alt": alt, "hdop": _number(msg.horizontal_dil, faults), "fix": quality}


def read_nmea(path: Path) -> GpsLog:
    """RMC and GGA sentences merged per epoch; checksums verified; GGA gets its date from RMC."""
    faults = GpsFaults()
    epochs: dict[dt.time, dict] = {}  # in order of first appearance
    records = 0
    for line in Path(path).read_text(errors="replace").splitlines():
        line = line.strip()
        if not line.startswith("$"):
            continue
        records += 1
        try:
            msg = pynmea2.parse(line, check=True)
        except pynmea2.ChecksumError:
            faults.bad_checksum += 1
            continue
        except (pynmea2.ParseError, ValueError, TypeError):
            faults.unparsable += 1
            continue
        kind = type(msg).__name__
        if kind not in ("RMC", "GGA"):
            continue
        try:
            said = _sentence_fields(kind, msg, faults)
        except _Skip as skip:
            setattr(faults, skip.counter, getattr(faults, skip.counter) + 1)
            continue
        epoch = epochs.setdefault(msg.timestamp, {"valid": True, "kinds": set(), "duplicated": False})
        if kind in epoch["kinds"]:  # the same epoch logged twice: keep the first
            epoch["duplicated"] = True
            continue
        epoch["kinds"].add(kind)
        _merge_sentence(epoch, kind, said)
    faults.duplicate_time += sum(e["duplicated"] for e in epochs.values())
    return _clean(path, _dated_fixes(path, epochs, faults), "nmea", records, faults)


def _merge_sentence(epoch: dict, kind: str, said: dict) -> None:
    """An epoch takes its date from RMC, and its position from GGA when both give one."""
    epoch["valid"] &= said["valid"]
    if kind == "RMC" and "lat" in epoch:  # the GGA came first
        said = {k: v for k, v in said.items() if k not in ("lat", "lon")}
    epoch.update({k: v for k, v in said.items() if k != "valid"})


def _dated_fixes(path: Path, epochs: dict[dt.time, dict], faults: GpsFaults) -> list[dict]:
    """Valid epochs as fix rows with UTC seconds; epochs without an RMC take the last RMC's date."""
    dates = [e["date"] for e in epochs.values() if e.get("date")]
    if epochs and not dates:
        raise InputError(path, "no RMC sentence with a date; cannot place the fixes in time")
    rows = []
    date, previous = (dates[0] if dates else None), None
    for time, epoch in epochs.items():
        if epoch.get("date"):
            date = epoch["date"]
        elif previous is not None and _seconds_of_day(previous) - _seconds_of_day(time) > HALF_DAY_S:
            date = date + dt.timedelta(days=1)  # a GGA-only epoch just past midnight, not one out of order
        previous = time
        if not epoch["valid"] or "lat" not in epoch:
            faults.no_fix += 1
            continue
        fields_ = {k: v for k, v in epoch.items() if k in ("lat", "lon", "alt", "hdop", "fix", "speed", "course")}
        rows.append({"utc_s": _utc_s(date, time), "fix": 1.0, **fields_})
    return rows


# -- GPX 1.1 ----------------------------------------------------------------------------------
def read_gpx(path: Path) -> GpsLog:
    """Track points (and route/way points if there is no track) with time, elevation and HDOP."""
    try:
        gpx = gpxpy.parse(Path(path).read_text())
    except (gpxpy.gpx.GPXException, ValueError) as exc:
        raise InputError(path, f"not a readable GPX file ({exc})") from None
    points = [p for track in gpx.tracks for seg in track.segments for p in seg.points]
    points = points or [p for route in gpx.routes for p in route.points] or list(gpx.waypoints)
    faults = GpsFaults()
    rows = []
    for p in points:
        if p.time is None:
            faults.unparsable += 1
            continue
        if p.type_of_gpx_fix == "none":
            faults.no_fix += 1
            continue
        time = p.time if p.time.tzinfo else p.time.replace(tzinfo=dt.timezone.utc)
        rows.append(
            {
                "utc_s": time.timestamp(),
                "lat": p.latitude,
                "lon": p.longitude,
                "alt": np.nan if p.elevation is None else p.elevation,
                "hdop": np.nan if p.horizontal_dilution is None else p.horizontal_dilution,
                "fix": 1.0,
                "speed": np.nan if p.speed is None else p.speed,
                "course": np.nan if p.course is None else p.course,
            }
        )
    return _clean(path, rows, "gpx", len(points), faults)


# -- CSV --------------------------------------------------------------------------------------
def _parse_utc(text: str) -> float:
    time = dt.datetime.fromisoformat(text.replace("Z", "+00:00"))
    return (time if time.tzinfo else time.replace(tzinfo=dt.timezone.utc)).timestamp()


def read_gps_csv(path: Path) -> GpsLog:
    """Columns ``utc`` (ISO 8601), ``lat``, ``lon`` and optionally alt, hdop, fix, speed, course."""
    try:
        table = read_table(path)
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputError(path, f"not a readable CSV table ({exc})") from None
    missing = {"utc", "lat", "lon"} - set(table)
    if missing:
        raise InputError(path, f"missing column(s) {sorted(missing)}; need utc, lat, lon[, alt, hdop, speed, course]")
    faults = GpsFaults()
    rows = []
    n = len(table["utc"])
    optional = [c for c in ("alt", "hdop", "fix", "speed", "course") if c in table]
    for i in range(n):
        try:
            row = {"utc_s": _parse_utc(str(table["utc"][i])), "lat": float(table["lat"][i]), "lon": float(table["lon"][i])}
            row.update({c: float(table[c][i]) for c in optional})
        except ValueError:
            faults.unparsable += 1
            continue
        if row.get("fix", 1.0) == 0:
            faults.no_fix += 1
            continue
        row.setdefault("fix", 1.0)
        rows.append(row)
    return _clean(path, rows, "csv", n, faults)


READERS = {"nmea": read_nmea, "gpx": read_gpx, "csv": read_gps_csv}
SUFFIXES = {".nmea": "nmea", ".nma": "nmea", ".log": "nmea", ".txt": "nmea", ".gpx": "gpx", ".csv": "csv"}


def read_gps(path: Path, fmt: str = "auto") -> GpsLog:
    """Read a GPS log, choosing the reader by ``fmt`` or by the file's suffix."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file")
    if fmt == "auto":
        fmt = SUFFIXES.get(path.suffix.lower())
        if fmt is None:
            raise InputError(path, f"unknown GPS file type '{path.suffix}'; use .nmea, .gpx or .csv")
    return READERS[fmt](path)
