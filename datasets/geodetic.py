"""WGS-84 latitude/longitude/altitude to a local East-North-Up frame, exactly.

hybridnav's fusion works in a local metric world frame W; a bag's
``sensor_msgs/NavSatFix`` gives geodetic coordinates.  The reader converts them
here, once: geodetic → ECEF (closed form) → ENU about a reference fix (a rotation
of the ECEF difference).  No small-area approximation, so a 10 km drive is as
exact as a 10 m one.
"""

from __future__ import annotations

import numpy as np

WGS84_A = 6378137.0
"""Semi-major axis (m)."""
WGS84_F = 1.0 / 298.257223563
"""Flattening."""
_E2 = WGS84_F * (2.0 - WGS84_F)


def geodetic_to_ecef(lat_deg: np.ndarray, lon_deg: np.ndarray, alt_m: np.ndarray) -> np.ndarray:
    """(N, 3) Earth-centred Earth-fixed positions (m) of geodetic coordinates."""
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    n = WGS84_A / np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
    alt = np.asarray(alt_m, dtype=float)
    return np.stack(
        [
            (n + alt) * np.cos(lat) * np.cos(lon),
            (n + alt) * np.cos(lat) * np.sin(lon),
            (n * (1.0 - _E2) + alt) * np.sin(lat),
        ],
        axis=-1,
    )


def ecef_to_enu_rotation(lat0_deg: float, lon0_deg: float) -> np.ndarray:
    """3×3 rotation taking ECEF vectors into East, North, Up at the reference point."""
    lat, lon = np.radians(lat0_deg), np.radians(lon0_deg)
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    return np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])


def geodetic_to_enu(
    lat_deg: np.ndarray, lon_deg: np.ndarray, alt_m: np.ndarray, origin: tuple[float, float, float]
) -> np.ndarray:
    """(N, 3) ENU positions (m) of geodetic coordinates about ``origin`` (lat, lon, alt)."""
    p = geodetic_to_ecef(lat_deg, lon_deg, alt_m)
    p0 = geodetic_to_ecef(np.array([origin[0]]), np.array([origin[1]]), np.array([origin[2]]))
    return (p - p0) @ ecef_to_enu_rotation(origin[0], origin[1]).T
