"""Geodetic <-> local ENU through pymap3d (WGS84 ellipsoid, no flat-earth approximation)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d


@dataclass(frozen=True)
class EnuFrame:
    """A local east-north-up frame with its origin at (lat, lon, alt) on WGS84."""

    lat: float
    lon: float
    alt: float = 0.0

    def to_enu(self, lat, lon, alt) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        e, n, u = pymap3d.geodetic2enu(lat, lon, alt, self.lat, self.lon, self.alt)
        return np.asarray(e, float), np.asarray(n, float), np.asarray(u, float)

    def to_geodetic(self, e, n, u) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        lat, lon, alt = pymap3d.enu2geodetic(e, n, u, self.lat, self.lon, self.alt)
        return np.asarray(lat, float), np.asarray(lon, float), np.asarray(alt, float)
