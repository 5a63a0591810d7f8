"""GPS logs: NMEA 0183 (RMC + GGA), GPX 1.1 and CSV, read into one table of fixes.

Readers are lenient with data faults a real log has (a corrupted sentence, a duplicated or
out-of-order fix, a fix without a position): each is skipped or repaired and counted in
:class:`GpsFaults`. Faults that leave nothing usable are :class:`InputError`.
"""
from __future__ import annotations

import datetime as dt
from dataclasses import dataclass, field, fields
from pathlib import Path

import gpxpy
import gpxpy.gpx
import numpy as np
import pynmea2

from stages.artifacts import read_table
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
    """Records flagged as having no valid position (RMC status V, GGA quality 0): skipped."""
    duplicate_time: int = 0
    """Fixes with a timestamp already seen: the later one dropped."""
    out_of_order: int = 0
    """Fixes earlier than the fix before them in the file: re-sorted."""


@dataclass
class GpsFixes:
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

    def __len__(self) -> int:
        return len(self.utc_s)

    def take(self, index: np.ndarray) -> "GpsFixes":
        return GpsFixes(*(getattr(self, f.name)[index] for f in fields(self)))


@dataclass
class GpsLog:
    fixes: GpsFixes
    format: str
    records: int
    faults: GpsFaults = field(default_factory=GpsFaults)


def _fixes_from_rows(rows: list[dict]) -> GpsFixes:
    names = [f.name for f in fields(GpsFixes)]
    return GpsFixes(*(np.array([r.get(n, np.nan) for r in rows], dtype=float) for n in names))


def _clean(path: Path, rows: list[dict], fmt: str, records: int, faults: GpsFaults) -> GpsLog:
    """Sort fixes by time, drop duplicate timestamps, and require at least two fixes."""
    if not rows:
        raise InputError(path, f"no valid GPS fix in {records} {fmt.upper()} record(s)")
    fixes = _fixes_from_rows(rows)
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
def _utc_s(date: dt.date, time: dt.time) -> float:
    return dt.datetime.combine(date, time.replace(tzinfo=None), tzinfo=dt.timezone.utc).timestamp()


def _float_or_nan(value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return np.nan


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
        if msg.timestamp is None:
            faults.unparsable += 1
            continue
        epoch = epochs.setdefault(msg.timestamp, {"valid": True, "kinds": set(), "duplicated": False})
        if kind in epoch["kinds"]:  # the same epoch logged twice: keep the first
            epoch["duplicated"] = True
            continue
        epoch["kinds"].add(kind)
        try:
            _merge_sentence(epoch, kind, msg)
        except (ValueError, TypeError):
            faults.unparsable += 1
            epoch["valid"] = False
    faults.duplicate_time += sum(e["duplicated"] for e in epochs.values())
    return _clean(path, _dated_fixes(path, epochs, faults), "nmea", records, faults)


def _merge_sentence(epoch: dict, kind: str, msg) -> None:
    if kind == "RMC":
        epoch["date"] = msg.datestamp
        epoch["valid"] &= msg.status == "A"
        epoch.setdefault("lat", msg.latitude)
        epoch.setdefault("lon", msg.longitude)
        epoch["speed"] = _float_or_nan(msg.spd_over_grnd) * KNOT_M_S
        epoch["course"] = _float_or_nan(msg.true_course)
    else:
        quality = int(msg.gps_qual or 0)
        epoch["valid"] &= quality > 0
        epoch["lat"], epoch["lon"] = msg.latitude, msg.longitude
        # GGA gives height above the geoid; ENU needs height above the ellipsoid.
        epoch["alt"] = _float_or_nan(msg.altitude) + (_float_or_nan(msg.geo_sep) if msg.geo_sep else 0.0)
        epoch["hdop"] = _float_or_nan(msg.horizontal_dil)
        epoch["fix"] = quality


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
        elif previous is not None and time < previous:  # a GGA-only epoch just past midnight
            date = date + dt.timedelta(days=1)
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
        if not (np.isfinite(row["lat"]) and np.isfinite(row["lon"])) or row.get("fix", 1.0) == 0:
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
