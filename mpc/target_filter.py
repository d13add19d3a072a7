"""Target prediction (Eq. 4, for the controllers) and the Singer target filter.

`TargetFilter` is the default target tracker (behind `mpc.tracker.SingerTracker`, config
``[target] tracker = "singer"``); the IMM of mpc/tracker.py is the other choice, and
benchmarks/bench_tracker.py measures the two against each other.

Raw differences of noisy fixes make a useless turn rate, so the target's position is
filtered first: a linear Kalman filter on the Singer manoeuvring-target model (acceleration
as a first-order Gauss-Markov process; Singer, IEEE Trans. AES-6(4), 1970) per NED axis. Speed,
course, speed-rate and turn-rate follow from the filtered velocity and acceleration. The
prediction over the horizon is the paper's Eq. 4, corrected (docs/decisions.md D3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm

from mpc.types import TargetTrack

_CHI2_2DOF_999 = 13.8  # 99.9% gate on a 2-D position innovation


@dataclass(frozen=True, slots=True)
class TargetFilterParams:
    """Noise model of the target filter."""

    pos_std_m: float = 1.0
    """Standard deviation of one position fix (RTK ~0.02, AIS ~10, radar ~1% of range)."""
    vel_std_mps: float = 0.2
    """Standard deviation of a reported velocity (AIS SOG/COG, MAVLink vx/vy)."""
    accel_std_mps2: float = 0.05
    """Singer model: RMS manoeuvre acceleration of the target."""
    accel_tau_s: float = 60.0
    """Singer model: correlation time of the manoeuvre acceleration."""
    stopped_speed_mps: float = 0.15
    """Below this speed the course is held and the turn rate is zero (a stopped target)."""
    turn_rate_max_rad_s: float = math.radians(10.0)
    speed_rate_max_mps2: float = 1.0
    gate_misses_before_reset: int = 5
    """Consecutive gated-out fixes after which the filter restarts on the new position."""
    restart_vel_std_mps: float | None = None
    """None: a restart starts over with no velocity (speed 0, σ 5 m/s) unless the fix has
    one. A number: it keeps the last velocity estimate, its σ grown by this (RSS)."""


class TargetFilter:
    """Kalman filter on [x, y, vx, vy, ax, ay] from timestamped NED fixes."""

    def __init__(self, params: TargetFilterParams | None = None) -> None:
        self.params = params or TargetFilterParams()
        self._x: NDArray[np.float64] | None = None
        self._p: NDArray[np.float64] = np.eye(6)
        self._t: float = -math.inf
        self._held_course: float = 0.0
        self._misses = 0
        self._cache: dict[float, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
        self._kernels: dict[tuple[float, int], tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
        self.rejected = 0
        """Fixes refused: out of order, non-finite, or outside the innovation gate."""
        self.resets = 0

    @property
    def initialised(self) -> bool:
        """True once a first fix has been taken."""
        return self._x is not None

    @property
    def velocity_std_mps(self) -> float:
        """1σ of the velocity estimate (inf before the first fix)."""
        if self._x is None:
            return math.inf
        return math.sqrt(max(self._p[2, 2], self._p[3, 3]))

    @property
    def last_update_s(self) -> float:
        """Time of the last accepted fix (-inf before the first)."""
        return self._t

    def transition(self, dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Discrete F and Q of the Singer model over ``dt`` (state [x, y, vx, vy, ax, ay])."""
        return self._transition(dt)

    def _transition(self, dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Discrete F and Q of the Singer model for step dt (van Loan's method)."""
        # Keyed by dt itself: a rounded key would hand a later step the matrices of whichever
        # nearby dt came first, so the track would depend on when it was last looked at.
        key = dt
        cached = self._cache.get(key)
        if cached is not None:
            return cached
        alpha = 1.0 / self.params.accel_tau_s
        a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -alpha]])
        q_c = 2.0 * alpha * self.params.accel_std_mps2**2
        g = np.array([[0.0], [0.0], [1.0]])
        m = np.zeros((6, 6))
        m[:3, :3] = -a
        m[:3, 3:] = g @ g.T * q_c
        m[3:, 3:] = a.T
        e = expm(m * dt)
        f1 = e[3:, 3:].T
        q1 = f1 @ e[:3, 3:]
        # State order [x, y, vx, vy, ax, ay]: interleave two identical axes.
        idx = [0, 2, 4]
        f = np.zeros((6, 6))
        q = np.zeros((6, 6))
        for axis in (0, 1):
            ii = [i + axis for i in idx]
            f[np.ix_(ii, ii)] = f1
            q[np.ix_(ii, ii)] = q1
        if len(self._cache) > 64:
            self._cache.clear()
        self._cache[key] = (f, q)
        return f, q

    def forecast_kernel(self, dt_s: float, n_steps: int
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The position rows of F^j and the noise the prediction adds by step j, j = 0..n:
        (n+1, 2, 6) and (n+1, 2, 2). n predictions of ``dt_s`` from (x, P) give the position
        F^j x and its covariance (F^j P F^jᵀ)[:2, :2] + Σ_{i<j} (F^i Q F^iᵀ)[:2, :2], the
        recursion P ← F P Fᵀ + Q unrolled; cached per (dt, n), as the transition is."""
        key = (dt_s, n_steps)
        cached = self._kernels.get(key)
        if cached is not None:
            return cached
        f, q = self._transition(dt_s)
        rows = np.empty((n_steps + 1, 2, 6))
        noise = np.empty((n_steps + 1, 2, 2))
        fj = np.eye(6)
        acc = np.zeros((6, 6))
        for j in range(n_steps + 1):
            rows[j], noise[j] = fj[:2], acc[:2, :2]
            acc = f @ acc @ f.T + q
            fj = f @ fj
        if len(self._kernels) > 16:
            self._kernels.clear()
        self._kernels[key] = (rows, noise)
        return rows, noise

    def _start(self, t_s: float, x_m: float, y_m: float, vel: tuple[float, float] | None) -> None:
        p = self.params
        self._x = np.array([x_m, y_m, 0.0, 0.0, 0.0, 0.0])
        vel_var = 25.0
        if vel is not None:
            self._x[2:4] = vel
            vel_var = p.vel_std_mps**2
        self._p = np.diag([p.pos_std_m**2] * 2 + [vel_var] * 2 + [p.accel_std_mps2**2] * 2)
        self._t = t_s
        self._misses = 0

    def update(
        self, t_s: float, x_m: float, y_m: float, vel_n_mps: float | None = None,
        vel_e_mps: float | None = None, pos_std_m: float | None = None,
    ) -> bool:
        """Take one fix (and optionally a velocity); return False if it was refused."""
        values = [t_s, x_m, y_m] + [v for v in (vel_n_mps, vel_e_mps) if v is not None]
        if not all(math.isfinite(v) for v in values):
            self.rejected += 1
            return False
        vel = (vel_n_mps, vel_e_mps) if vel_n_mps is not None and vel_e_mps is not None else None
        if self._x is None:
            self._start(t_s, x_m, y_m, vel)
            return True
        dt = t_s - self._t
        if dt < 0.0:
            self.rejected += 1
            return False
        x, p = self._predict(dt)
        std = self.params.pos_std_m if pos_std_m is None else pos_std_m
        # H takes the first m states (position, and velocity when given): H x, H P Hᵀ and
        # H P are those rows and columns of x and P, K H is K in the first m columns, and
        # K R Kᵀ with R diagonal is (K scaled by R's diagonal) Kᵀ.
        m = 2 if vel is None else 4
        z = np.array([x_m, y_m] if vel is None else [x_m, y_m, vel[0], vel[1]])
        r_diag = np.array([std**2] * 2 + ([self.params.vel_std_mps**2] * 2
                                          if vel is not None else []))
        innov = z - x[:m]
        s = p[:m, :m] + np.diag(r_diag)
        d2 = float(innov[:2] @ np.linalg.solve(s[:2, :2], innov[:2]))
        if d2 > _CHI2_2DOF_999:
            self._misses += 1
            self.rejected += 1
            if self._misses >= self.params.gate_misses_before_reset:
                self.resets += 1
                grow = self.params.restart_vel_std_mps
                if vel is None and grow is not None:
                    # Keep the last velocity (the fixes say where, not how fast), less sure.
                    v_var = float(max(p[2, 2], p[3, 3])) + grow**2
                    self._start(t_s, x_m, y_m, (float(x[2]), float(x[3])))
                    self._p[2, 2] = self._p[3, 3] = v_var
                else:
                    self._start(t_s, x_m, y_m, vel)
                return True
            return False
        self._misses = 0
        k = np.linalg.solve(s, p[:m]).T
        self._x = x + k @ innov
        i_kh = np.eye(6)
        i_kh[:, :m] -= k
        self._p = i_kh @ p @ i_kh.T + (k * r_diag) @ k.T  # Joseph form
        self._t = t_s
        return True

    def _predict(self, dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        assert self._x is not None
        if dt == 0.0:
            return self._x.copy(), self._p.copy()
        f, q = self._transition(dt)
        return f @ self._x, f @ self._p @ f.T + q

    def state_at(self, t_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """State [x, y, vx, vy, ax, ay] and its covariance predicted to ``t_s`` (after the
        first fix)."""
        return self._predict(max(0.0, t_s - self._t))

    def track(self, t_s: float, state: NDArray[np.float64] | None = None
              ) -> TargetTrack | None:
        """The target's filtered state extrapolated to ``t_s`` (None before the first fix);
        ``state``: that extrapolation already made (`state_at`'s first value)."""
        if self._x is None:
            return None
        x = self._predict(max(0.0, t_s - self._t))[0] if state is None else state
        px, py, vx, vy, ax, ay = (float(v) for v in x)
        p = self.params
        speed = math.hypot(vx, vy)
        if speed < p.stopped_speed_mps:
            # A stopped target has no course: hold the last one so the zone stays put.
            return TargetTrack(t_s, px, py, self._held_course, speed, 0.0, 0.0)
        course = math.atan2(vy, vx)
        self._held_course = course
        speed_rate = (vx * ax + vy * ay) / speed
        turn_rate = (vx * ay - vy * ax) / (speed * speed)
        return TargetTrack(
            t_s, px, py, course, speed,
            max(-p.speed_rate_max_mps2, min(p.speed_rate_max_mps2, speed_rate)),
            max(-p.turn_rate_max_rad_s, min(p.turn_rate_max_rad_s, turn_rate)),
        )


@dataclass(frozen=True, slots=True)
class TargetPrediction:
    """The target over the horizon: index 0 is now, index j is k + j."""

    x_m: NDArray[np.float64]
    y_m: NDArray[np.float64]
    course_rad: NDArray[np.float64]
    speed_mps: NDArray[np.float64]


def predict_target(track: TargetTrack, n_steps: int, dt_s: float) -> TargetPrediction:
    """Eq. 4, corrected: constant speed-rate, constant turn-rate over n_steps of dt_s."""
    x = np.empty(n_steps + 1)
    y = np.empty(n_steps + 1)
    c = np.empty(n_steps + 1)
    v = np.empty(n_steps + 1)
    x[0], y[0], c[0], v[0] = track.x_m, track.y_m, track.course_rad, track.speed_mps
    for j in range(n_steps):
        x[j + 1] = x[j] + v[j] * math.cos(c[j]) * dt_s  # Eq. 4: x̄ += v̄·cos(ᾱ)·T_c
        y[j + 1] = y[j] + v[j] * math.sin(c[j]) * dt_s
        v[j + 1] = max(0.0, v[j] + track.speed_rate_mps2 * dt_s)
        c[j + 1] = c[j] + track.turn_rate_rad_s * dt_s
    return TargetPrediction(x, y, c, v)


def predict_target_steps(track: TargetTrack, step_s: NDArray[np.float64], max_dt_s: float,
                         hold_after_s: float = math.inf) -> TargetPrediction:
    """Eq. 4 over steps of the given lengths (s), each integrated in equal parts of at most
    ``max_dt_s`` (equal steps of ``max_dt_s`` give ``predict_target``'s numbers). From
    ``hold_after_s`` on the speed rate and turn rate are taken as zero, course and speed
    held: a long horizon does not extrapolate a turn past what a track can tell."""
    parts = np.maximum(1, np.ceil(step_s / max_dt_s - 1e-9).astype(np.int64))
    dt = np.repeat(step_s / parts, parts)
    t_start = np.concatenate([[0.0], np.cumsum(dt)[:-1]])
    live = np.minimum(t_start, hold_after_s)
    c = track.course_rad + track.turn_rate_rad_s * live
    v = np.maximum(0.0, track.speed_mps + track.speed_rate_mps2 * live)
    ends = np.cumsum(parts)
    t_end = np.minimum(np.cumsum(dt)[ends - 1], hold_after_s)
    x = np.concatenate([[track.x_m], track.x_m + np.cumsum(v * np.cos(c) * dt)[ends - 1]])
    y = np.concatenate([[track.y_m], track.y_m + np.cumsum(v * np.sin(c) * dt)[ends - 1]])
    course = np.concatenate([[track.course_rad], track.course_rad + track.turn_rate_rad_s * t_end])
    speed = np.concatenate([[track.speed_mps],
                            np.maximum(0.0, track.speed_mps + track.speed_rate_mps2 * t_end)])
    return TargetPrediction(x, y, course, speed)
