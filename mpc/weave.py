"""The target's forecast course when it weaves: a sinusoid fitted to its recent course.

A tracker's motion models hold the present turn rate (or let it decay), so a target that
zig-zags or weaves (a zig-zag manoeuvre, a ship weaving on a sine as in the paper's own
case) is forecast to go on turning until its filter sees the reversal, a few report
intervals after it happened. Its course history says more: over the last `WeaveParams.window_s`
the course of a weaving target is a trend plus a periodic swing. `WeaveForecaster` keeps the
course of the track at each fix, fits

    χ(τ) = a + b·τ + A·sin(Ωτ) + B·cos(Ωτ)        (τ = t − t_now)

by linear least squares at each period of `WeaveParams.periods_s` that the history spans
`min_periods` times with `min_samples_per_period` samples a period (the trend alone is the
fit without the last two terms), and keeps the best period if the swing explains most of
what the trend does not (R² ≥ `min_r2` against the trend-only fit, adjusted for the two
coefficients it adds) with an amplitude of at least `min_amplitude_rad`. The forecast
then keeps the filter's own step lengths (its speed and speed rate) and turns them along
χ_now + g(s) − g(0), g the fit without its constant: the tracker's position now, the
fitted swing ahead. Without an accepted fit the filter's forecast stands as it is. This is a
forecaster on top of the filter, not a motion model inside it: the filter's state, its
covariance and its NEES are the filter's own (docs/navigation.md, docs/evaluation.md).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mpc.types import TargetForecast

__all__ = ["WeaveFit", "WeaveForecaster", "WeaveParams"]


def _periods() -> tuple[float, ...]:
    """10 s to 120 s in steps of ~10%: a 2 m model's weave (12-22 s) to a full-scale ship's
    zig-zag (legs of 30 s: 60 s) and slower."""
    out, p = [], 10.0
    while p <= 120.0 + 1e-9:
        out.append(round(p, 1))
        p *= 1.1
    return tuple(out)


@dataclass(frozen=True, slots=True)
class WeaveParams:
    """What counts as a weave, and how much history is fitted."""

    window_s: float = 120.0
    """Course history fitted (s): two periods of a 60 s zig-zag."""
    periods_s: tuple[float, ...] = _periods()
    """Candidate periods of the swing (s)."""
    min_periods: float = 2.0
    """A period is tried only if the history spans this many of it (1.5 took turns of a
    square path for a swing: docs/evaluation.md)."""
    min_r2: float = 0.8
    """Share of the trend-only fit's squared residual the swing must explain."""
    min_amplitude_rad: float = math.radians(3.0)
    """Smallest swing of the course taken as a weave."""
    min_samples: int = 12
    """Fewest course samples a fit is made from."""
    min_samples_per_period: float = 8.0
    """A period is tried only if the history holds this many samples of it: a slow source
    (AIS at 10 s) cannot resolve a swing, and four coefficients fit a few reports of one
    alteration as well as a weave (docs/evaluation.md)."""

    def __post_init__(self) -> None:
        if not self.window_s > 0.0 or not self.periods_s or min(self.periods_s) <= 0.0:
            raise ValueError("WeaveParams: window_s and every period must be > 0")
        if not 0.0 < self.min_r2 < 1.0:
            raise ValueError(f"WeaveParams.min_r2 must be in (0, 1), got {self.min_r2}")
        if self.min_periods <= 0.0 or self.min_samples < 5 or self.min_samples_per_period <= 0:
            raise ValueError("WeaveParams: min_periods and min_samples_per_period must be > 0 "
                             "and min_samples ≥ 5")


@dataclass(frozen=True, slots=True)
class WeaveFit:
    """An accepted fit: χ(τ) = a + b·τ + A·sin(Ωτ) + B·cos(Ωτ), τ from ``t_s``."""

    t_s: float
    period_s: float
    trend_rad_s: float
    sin_rad: float
    cos_rad: float
    r2: float

    @property
    def amplitude_rad(self) -> float:
        """Half the course's swing."""
        return math.hypot(self.sin_rad, self.cos_rad)

    def swing(self, tau_s: NDArray[np.float64]) -> NDArray[np.float64]:
        """g(τ): the fit without its constant (rad)."""
        om = 2.0 * math.pi / self.period_s
        return (self.trend_rad_s * tau_s + self.sin_rad * np.sin(om * tau_s)
                + self.cos_rad * np.cos(om * tau_s))


class WeaveForecaster:
    """One track's course history and the weave fitted to it (module docstring)."""

    def __init__(self, params: WeaveParams | None = None) -> None:
        self.params = params or WeaveParams()
        self._hist: deque[tuple[float, float]] = deque()
        self._version = 0
        self._memo: tuple[tuple[int, float], WeaveFit | None] | None = None
        self._restarts = 0
        self.fits = 0
        """Forecasts turned along an accepted fit."""

    def clear(self) -> None:
        """Forget the history (a new track: its course is not the old one's)."""
        self._hist.clear()
        self._version += 1

    def follow(self, t_s: float, course_rad: float | None, restarts: int) -> None:
        """The track's course at a fix (None: no track, or stopped) and its filter's restart
        count: a restart or no course clears the history, a course is observed."""
        if restarts != self._restarts:
            self._restarts = restarts
            self.clear()
        if course_rad is None:
            self.clear()
        else:
            self.observe(t_s, course_rad)

    def observe(self, t_s: float, course_rad: float) -> None:
        """The track's course at a fix; unwrapped against the last sample."""
        if not (math.isfinite(t_s) and math.isfinite(course_rad)):
            return
        if self._hist and t_s <= self._hist[-1][0]:
            if t_s < self._hist[-1][0]:
                self.clear()  # time went back: a restarted source, not this history
            else:
                self._hist.pop()
        if self._hist:
            last = self._hist[-1][1]
            course_rad = last + (course_rad - last + math.pi) % (2.0 * math.pi) - math.pi
        self._hist.append((t_s, course_rad))
        while self._hist and self._hist[0][0] < t_s - self.params.window_s:
            self._hist.popleft()
        self._version += 1

    def fit(self, t_s: float) -> WeaveFit | None:
        """The weave of the history, τ from ``t_s``, or None if it is not one."""
        key = (self._version, t_s)
        if self._memo is not None and self._memo[0] == key:
            return self._memo[1]
        out = self._fit(t_s)
        self._memo = (key, out)
        return out

    def _fit(self, t_s: float) -> WeaveFit | None:
        p = self.params
        if len(self._hist) < p.min_samples:
            return None
        arr = np.asarray(self._hist)
        tau, chi = arr[:, 0] - t_s, arr[:, 1]
        span = float(arr[-1, 0] - arr[0, 0])
        ones = np.ones_like(tau)
        trend = np.column_stack([ones, tau])
        c0 = np.linalg.lstsq(trend, chi, rcond=None)[0]
        r0 = float(np.sum((chi - trend @ c0) ** 2))
        if not r0 > 0.0:
            return None  # a straight or steadily turning track: nothing periodic in it
        def solve(period: float) -> tuple[float, float, NDArray[np.float64]]:
            om = 2.0 * math.pi / period
            a = np.column_stack([ones, tau, np.sin(om * tau), np.cos(om * tau)])
            coef = np.linalg.lstsq(a, chi, rcond=None)[0]
            return float(np.sum((chi - a @ coef) ** 2)), period, coef

        n = len(chi)
        tried = [solve(period) for period in p.periods_s if span >= p.min_periods * period
                 and n * period >= p.min_samples_per_period * span]
        if not tried:
            return None
        i = min(range(len(tried)), key=lambda k: tried[k][0])
        best = tried[i]
        if 0 < i < len(tried) - 1:
            # Between grid periods: the vertex of the parabola through the best and its
            # neighbours (in log period), if it fits better.
            (ra, pa, _), (rb, pb, _), (rc, pc, _) = tried[i - 1], best, tried[i + 1]
            la, lb, lc = math.log(pa), math.log(pb), math.log(pc)
            den = (la - lb) * (la - lc) * (lb - lc)
            ca = (lc * (rb - ra) + lb * (ra - rc) + la * (rc - rb)) / den
            cb = (lc * lc * (ra - rb) + lb * lb * (rc - ra) + la * la * (rb - rc)) / den
            if ca > 0.0:
                vertex = min(max(-cb / (2.0 * ca), la), lc)
                refined = solve(math.exp(vertex))
                if refined[0] < best[0]:
                    best = refined
        r, period, coef = best
        # R² adjusted for the two coefficients the swing adds (n − 4 against n − 2 dof).
        r2 = 1.0 - (r / (n - 4)) / (r0 / (n - 2))
        fit = WeaveFit(t_s, period, float(coef[1]), float(coef[2]), float(coef[3]), r2)
        if r2 < p.min_r2 or fit.amplitude_rad < p.min_amplitude_rad:
            return None
        return fit

    def apply(self, forecast: TargetForecast, course_now_rad: float) -> TargetForecast:
        """The forecast with its steps turned along the fitted weave (as it is without one).

        Each step keeps its length (the filter's speed and speed rate) and takes the course
        χ_now + g(s) − g(0) at its middle; the position covariance is the filter's.
        """
        fit = self.fit(forecast.t0_s)
        x, y = np.asarray(forecast.x_m, dtype=float), np.asarray(forecast.y_m, dtype=float)
        if fit is None or x.size < 2 or not math.isfinite(course_now_rad):
            return forecast
        steps = np.hypot(np.diff(x), np.diff(y))
        mid = (np.arange(steps.size) + 0.5) * forecast.dt_s
        chi = course_now_rad + fit.swing(mid) - fit.swing(np.zeros(1))[0]
        xs = np.concatenate([[x[0]], x[0] + np.cumsum(steps * np.cos(chi))])
        ys = np.concatenate([[y[0]], y[0] + np.cumsum(steps * np.sin(chi))])
        self.fits += 1
        return TargetForecast(forecast.t0_s, forecast.dt_s, xs, ys, forecast.pos_cov)
