"""WGS-84 geodetic ↔ local NED on a tangent plane, for one point at a time.

The same formulas as pymap3d (``ned2geodetic``, ``geodetic2ned``: geodetic → ECEF, the
ENU rotation at the origin, and You (2000)'s closed-form ECEF → geodetic, eqns. 4a–4c, 7
and 13), in the same order, on Python floats. pymap3d works on numpy arrays, which costs
tens of microseconds per scalar call; the simulator's receivers and the daemon's navigator
convert every fix, so they use this. tests/drivers/test_geodesy.py checks it against pymap3d.

You, R.-J. (2000). Transformation of Cartesian to Geodetic Coordinates without Iterations.
Journal of Surveying Engineering 126(1). doi:10.1061/(ASCE)0733-9453(2000)126:1(1)
"""

from __future__ import annotations

import math
from collections.abc import Callable

__all__ = ["TangentPlane"]

A_M = 6378137.0
"""WGS-84 semi-major axis (m), as pymap3d's ``Ellipsoid.from_name("wgs84")``."""
B_M = 6356752.31424518
"""WGS-84 semi-minor axis (m)."""
_E = math.sqrt(A_M**2 - B_M**2)  # linear eccentricity
_B_OVER_A_SQ = (B_M / A_M) ** 2
_NAN3 = (math.nan, math.nan, math.nan)
_EPS = 2.220446049250313e-16  # float64 machine epsilon (numpy.finfo(float).eps)


def _load_libm_hypot() -> Callable[[float, float], float]:
    """C's two-argument hypot, which numpy.hypot calls (math.hypot rounds differently in
    the last bit), so results match pymap3d's to the bit (all but ~1 in 10⁴ to 1 ulp);
    math.hypot where libm cannot be loaded."""
    import ctypes
    import ctypes.util

    try:
        libm = ctypes.CDLL(ctypes.util.find_library("m") or "libm.so.6")
        fn = libm.hypot
    except (OSError, AttributeError):
        return math.hypot
    fn.restype = ctypes.c_double
    fn.argtypes = (ctypes.c_double, ctypes.c_double)
    return fn


_hypot = _load_libm_hypot()


def _geodetic_to_ecef(lat_rad: float, lon_rad: float, alt_m: float) -> tuple[float, float, float]:
    """ECEF (m) of a geodetic point (radians, m above the ellipsoid)."""
    clat, slat = math.cos(lat_rad), math.sin(lat_rad)
    n = A_M**2 / _hypot(A_M * clat, B_M * slat)  # prime-vertical radius of curvature
    return ((n + alt_m) * clat * math.cos(lon_rad), (n + alt_m) * clat * math.sin(lon_rad),
            (n * _B_OVER_A_SQ + alt_m) * slat)


def _ecef_to_geodetic(x: float, y: float, z: float) -> tuple[float, float, float]:
    """Geodetic (lat°, lon°, alt m) of an ECEF point: You (2000), without iteration."""
    r = math.sqrt(x**2 + y**2 + z**2)
    # eqn. 4a
    u = math.sqrt(0.5 * (r**2 - _E**2) + 0.5 * _hypot(r**2 - _E**2, 2 * _E * z))
    hxy = _hypot(x, y)
    hue = _hypot(u, _E)
    # eqn. 4b, then the correction of eqn. 13 (poles and the centre handled apart)
    if _isclose0(u) or _isclose0(hxy):
        beta = 0.0 if _isclose0(z) else (math.pi / 2 if z > 0 else -math.pi / 2)
    else:
        beta = math.atan(hue / u * z / hxy)
        beta += ((B_M * u - A_M * hue + _E**2) * math.sin(beta)) / (
            A_M * hue * 1 / math.cos(beta) - _E**2 * math.cos(beta))
    # eqn. 4c
    lat = math.atan(A_M / B_M * math.tan(beta))
    lim_pi2 = math.pi / 2 - _EPS
    cos_beta = math.cos(beta)
    if beta >= lim_pi2:
        lat, cos_beta = math.pi / 2, 0.0
    elif beta <= -lim_pi2:
        lat, cos_beta = -math.pi / 2, 0.0
    lon = math.atan2(y, x)
    # eqn. 7
    alt = _hypot(z - B_M * math.sin(beta), hxy - A_M * cos_beta)
    if x**2 / A_M**2 + y**2 / A_M**2 + z**2 / B_M**2 < 1:  # inside the ellipsoid
        alt = -alt
    return math.degrees(lat), math.degrees(lon), alt


def _isclose0(v: float) -> bool:
    """numpy.isclose(v, 0) with its default tolerances (|v| ≤ 1e-8)."""
    return abs(v) <= 1e-8


class TangentPlane:
    """A local NED frame whose origin is a geodetic point (lat°, lon°, alt m)."""

    __slots__ = ("_clat", "_clon", "_slat", "_slon", "_x0", "_y0", "_z0", "origin")

    def __init__(self, lat_deg: float, lon_deg: float, alt_m: float = 0.0) -> None:
        """Fix the origin; its ECEF position and rotation are computed once."""
        self.origin = (float(lat_deg), float(lon_deg), float(alt_m))
        lat, lon = math.radians(self.origin[0]), math.radians(self.origin[1])
        self._x0, self._y0, self._z0 = _geodetic_to_ecef(lat, lon, self.origin[2])
        self._clat, self._slat = math.cos(lat), math.sin(lat)
        self._clon, self._slon = math.cos(lon), math.sin(lon)

    def to_geodetic(self, n_m: float, e_m: float, d_m: float = 0.0
                    ) -> tuple[float, float, float]:
        """(lat°, lon°, alt m) of a NED point: pymap3d.ned2geodetic (nan if not finite)."""
        if not math.isfinite(n_m + e_m + d_m):
            return _NAN3
        up = -d_m
        t = self._clat * up - self._slat * n_m  # enu2uvw
        w = self._slat * up + self._clat * n_m
        u = self._clon * t - self._slon * e_m
        v = self._slon * t + self._clon * e_m
        return _ecef_to_geodetic(self._x0 + u, self._y0 + v, self._z0 + w)

    def to_ned(self, lat_deg: float, lon_deg: float, alt_m: float
               ) -> tuple[float, float, float]:
        """NED (north, east, down, m) of a geodetic point: pymap3d.geodetic2ned (nan if
        not finite)."""
        if not math.isfinite(lat_deg + lon_deg + alt_m):
            return _NAN3
        x1, y1, z1 = _geodetic_to_ecef(math.radians(lat_deg), math.radians(lon_deg), alt_m)
        u, v, w = x1 - self._x0, y1 - self._y0, z1 - self._z0
        t = self._clon * u + self._slon * v  # uvw2enu
        east = -self._slon * u + self._clon * v
        up = self._clat * t + self._slat * w
        north = -self._slat * t + self._clat * w
        return north, east, -up
