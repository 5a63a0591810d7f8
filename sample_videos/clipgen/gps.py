"""A consumer GPS receiver: fixes of the antenna with HDOP-scaled white noise, a wandering bias
and rare outlier jumps, written as NMEA 0183 (RMC + GGA), GPX 1.1 and CSV."""
from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timedelta, timezone
from functools import reduce
from pathlib import Path

import numpy as np

from sample_videos.clipgen.motion import Track
from stages.artifacts import atomic_path, write_table
from stages.geodesy import EnuFrame

KNOTS_PER_M_S = 3600.0 / 1852.0


@dataclass(frozen=True)
class GpsReceiver:
    """Error model and output rate of the receiver (all recorded in generator.json)."""

    rate_hz: int = 1
    white_uere_m: float = 1.6
    """Per-axis horizontal white-noise sigma at HDOP 1 (sigma = uere x HDOP)."""
    vertical_ratio: float = 1.7
    """Vertical white noise and bias relative to horizontal."""
    bias_sigma_m: float = 1.5
    """Stationary sigma of the per-axis Ornstein-Uhlenbeck bias (horizontal)."""
    bias_tau_s: float = 60.0
    outliers: int = 3
    outlier_jump_m: tuple[float, float] = (15.0, 50.0)
    hdop_range: tuple[float, float] = (0.7, 2.0)
    speed_noise_m_s: float = 0.08
    course_noise_deg: float = 0.8
    standstill_m_s: float = 0.3
    """Below this true speed the receiver leaves the course empty."""
    lead_s: float = 1.6
    """The log starts up to this long before the first video frame ..."""
    tail_s: float = 1.6
    """... and ends up to this long after the last."""
    corrupted_sentences: int = 2


@dataclass(frozen=True)
class GpsFixes:
    """The receiver's fixes with their truth: antenna ENU, the error added, HDOP, velocity."""

    utc: list[datetime]
    t_s: np.ndarray
    enu_true_m: np.ndarray
    """(n, 3) noise-free antenna position."""
    enu_error_m: np.ndarray
    """(n, 3) total error added (white + bias + outlier jump)."""
    outlier: np.ndarray
    hdop: np.ndarray
    satellites: np.ndarray
    speed_m_s: np.ndarray
    course_deg: np.ndarray
    """Degrees true from north; NaN at standstill (the receiver leaves it empty)."""
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray

    def __len__(self) -> int:
        return len(self.t_s)


def fix_times(start_utc: datetime, duration_s: float, receiver: GpsReceiver) -> list[datetime]:
    """Receiver epochs: whole seconds (1 Hz) or tenths (10 Hz) covering the video plus lead/tail."""
    step_us = 1_000_000 // receiver.rate_hz
    start_us = round(start_utc.timestamp() * 1e6)
    first = -(-(start_us - round(receiver.lead_s * 1e6)) // step_us)
    last = (start_us + round((duration_s + receiver.tail_s) * 1e6)) // step_us
    epoch = datetime(1970, 1, 1, tzinfo=timezone.utc)
    return [epoch + timedelta(microseconds=k * step_us) for k in range(first, last + 1)]


def antenna_enu(track: Track, antenna_m: tuple[float, float, float], t_s: np.ndarray) -> np.ndarray:
    """Antenna position (world_from_vehicle @ lever arm) at ``t_s``, shape (n, 3)."""
    x, y, yaw = track.at(t_s)
    ax, ay, az = antenna_m
    c, s = np.cos(yaw), np.sin(yaw)
    return np.column_stack([x + c * ax - s * ay, y + s * ax + c * ay, np.full_like(x, az)])


def smooth_hdop(rng: np.random.Generator, t_s: np.ndarray, hdop_range: tuple[float, float]) -> np.ndarray:
    """HDOP wandering smoothly through its range (sum of slow sines with random phases)."""
    periods_s = rng.uniform(25.0, 90.0, 3)
    phases = rng.uniform(0, 2 * np.pi, 3)
    wave = np.sum(np.sin(2 * np.pi * t_s[:, None] / periods_s + phases), -1) / 3
    low, high = hdop_range
    return np.clip(low + (high - low) * (0.35 + 0.5 * wave), low, high)


def ou_bias(rng: np.random.Generator, n: int, dt_s: float, sigma_m: np.ndarray, tau_s: float) -> np.ndarray:
    """An Ornstein-Uhlenbeck bias per axis (exact discretisation), stationary from the start."""
    keep = np.exp(-dt_s / tau_s)
    shocks = rng.standard_normal((n, len(sigma_m))) * sigma_m * np.sqrt(1 - keep**2)
    bias = np.empty_like(shocks)
    bias[0] = rng.standard_normal(len(sigma_m)) * sigma_m
    for k in range(1, n):
        bias[k] = keep * bias[k - 1] + shocks[k]
    return bias


def outlier_jumps(rng: np.random.Generator, n: int, receiver: GpsReceiver) -> tuple[np.ndarray, np.ndarray]:
    """Single-fix jumps at well separated interior fixes: (n, 3) offsets and the outlier flags."""
    jumps = np.zeros((n, 3))
    flags = np.zeros(n, dtype=bool)
    interior = np.arange(2, n - 2)
    spread = interior[:: max(1, len(interior) // (2 * receiver.outliers))]
    picks = rng.choice(spread, receiver.outliers, replace=False)
    size_m = rng.uniform(*receiver.outlier_jump_m, receiver.outliers)
    bearing = rng.uniform(0, 2 * np.pi, receiver.outliers)
    jumps[picks, 0], jumps[picks, 1] = size_m * np.cos(bearing), size_m * np.sin(bearing)
    jumps[picks, 2] = size_m * rng.uniform(-0.4, 0.4, receiver.outliers)
    flags[picks] = True
    return jumps, flags


def simulate_fixes(
    rng: np.random.Generator,
    track: Track,
    antenna_m: tuple[float, float, float],
    start_utc: datetime,
    duration_s: float,
    origin: EnuFrame,
    receiver: GpsReceiver,
) -> GpsFixes:
    """The receiver's fixes of the ego antenna over the clip (plus lead-in and tail)."""
    utc = fix_times(start_utc, duration_s, receiver)
    t_s = np.array([(u - start_utc).total_seconds() for u in utc])
    n = len(t_s)
    truth = antenna_enu(track, antenna_m, t_s)
    hdop = smooth_hdop(rng, t_s, receiver.hdop_range)
    axis_scale = np.array([1.0, 1.0, receiver.vertical_ratio])
    white = rng.standard_normal((n, 3)) * receiver.white_uere_m * hdop[:, None] * axis_scale
    bias = ou_bias(rng, n, 1.0 / receiver.rate_hz, receiver.bias_sigma_m * axis_scale, receiver.bias_tau_s)
    jumps, outlier = outlier_jumps(rng, n, receiver)
    error = white + bias + jumps
    dt = 0.01
    velocity = (antenna_enu(track, antenna_m, t_s + dt) - antenna_enu(track, antenna_m, t_s - dt)) / (2 * dt)
    true_speed = np.hypot(velocity[:, 0], velocity[:, 1])
    speed = np.abs(true_speed + rng.normal(0.0, receiver.speed_noise_m_s, n))
    course = np.degrees(np.arctan2(velocity[:, 0], velocity[:, 1])) + rng.normal(0.0, receiver.course_noise_deg, n)
    course = np.where(true_speed < receiver.standstill_m_s, np.nan, np.mod(course, 360.0))
    satellites = np.clip(np.round(13.5 - 3.0 * hdop + rng.uniform(-0.5, 0.5, n)), 6, 12).astype(int)
    lat, lon, alt = origin.to_geodetic(*(truth + error).T)
    return GpsFixes(utc, t_s, truth, error, outlier, hdop, satellites, speed, course, lat, lon, alt)


# ----------------------------------------------------------------------------------------- writers


def nmea_checksum(body: str) -> str:
    """XOR of the characters between '$' and '*', as two upper-case hex digits."""
    return f"{reduce(lambda acc, ch: acc ^ ord(ch), body, 0):02X}"


def sentence(body: str) -> str:
    return f"${body}*{nmea_checksum(body)}"


def _angle(value_deg: float, width: int, hemispheres: str) -> tuple[str, str]:
    """NMEA (d)ddmm.mmmmm and hemisphere letter; rounding is done on the minutes total."""
    total_min = round(abs(value_deg) * 60.0, 5)
    degrees = int(total_min // 60)
    minutes = total_min - 60 * degrees
    return f"{degrees:0{width}d}{minutes:08.5f}", hemispheres[0] if value_deg >= 0 else hemispheres[1]


def fix_sentences(fixes: GpsFixes, k: int) -> tuple[str, str]:
    """The RMC and GGA sentences of fix ``k``."""
    u = fixes.utc[k]
    hhmmss = f"{u:%H%M%S}.{u.microsecond // 10000:02d}"
    lat, ns = _angle(fixes.lat_deg[k], 2, "NS")
    lon, ew = _angle(fixes.lon_deg[k], 3, "EW")
    course = "" if np.isnan(fixes.course_deg[k]) else f"{fixes.course_deg[k]:.2f}"
    knots = fixes.speed_m_s[k] * KNOTS_PER_M_S
    rmc = f"GPRMC,{hhmmss},A,{lat},{ns},{lon},{ew},{knots:.3f},{course},{u:%d%m%y},,,A"
    gga = (
        f"GPGGA,{hhmmss},{lat},{ns},{lon},{ew},1,{fixes.satellites[k]:02d},{fixes.hdop[k]:.2f},"
        f"{fixes.alt_m[k]:.2f},M,0.0,M,,"
    )
    return sentence(rmc), sentence(gga)


def satellites_in_view(rng: np.random.Generator, count: int) -> list[str]:
    """A $GPGSV group (valid checksums) describing ``count`` satellites: noise a parser must skip."""
    prns = np.sort(rng.choice(np.arange(1, 33), count, replace=False))
    groups = [prns[i : i + 4] for i in range(0, count, 4)]
    out = []
    for g, group in enumerate(groups, 1):
        sats = "".join(
            f",{p:02d},{rng.integers(5, 85):02d},{rng.integers(0, 360):03d},{rng.integers(18, 48):02d}" for p in group
        )
        out.append(sentence(f"GPGSV,{len(groups)},{g},{count:02d}{sats}"))
    return out


def corrupt(line: str, rng: np.random.Generator) -> str:
    """The sentence with one digit of its latitude changed and the old checksum kept (a line error)."""
    fields = line.split(",")
    lat_field = 3 if fields[0] == "$GPRMC" else 2
    chars = list(fields[lat_field])
    pos = int(rng.choice([i for i, ch in enumerate(chars) if ch.isdigit()]))
    chars[pos] = str((int(chars[pos]) + int(rng.integers(1, 9))) % 10)
    fields[lat_field] = "".join(chars)
    return ",".join(fields)


def nmea_lines(rng: np.random.Generator, fixes: GpsFixes, receiver: GpsReceiver) -> tuple[list[str], list[dict]]:
    """The NMEA log: RMC + GGA per fix, a GSV group every 5 s, and corrupted duplicates.

    Each corrupted sentence is an extra copy of a genuine one, inserted just before it, with a
    changed latitude digit and the original checksum: a checksum-verifying parser drops it and
    still sees every fix; one that does not verify reads a wrong position.
    """
    gsv_every = 5 * receiver.rate_hz
    lines, genuine = [], []
    for k in range(len(fixes)):
        if k % gsv_every == 0:
            lines += satellites_in_view(rng, int(fixes.satellites[k]) + 2)
        for line in fix_sentences(fixes, k):
            genuine.append((len(lines), k))
            lines.append(line)
    fix_picks = rng.choice(np.arange(2, len(fixes) - 2), receiver.corrupted_sentences, replace=False)
    picks = sorted(((fix_picks[i] * 2 + rng.integers(2)) for i in range(len(fix_picks))), reverse=True)
    corrupted = []
    for pick in picks:
        index, k = genuine[pick]
        lines.insert(index, corrupt(lines[index], rng))
        corrupted.append({"utc": iso_utc(fixes.utc[k]), "sentence": lines[index][1:6]})
    return lines, sorted(corrupted, key=lambda c: c["utc"])


def iso_utc(u: datetime) -> str:
    return f"{u:%Y-%m-%dT%H:%M:%S}.{u.microsecond // 1000:03d}Z"


def write_text(path: Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(text.encode("ascii"))


def write_nmea(path: Path, lines: list[str]) -> None:
    write_text(path, "".join(line + "\r\n" for line in lines))


def write_gpx(path: Path, fixes: GpsFixes, name: str) -> None:
    points = "".join(
        f'      <trkpt lat="{fixes.lat_deg[k]:.9f}" lon="{fixes.lon_deg[k]:.9f}"><ele>{fixes.alt_m[k]:.3f}</ele>'
        f"<time>{iso_utc(fixes.utc[k])}</time><fix>3d</fix><sat>{fixes.satellites[k]}</sat>"
        f"<hdop>{fixes.hdop[k]:.2f}</hdop></trkpt>\n"
        for k in range(len(fixes))
    )
    write_text(
        path,
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<gpx version="1.1" creator="reenact sample_videos/generate.py" xmlns="http://www.topografix.com/GPX/1/1">\n'
        f"  <trk><name>{name}</name>\n    <trkseg>\n{points}    </trkseg>\n  </trk>\n</gpx>\n",
    )


def write_gps_csv(path: Path, fixes: GpsFixes) -> None:
    write_table(
        path,
        {
            "utc": [iso_utc(u) for u in fixes.utc],
            "lat": fixes.lat_deg,
            "lon": fixes.lon_deg,
            "alt": fixes.alt_m,
            "hdop": fixes.hdop,
            "speed": fixes.speed_m_s,
            "course": fixes.course_deg,
        },
    )


def write_gps_truth(path: Path, fixes: GpsFixes) -> None:
    write_table(
        path,
        {
            "utc": [iso_utc(u) for u in fixes.utc],
            "t_s": fixes.t_s,
            **{f"{axis}_true": fixes.enu_true_m[:, i] for i, axis in enumerate("enu")},
            **{f"{axis}_err": fixes.enu_error_m[:, i] for i, axis in enumerate("enu")},
            "outlier": fixes.outlier.astype(int),
            "hdop": fixes.hdop,
        },
    )
