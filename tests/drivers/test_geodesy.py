"""drivers.geodesy against pymap3d, the library whose formulas it repeats on floats."""

from __future__ import annotations

import math

import numpy as np
import pymap3d
import pytest

from drivers.geodesy import TangentPlane

ORIGINS = [(50.78, -1.30, 0.0), (35.0, 139.7, 10.0), (-33.9, 151.2, 0.0), (0.0, 0.0, 0.0),
           (70.1, -170.0, 5.0), (-89.9, 45.0, 0.0)]
ULPS = 4
"""How far, in units in the last place, a latitude or longitude may be from pymap3d's."""


@pytest.mark.parametrize("origin", ORIGINS)
def test_ned_to_geodetic_matches_pymap3d(origin: tuple[float, float, float]) -> None:
    rng = np.random.default_rng(7)
    plane = TangentPlane(*origin)
    for n, e, d in rng.uniform((-20e3, -20e3, -50.0), (20e3, 20e3, 50.0), (300, 3)):
        ref = tuple(float(v) for v in pymap3d.ned2geodetic(n, e, d, *origin))
        got = plane.to_geodetic(float(n), float(e), float(d))
        # The same formulas, to the last bits: pymap3d computes with numpy's functions, and
        # numpy 2.4's arctan2 and hypot round differently from libm's (which drivers.geodesy
        # uses) in the last bit for ~8% and ~1% of arguments; measured here, at most 2 ulp.
        assert abs(got[0] - ref[0]) <= ULPS * math.ulp(ref[0])
        assert abs(got[1] - ref[1]) <= ULPS * math.ulp(ref[1])
        assert got[2] == pytest.approx(ref[2], abs=1e-6)


@pytest.mark.parametrize("origin", ORIGINS)
def test_geodetic_to_ned_matches_pymap3d_and_inverts(origin: tuple[float, float, float]
                                                     ) -> None:
    rng = np.random.default_rng(8)
    plane = TangentPlane(*origin)
    for dlat, dlon, alt in rng.uniform((-0.1, -0.1, -20.0), (0.1, 0.1, 20.0), (300, 3)):
        lat = max(-90.0, min(90.0, origin[0] + dlat))
        lon = origin[1] + dlon
        ref = tuple(float(v) for v in pymap3d.geodetic2ned(lat, lon, alt, *origin))
        got = plane.to_ned(lat, lon, float(alt))
        assert got == pytest.approx(ref, abs=1e-6)
        back = plane.to_geodetic(*got)
        assert back[0] == pytest.approx(lat, abs=1e-9)
        assert back[2] == pytest.approx(alt, abs=1e-4)


def test_the_origin_maps_to_zero_and_north_is_north() -> None:
    plane = TangentPlane(50.78, -1.30, 3.0)
    assert plane.to_ned(50.78, -1.30, 3.0) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    lat, lon, alt = plane.to_geodetic(1000.0, 0.0, 0.0)
    assert alt == pytest.approx(3.0 + 1000.0**2 / (2 * 6.37e6), abs=0.005)  # d²/2R above
    assert lat > 50.78 and lon == pytest.approx(-1.30, abs=1e-9)
    # 1 km north is 1/111.2 km of a degree of latitude here (WGS-84 meridian arc).
    assert (lat - 50.78) * 111_240.0 == pytest.approx(1000.0, rel=2e-3)


def test_non_finite_input_gives_nan_not_an_exception() -> None:
    plane = TangentPlane(50.78, -1.30, 0.0)
    assert all(math.isnan(v) for v in plane.to_geodetic(math.inf, 0.0, 0.0))
    assert all(math.isnan(v) for v in plane.to_ned(math.nan, 0.0, 0.0))
