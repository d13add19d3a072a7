"""Steady straight running: the speed a held propeller speed leads to, and back.

Used where a controller must see past its horizon (BOMPC's terminal speed term) and for
feed-forward (the PID's trim). Calm water, zero rudder; tabulated once per vessel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mpc.mmg_compiled import CompiledMmg
from mpc.vessel import Vessel


def _udot(vessel: Vessel, u: float, n: float) -> float:
    """Surge acceleration running straight in calm water (mpc.mmg's, compiled)."""
    return CompiledMmg.calm(vessel).derivs(u, 0.0, 0.0, 0.0, n, 0.0)[0]


def _bisect(f: object, lo: float, hi: float, iters: int = 50) -> float:
    fn = f  # type: ignore[assignment]
    f_lo = fn(lo)  # type: ignore[operator]
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        f_mid = fn(mid)  # type: ignore[operator]
        if (f_mid > 0.0) == (f_lo > 0.0):
            lo, f_lo = mid, f_mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class SteadySurge:
    """u_ss(n) on a grid of propeller speeds, with its inverse and slope."""

    n_rps: NDArray[np.float64]
    u_mps: NDArray[np.float64]
    tau_s: NDArray[np.float64]
    """Surge time constant -1/(∂u̇/∂u) at each steady point."""

    @classmethod
    def of(cls, vessel: Vessel, points: int = 48) -> SteadySurge:
        """Tabulate a vessel (once per vessel)."""
        return vessel.derived("_steady_surge", lambda: cls._tabulate(vessel, points))

    @classmethod
    def _tabulate(cls, vessel: Vessel, points: int) -> SteadySurge:
        n_grid = np.linspace(max(vessel.n_min_rps, 0.0), vessel.n_max_rps, points)
        u_top = 3.0 * vessel.service_speed_mps
        u_ss = np.empty(points)
        for i, n in enumerate(n_grid):
            if _udot(vessel, 1e-3, n) <= 0.0:
                u_ss[i] = 0.0
                continue
            u_ss[i] = _bisect(lambda u, n=n: _udot(vessel, u, n), 1e-3, u_top)
        u_ss = np.maximum.accumulate(u_ss)
        tau = np.empty(points)
        for i, (n, u) in enumerate(zip(n_grid, u_ss, strict=True)):
            h = max(1e-3, 1e-3 * vessel.service_speed_mps)
            slope = (_udot(vessel, u + h, n) - _udot(vessel, max(u - h, 0.0), n)) / (
                u + h - max(u - h, 0.0))
            tau[i] = min(-1.0 / slope, 600.0) if slope < 0.0 else 600.0
        return cls(n_grid, u_ss, tau)

    def speed(self, n_rps: float) -> float:
        """Steady speed through the water with n held."""
        return float(np.interp(n_rps, self.n_rps, self.u_mps))

    def tau(self, n_rps: float) -> float:
        """Surge time constant at the steady point of n (s)."""
        return float(np.interp(n_rps, self.n_rps, self.tau_s))

    def slope(self, n_rps: float) -> float:
        """d u_ss / d n at n (central difference of the table)."""
        h = 0.5 * (self.n_rps[1] - self.n_rps[0])
        return (self.speed(n_rps + h) - self.speed(n_rps - h)) / (2.0 * h)

    def propeller_for(self, u_mps: float) -> float:
        """The n that holds u steady (the inverse of ``speed``)."""
        return float(np.interp(u_mps, self.u_mps, self.n_rps))


@dataclass(frozen=True)
class Braking:
    """The hardest the hull can slow down running straight in calm water, by speed: full
    astern (n_min) where it has astern thrust, the shaft stopped where it has none (hull,
    rudder and the idle propeller's drag). Zero at rest."""

    u_mps: NDArray[np.float64]
    decel_mps2: NDArray[np.float64]

    @classmethod
    def of(cls, vessel: Vessel, points: int = 32) -> Braking:
        """Tabulate a vessel up to twice its service speed (once per vessel)."""
        def tabulate() -> Braking:
            u_grid = np.linspace(0.0, 2.0 * vessel.service_speed_mps, points)
            n_brake = min(vessel.n_min_rps, 0.0)
            decel = [max(-_udot(vessel, float(u), n_brake), 0.0) if u > 0.0 else 0.0
                     for u in u_grid]
            return cls(u_grid, np.array(decel))
        return vessel.derived("_braking", tabulate)

    def decel(self, u_mps: NDArray[np.float64] | float) -> NDArray[np.float64]:
        """Deceleration (m/s², ≥ 0) at speed |u|."""
        return np.interp(np.abs(u_mps), self.u_mps, self.decel_mps2)


def steady_propeller_speed(vessel: Vessel, u_mps: float) -> float:
    """The propeller speed (rps) that holds ``u_mps`` steady: u̇(n) = 0 by bisection, clamped
    to [n_min, n_max] (exact, where `SteadySurge.propeller_for` interpolates a table)."""
    lo, hi = float(vessel.n_min_rps), float(vessel.n_max_rps)
    if _udot(vessel, u_mps, lo) >= 0.0:
        return lo
    if _udot(vessel, u_mps, hi) <= 0.0:
        return hi
    return _bisect(lambda n: _udot(vessel, u_mps, n), lo, hi, iters=60)


def zero_thrust_rps(vessel: Vessel, u_mps: float) -> float:
    """Propeller speed below which the K_T curve gives no thrust at surge speed u.

    Thrust is ρ n² D⁴ K_T(J) with J = (1 − w_P) u / (n D); K_T ≤ 0 beyond J_0, so below
    n_0 = (1 − w_P0) u / (D J_0) the propeller adds nothing (Yasukawa 2015 Eq. 10-12).
    """
    j0 = vessel.kt_j_max
    if not math.isfinite(j0) or j0 <= 0.0 or u_mps <= 0.0:
        return 0.0
    return (1.0 - vessel.w_p0) * u_mps / (vessel.prop_diameter_m * j0)
