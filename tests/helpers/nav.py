"""Synthetic GNSS for navigation tests: a boat's exact motion and both receivers' messages."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pymap3d

from autopilot.config import GnssConfig, GnssReceiverConfig
from autopilot.navigation import Navigator
from drivers.messages import FixQuality, GnssMessage, GnssPosition, GnssVelocity, wrap_2pi

ORIGIN = (59.4, 10.5, 0.0)
RATE_HZ = 5.0


def _cfg(bow: tuple[float, float] = (0.8, 0.0), stern: tuple[float, float] = (-0.8, 0.0),
         **kw: Any) -> GnssConfig:
    """A GnssConfig with the given antenna offsets (x forward, y starboard)."""
    return GnssConfig(
        bow=GnssReceiverConfig(antenna_x_m=bow[0], antenna_y_m=bow[1], rate_hz=RATE_HZ),
        stern=GnssReceiverConfig(antenna_x_m=stern[0], antenna_y_m=stern[1], rate_hz=RATE_HZ),
        **kw,
    )


@dataclasses.dataclass(frozen=True)
class Truth:
    """A boat at constant u, v, r from (x0, y0, ψ0): the reference point's exact motion."""

    u: float
    v: float
    r: float
    psi0: float = 0.3
    x0: float = 20.0
    y0: float = -10.0

    def psi(self, t: float) -> float:
        """Heading at t (unwrapped)."""
        return self.psi0 + self.r * t

    def xy(self, t: float) -> tuple[float, float]:
        """Reference point in NED at t (closed-form integral of R(ψ)·(u, v))."""
        p, p0 = self.psi(t), self.psi0
        if abs(self.r) < 1e-12:
            c, s = math.cos(p0), math.sin(p0)
            return (self.x0 + (self.u * c - self.v * s) * t,
                    self.y0 + (self.u * s + self.v * c) * t)
        x = self.x0 + (self.u * (math.sin(p) - math.sin(p0))
                       + self.v * (math.cos(p) - math.cos(p0))) / self.r
        y = self.y0 + (-self.u * (math.cos(p) - math.cos(p0))
                       + self.v * (math.sin(p) - math.sin(p0))) / self.r
        return x, y

    def antenna(self, t: float, ax: float, ay: float) -> tuple[float, float, float, float]:
        """Antenna position and velocity in NED: p + R(ψ)a, R(ψ)(u − r·a_y, v + r·a_x)."""
        x, y = self.xy(t)
        c, s = math.cos(self.psi(t)), math.sin(self.psi(t))
        ub, vb = self.u - self.r * ay, self.v + self.r * ax
        return x + c * ax - s * ay, y + s * ax + c * ay, c * ub - s * vb, s * ub + c * vb


def _position(t: float, rx: str, n: float, e: float,
              quality: FixQuality = FixQuality.RTK_FIXED) -> GnssPosition:
    """A fix at NED (n, e), made geodetic with pymap3d."""
    lat, lon, alt = pymap3d.ned2geodetic(n, e, 0.0, *ORIGIN)
    return GnssPosition(t, rx, float(lat), float(lon), float(alt), quality, 20, 0.6, None)


def _velocity(t: float, rx: str, vn: float, ve: float) -> GnssVelocity:
    """A NAV-PVT-like velocity with components and course."""
    return GnssVelocity(t, rx, math.hypot(vn, ve), wrap_2pi(math.atan2(ve, vn)), vn, ve)


def _stream(truth: Truth, cfg: GnssConfig, duration_s: float, *, seed: int = 1,
            pos_noise_m: float = 0.02, vel_noise_mps: float = 0.02,
            receivers: tuple[str, ...] = ("bow", "stern"),
            velocities: tuple[str, ...] | None = None,
            quality: dict[str, FixQuality] | None = None, t0: float = 0.0,
            ) -> Iterator[GnssMessage]:
    """Synthetic messages of both receivers at RATE_HZ (stern 3 ms after bow) from a truth."""
    rng = np.random.default_rng(seed)
    velocities = receivers if velocities is None else velocities
    quality = quality or {}
    offsets = {"bow": (cfg.bow.antenna_x_m, cfg.bow.antenna_y_m),
               "stern": (cfg.stern.antenna_x_m, cfg.stern.antenna_y_m)}
    for k in range(int(duration_s * RATE_HZ)):
        for i, rx in enumerate(receivers):
            t = t0 + k / RATE_HZ + 0.003 * i
            n, e, vn, ve = truth.antenna(t, *offsets[rx])
            nn, ne = rng.normal(0.0, pos_noise_m, 2)
            yield _position(t, rx, n + nn, e + ne, quality.get(rx, FixQuality.RTK_FIXED))
            if rx in velocities:
                dn, de = rng.normal(0.0, vel_noise_mps, 2)
                yield _velocity(t, rx, vn + dn, ve + de)


def _feed(nav: Navigator, msgs: Iterator[GnssMessage]) -> float:
    """Feed every message; return the last message time."""
    t = -math.inf
    for m in msgs:
        nav.update(m)
        t = m.t
    return t
