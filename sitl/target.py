"""The target vessel: its truth trajectory from a scenario and noisy observations of it.

A track of legs is integrated once on a fine grid (speed changes at the target's
acceleration, turns at constant rate) and read back by interpolation; a sinusoidal track is
evaluated in closed form. Observations come at the source's rate with the source's noise:
cartesian (AIS, MAVLink) or polar about own ship (radar), optionally with velocity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sitl.scenario import TargetSourceSpec, TargetSpec

GRID_DT_S = 0.05
"""Step of the grid a track of legs is integrated on (interpolation error ~ v·dt²·r)."""


@dataclass(frozen=True, slots=True)
class TargetState:
    """The target's true state at ``t_s`` (NED, SI)."""

    t_s: float
    x_m: float
    y_m: float
    course_rad: float
    speed_mps: float
    turn_rate_rad_s: float = 0.0
    speed_rate_mps2: float = 0.0


@dataclass(frozen=True, slots=True)
class TargetFix:
    """One observation of the target: position and, if the source gives it, velocity."""

    t_s: float
    x_m: float
    y_m: float
    vel_n_mps: float | None = None
    vel_e_mps: float | None = None


class TargetTrajectory:
    """The target's truth as a function of time, built from a :class:`TargetSpec`."""

    def __init__(self, spec: TargetSpec, duration_s: float) -> None:
        self.spec = spec
        self.duration_s = duration_s
        self._last: TargetState | None = None
        if spec.track == "legs":
            self._build_legs(duration_s)

    def _build_legs(self, duration_s: float) -> None:
        """Integrate the legs on a fine grid (after the last leg: straight on, same speed).

        On Python floats (numpy scalars cost microseconds each, and the grid has tens of
        thousands of points), the arrays made at the end.
        """
        spec = self.spec
        n = math.ceil(duration_s / GRID_DT_S) + 2
        t = np.arange(n) * GRID_DT_S
        x = [0.0] * n
        y = [0.0] * n
        course = [0.0] * n
        speed = [0.0] * n
        rate = [0.0] * n
        accel = [0.0] * n
        ends = np.cumsum([leg.duration_s for leg in spec.legs]).tolist()
        cruise = spec.speed_mps
        x[0], y[0], course[0], speed[0] = (float(spec.x_m), float(spec.y_m),
                                           float(spec.course_rad), float(spec.speed_mps))
        dv_max = spec.accel_mps2 * GRID_DT_S
        leg_i = 0
        legs = spec.legs
        for k, tk in enumerate(t[:-1].tolist()):
            while leg_i < len(legs) and tk >= ends[leg_i] - 1e-9:
                leg_i += 1
            leg = legs[leg_i] if leg_i < len(legs) else None
            if leg is not None and leg.kind != "stop" and leg.speed_mps is not None:
                cruise = leg.speed_mps
            v_goal = 0.0 if (leg is not None and leg.kind == "stop") else cruise
            dv = min(max(v_goal - speed[k], -dv_max), dv_max)  # np.clip on a scalar
            r = leg.turn_rate_rad_s if (leg is not None and leg.kind == "turn") else 0.0
            rate[k] = r
            accel[k] = dv / GRID_DT_S
            v_mid = speed[k] + 0.5 * dv
            c_mid = course[k] + 0.5 * r * GRID_DT_S
            x[k + 1] = x[k] + v_mid * math.cos(c_mid) * GRID_DT_S
            y[k + 1] = y[k] + v_mid * math.sin(c_mid) * GRID_DT_S
            course[k + 1] = course[k] + r * GRID_DT_S
            speed[k + 1] = speed[k] + dv
        rate[-1], accel[-1] = rate[-2], accel[-2]
        x, y, course, speed, rate, accel = (np.array(a, dtype=float)
                                            for a in (x, y, course, speed, rate, accel))
        self._t, self._x, self._y = t, x, y
        self._course, self._speed, self._rate, self._accel = course, speed, rate, accel

    def state(self, t_s: float) -> TargetState:
        """The target's state at ``t_s``: the same floats as ``states`` at that one time.

        One report of the target asks for the state at its time two or three times (the
        fix, the reported motion, the truth beside it), so the last one is kept. A
        sinusoid is computed on floats (``_sine_at``), not through one-element arrays."""
        t_s = float(t_s)
        last = self._last
        if last is not None and last.t_s == t_s \
                and math.copysign(1.0, last.t_s) == math.copysign(1.0, t_s):
            return last
        if self.spec.track == "sine":
            x, y, c, v, r, a = self._sine_at(t_s)
            state = TargetState(t_s, x, y, _wrap_course(c), v, r, a)
        else:
            xs, ys, cs, vs, rs, accs = self.states(np.array([t_s]))
            state = TargetState(t_s, float(xs[0]), float(ys[0]), float(cs[0]), float(vs[0]),
                                float(rs[0]), float(accs[0]))
        self._last = state
        return state

    def states(self, t_s: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """Arrays (x, y, course wrapped to (-π, π], speed, turn rate, speed rate) at ``t_s``.

        Before t = 0 a track of legs runs straight at its initial course and speed (the
        target was under way before the run began); a sinusoid simply extends backwards.
        """
        t = np.asarray(t_s, dtype=float)
        if self.spec.track == "sine":
            x, y, c, v, r, a = self._sine(t)
        else:
            x, y, c, v, r, a = self._legs(t)
        return x, y, _wrap_course(c), v, r, a

    def _legs(self, t_s: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """Interpolate the integrated legs; extrapolate straight back before t = 0."""
        spec = self.spec
        before = np.minimum(t_s, 0.0)
        t = np.maximum(t_s, 0.0)
        # Steps are piecewise constant: take the rate of the interval t falls in.
        idx = np.clip(np.floor(t / GRID_DT_S).astype(int), 0, len(self._t) - 1)
        x = np.interp(t, self._t, self._x)
        y = np.interp(t, self._t, self._y)
        c = np.interp(t, self._t, self._course)
        v = np.interp(t, self._t, self._speed)
        r = np.where(before < 0.0, 0.0, self._rate[idx])
        a = np.where(before < 0.0, 0.0, self._accel[idx])
        x = x + spec.speed_mps * before * math.cos(spec.course_rad)
        y = y + spec.speed_mps * before * math.sin(spec.course_rad)
        return x, y, c, v, r, a

    def _sine(self, t: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """Along-track at constant speed V, lateral offset A·cos(ω(t − t_peak)), + starboard."""
        spec = self.spec
        assert spec.sine is not None
        amp, omega = spec.sine.amplitude_m, 2.0 * math.pi / spec.sine.period_s
        phase = omega * (t - spec.sine.peak_time_s)
        along = spec.speed_mps * t
        lat = amp * np.cos(phase)
        lat_rate = -amp * omega * np.sin(phase)
        lat_acc = -amp * omega**2 * np.cos(phase)
        c0 = spec.course_rad
        cos0, sin0 = math.cos(c0), math.sin(c0)
        # Lateral axis = starboard of the base course: (−sin c0, cos c0) in NED.
        x = spec.x_m + along * cos0 - lat * sin0
        y = spec.y_m + along * sin0 + lat * cos0
        v_along = spec.speed_mps
        speed = np.hypot(v_along, lat_rate)
        course = c0 + np.arctan2(lat_rate, v_along)
        denom = np.maximum(v_along**2 + lat_rate**2, 1e-12)
        turn_rate = v_along * lat_acc / denom
        speed_rate = lat_rate * lat_acc / np.maximum(speed, 1e-9)
        return x, y, course, speed, turn_rate, speed_rate

    def _sine_at(self, t: float) -> tuple[float, float, float, float, float, float]:
        """``_sine`` at one time on floats: the same operations in the same order, numpy's
        own functions for cos, sin, hypot and arctan2 (on a float they run the loop a
        one-element array runs, so the bits are the array path's; tests/sitl/test_target.py
        holds the two equal). ~6 µs against ~25 µs through arrays."""
        spec = self.spec
        assert spec.sine is not None
        amp, omega = spec.sine.amplitude_m, 2.0 * math.pi / spec.sine.period_s
        phase = omega * (t - spec.sine.peak_time_s)
        along = spec.speed_mps * t
        cos_phase, sin_phase = float(np.cos(phase)), float(np.sin(phase))
        lat = amp * cos_phase
        lat_rate = -amp * omega * sin_phase
        lat_acc = -amp * omega**2 * cos_phase
        c0 = spec.course_rad
        cos0, sin0 = math.cos(c0), math.sin(c0)
        x = spec.x_m + along * cos0 - lat * sin0
        y = spec.y_m + along * sin0 + lat * cos0
        v_along = spec.speed_mps
        speed = float(np.hypot(v_along, lat_rate))
        course = c0 + float(np.arctan2(lat_rate, v_along))
        # lat_rate * lat_rate: numpy squares an array by multiplying, Python's ** calls pow,
        # which may round differently. max(): as np.maximum, a NaN stays NaN.
        denom = max(v_along**2 + lat_rate * lat_rate, 1e-12)
        turn_rate = v_along * lat_acc / denom
        speed_rate = lat_rate * lat_acc / max(speed, 1e-9)
        return x, y, course, speed, turn_rate, speed_rate


def _wrap_course(c: Any) -> Any:
    """Course wrapped to (-π, π], for an array or a float (the same numpy function for
    both, so a float gets the array's bits)."""
    wrapped = -(np.mod(-c + math.pi, 2.0 * math.pi) - math.pi)
    return float(wrapped) if isinstance(c, float) else wrapped


KNOT_MPS = 1852.0 / 3600.0
AIS_TURNING_RATE_RAD_S = math.radians(5.0) / 30.0
"""A Class A transponder counts as changing course above this rate of turn (5° in 30 s; the
threshold is the transponder's, taken here as IEC 61993-2's heading-change criterion)."""


def ais_class_a_interval_s(speed_mps: float, turn_rate_rad_s: float) -> float:
    """Class A position-report interval under way, ITU-R M.1371-5 Annex 1 Table 1.

    0-14 kn: 10 s (3⅓ s changing course); 14-23 kn: 6 s (2 s changing course); over 23 kn:
    2 s.
    """
    kn = speed_mps / KNOT_MPS
    turning = abs(turn_rate_rad_s) > AIS_TURNING_RATE_RAD_S
    if kn > 23.0:
        return 2.0
    if kn > 14.0:
        return 2.0 if turning else 6.0
    return 10.0 / 3.0 if turning else 10.0


AIS_CLASS_A_LONGEST_S = 10.0
"""The longest Class A interval under way: what a daemon should expect at worst."""


class TargetSensor:
    """Noisy fixes of the target, the first at ``start_s``: every 1 / rate_hz, or on an AIS
    Class A transponder's speed- and turn-dependent schedule (``schedule = "ais-class-a"``)."""

    def __init__(self, spec: TargetSourceSpec, trajectory: TargetTrajectory,
                 rng: np.random.Generator, start_s: float = 0.0) -> None:
        self.spec = spec
        self.trajectory = trajectory
        self.rng = rng
        self.start_s = float(start_s)
        self._next_k = 0
        self._times: list[float] = [self.start_s]

    @property
    def period_s(self) -> float:
        """Nominal time between fixes (the longest interval on an AIS schedule)."""
        if self.spec.schedule == "ais-class-a":
            return AIS_CLASS_A_LONGEST_S
        return 1.0 / self.spec.rate_hz

    def report_time(self, k: int) -> float:
        """Time of fix k (k = 0 at ``start_s``)."""
        if self.spec.schedule != "ais-class-a":
            return self.start_s + k * (1.0 / self.spec.rate_hz)
        while len(self._times) <= k:
            t = self._times[-1]
            st = self.trajectory.state(t)
            self._times.append(t + ais_class_a_interval_s(st.speed_mps, st.turn_rate_rad_s))
        return self._times[k]

    def first_index_at_or_after(self, t_s: float) -> int:
        """Index of the first fix at or after ``t_s``."""
        k = 0
        if self.spec.schedule != "ais-class-a":
            return max(0, math.ceil((t_s - self.start_s) * self.spec.rate_hz - 1e-9))
        while self.report_time(k) < t_s - 1e-9:
            k += 1
        return k

    def due(self, t_s: float) -> list[float]:
        """Times of the fixes not yet taken that fall at or before ``t_s``."""
        out = []
        while self.report_time(self._next_k) <= t_s + 1e-9:
            out.append(self.report_time(self._next_k))
            self._next_k += 1
        return out

    def observe(self, t_s: float, own_x_m: float, own_y_m: float) -> TargetFix:
        """One fix of the target at ``t_s``, seen from own ship at (own_x_m, own_y_m)."""
        s = self.spec
        truth = self.trajectory.state(t_s)
        x, y = truth.x_m, truth.y_m
        if s.range_sigma_m > 0.0 or s.bearing_sigma_rad > 0.0:
            dx, dy = x - own_x_m, y - own_y_m
            rng = math.hypot(dx, dy) + s.range_sigma_m * self.rng.standard_normal()
            brg = math.atan2(dy, dx) + s.bearing_sigma_rad * self.rng.standard_normal()
            x, y = own_x_m + rng * math.cos(brg), own_y_m + rng * math.sin(brg)
        if s.position_sigma_m > 0.0:
            ex, ey = self.rng.standard_normal(2)
            x += s.position_sigma_m * float(ex)
            y += s.position_sigma_m * float(ey)
        if not s.reports_velocity:
            return TargetFix(t_s, x, y)
        vn = truth.speed_mps * math.cos(truth.course_rad)
        ve = truth.speed_mps * math.sin(truth.course_rad)
        if s.velocity_sigma_mps > 0.0:
            en, ee = self.rng.standard_normal(2)
            vn += s.velocity_sigma_mps * float(en)
            ve += s.velocity_sigma_mps * float(ee)
        return TargetFix(t_s, x, y, vn, ve)
