"""The target's track: an interacting-multiple-model (IMM) filter on radar, AIS or MAVLink.

The motion models (`MotionModel`, `ship_models`) share one state ``[x, y, v_n, v_e, ω]``
(NED m, m/s, course rate rad/s, + clockwise): constant velocity (CV, ω held at 0); the
coordinated turn at a known rate (Bar-Shalom, Li & Kirubarajan, *Estimation with
Applications to Tracking and Navigation*, 2001, Sec. 11.7.1), at each rate of a ship's
turn-rate grid (±1.5°/s, ±3°/s); and the nearly coordinated turn with ω estimated (ω a
random walk; BLK Sec. 11.7.2), for turns off the grid. The estimated-ω CT is nonlinear, so
all are run as extended Kalman filters (the others are linear: their EKF is the Kalman
filter). The IMM cycle is Blom & Bar-Shalom's (IEEE Trans. AC-33(8), 1988; BLK Sec. 11.6.6):
mix by the mode-transition probabilities, predict and update each model, weigh the models
by their measurement likelihoods, combine by moment matching (the mean and covariance of the
mixture, the spread of the models' means included). Mode switching is a continuous-time
Markov chain: a model is kept over dt with probability exp(−dt / its sojourn time) and left
for each other model alike, so irregular report intervals (AIS, dropouts) are exact. The
forecast is the mixture's, propagated with the same transitions (the mean-square-optimal
prediction under the model; the most likely model alone forecast worse, see
docs/evaluation.md).

Measurements, one model per source (`Measurement`):

- **radar**: range and true bearing from own ship, with σ_r and σ_θ, updated in polar
  coordinates by the EKF (no converted-measurement bias at long range);
- **position** (AIS, MAVLink, a radar's TLL alone): NED position with σ per axis, plus, if
  given, the reported velocity: SOG/COG with σ_SOG and σ_COG (converted to N/E with the
  Jacobian of (SOG, COG) → (v_n, v_e)), or a N/E velocity with σ per axis (MAVLink).

**Gate.** A measurement whose normalised innovation squared (NIS) exceeds, on every model's
prediction, the chi-square quantile at `TrackerParams.gate_probability` (0.9999: 18.4 on two
degrees of freedom) is refused: a true fix is refused once in 10 000. After
`misses_before_restart` refused fixes in a row the track restarts on the new position and
keeps its last velocity, with its covariance grown (a restart never reports speed 0).

**Start.** A measurement with velocity starts a track at once; without one (radar), the
first fix is held and the second makes the velocity by difference (two-point start), so
no made-up velocity is ever reported.

**Coasting.** Between fixes the track is the prediction from the last one, with covariance
growing as the models say; `TrackEstimate.coasting` is set once the last fix is older than
`coast_after_periods` of the measured report interval.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from mpc.target_filter import TargetFilter, TargetFilterParams
from mpc.types import TRACKERS, TargetForecast, TargetTrack
from mpc.weave import WeaveForecaster

__all__ = [
    "TRACKERS",
    "ImmTracker",
    "Measurement",
    "SingerTracker",
    "SourceNoise",
    "TargetFeed",
    "TrackEstimate",
    "TrackerParams",
    "ais_velocity_cov",
    "track_timeout_s",
]

N_X = 5
"""State size: x, y, v_n, v_e, ω."""
PREDICT_STEP_S = 1.0
"""Longest step of one EKF prediction."""
IEKF_ITERATIONS = 3
"""Relinearisations of a polar update (the iterated EKF)."""


@dataclass(frozen=True, slots=True)
class MotionModel:
    """One model of the IMM: its process noise, its mode's mean sojourn time, its start μ."""

    name: str
    turn: bool
    """False: constant velocity (ω held at 0); True: coordinated turn (ω a random walk)."""
    accel_std_mps2: float
    """√(power spectral density) of the white acceleration noise, m/s²/√Hz."""
    turn_accel_std_rad_s2: float = 0.0
    """CT: √PSD of the white noise on dω/dt, rad/s²/√Hz."""
    turn_rate_rad_s: float | None = None
    """CT with a known turn rate (BLK Sec. 11.7.1): ω is this value, not estimated."""
    sojourn_s: float = 30.0
    """Mean time the target stays in this mode (the transition matrix's diagonal)."""
    mu0: float = 0.5
    """Probability of this model when a track starts (normalised over the models)."""


SHIP_TURN_RATES_RAD_S = (math.radians(1.5), math.radians(3.0))
"""The turn-rate grid of the known-rate CT models (each to port and to starboard): a ship
under way turns at 1-3°/s (the built-in scenarios' 2°/s and 3°/s turns, a full-scale
rate-of-turn indicator's working range); between grid points the IMM's mixture
interpolates, so each model's own acceleration noise stays small (0.03 m/s²/√Hz)."""


def ship_models() -> tuple[MotionModel, ...]:
    """The default IMM: CV; CT at each rate of `SHIP_TURN_RATES_RAD_S` to port and to
    starboard; and a CT with ω estimated, for turns off the grid (a model-scale ship's
    10°/s, a turn's onset). Sojourn times are the modes' mean durations: a ship holds its
    course for a couple of minutes between alterations (CV: 120 s; a 2.5 s radar sweep keeps
    the mode with p = exp(−2.5/120) = 0.98); a turn of 30-45 s moves its weight between the
    grid's rates as it starts, holds and ends, so each known-rate CT is held ~15 s
    (p = 0.85 per sweep); the estimated-ω CT is a transient of ~10 s."""
    turns: list[MotionModel] = []
    for w in SHIP_TURN_RATES_RAD_S:
        for sign, side in ((1.0, "stbd"), (-1.0, "port")):
            turns.append(MotionModel(f"ct{math.degrees(w):g}{side}", True, 0.03,
                                     turn_rate_rad_s=sign * w, sojourn_s=15.0, mu0=0.1))
    return (MotionModel("cv", False, 0.02, sojourn_s=120.0, mu0=0.5), *turns,
            MotionModel("ct", True, 0.15, math.radians(2.0), sojourn_s=10.0, mu0=0.1))


DEFAULT_MODELS = ship_models()


@dataclass(frozen=True, slots=True)
class TrackerParams:
    """Process noise, mode switching, gate and start-up of the IMM tracker."""

    models: tuple[MotionModel, ...] = DEFAULT_MODELS
    turn_rate_max_rad_s: float = math.radians(10.0)
    """A turn rate beyond this is not a ship: ω is clipped there in the output."""
    gate_probability: float = 0.9999
    """Chance that a true measurement passes the gate (chi-square on 2 dof)."""
    misses_before_restart: int = 4
    """Consecutive gated-out fixes after which the track restarts on the new position."""
    restart_vel_std_mps: float = 1.5
    """Added to the velocity's σ (RSS) when a track restarts on its last velocity."""
    start_turn_std_rad_s: float = math.radians(1.0)
    """σ of ω at a track's start (ω starts at 0)."""
    coast_after_periods: float = 1.5
    """The track is coasting once its last fix is this many report intervals old."""
    max_start_gap_s: float = 60.0
    """Two fixes further apart than this do not make a two-point velocity."""

    @property
    def gate_nis(self) -> float:
        """The gate's threshold on the innovation's NIS (2 degrees of freedom)."""
        # The chi-square(2) quantile in closed form: its CDF is 1 − exp(−x/2).
        return -2.0 * math.log1p(-self.gate_probability)


@dataclass(frozen=True, slots=True)
class Measurement:
    """One observation of the target in NED, with its noise.

    Either ``range_m``/``bearing_rad`` from own ship at (``own_x_m``, ``own_y_m``) (radar),
    or ``x_m``/``y_m`` (a position). Optionally a velocity: N/E with ``vel_cov`` (2×2).
    """

    t_s: float
    x_m: float | None = None
    y_m: float | None = None
    pos_std_m: float = 1.0
    range_m: float | None = None
    bearing_rad: float | None = None
    own_x_m: float = 0.0
    own_y_m: float = 0.0
    range_std_m: float = 10.0
    bearing_std_rad: float = math.radians(0.5)
    vel_n_mps: float | None = None
    vel_e_mps: float | None = None
    vel_cov: tuple[tuple[float, float], tuple[float, float]] | None = None

    @property
    def polar(self) -> bool:
        """True for a range/bearing measurement."""
        return self.range_m is not None

    @property
    def has_velocity(self) -> bool:
        """True if a velocity comes with the position."""
        return self.vel_n_mps is not None and self.vel_e_mps is not None

    def position(self) -> tuple[float, float]:
        """The measured position in NED (a polar one converted)."""
        if self.polar:
            assert self.range_m is not None and self.bearing_rad is not None
            return (self.own_x_m + self.range_m * math.cos(self.bearing_rad),
                    self.own_y_m + self.range_m * math.sin(self.bearing_rad))
        assert self.x_m is not None and self.y_m is not None
        return self.x_m, self.y_m

    def position_cov(self) -> NDArray[np.float64]:
        """2×2 covariance of `position` (a polar one by the converted-measurement Jacobian)."""
        if not self.polar:
            return np.eye(2) * self.pos_std_m**2
        assert self.range_m is not None and self.bearing_rad is not None
        c, s = math.cos(self.bearing_rad), math.sin(self.bearing_rad)
        j = np.array([[c, -self.range_m * s], [s, self.range_m * c]])
        return j @ np.diag([self.range_std_m**2, self.bearing_std_rad**2]) @ j.T

    def finite(self) -> bool:
        """True if every value given is a finite number."""
        values = [self.t_s, self.pos_std_m, self.own_x_m, self.own_y_m, self.range_std_m,
                  self.bearing_std_rad]
        values += [v for v in (self.x_m, self.y_m, self.range_m, self.bearing_rad,
                               self.vel_n_mps, self.vel_e_mps) if v is not None]
        if self.vel_cov is not None:
            values += [*self.vel_cov[0], *self.vel_cov[1]]
        if not all(math.isfinite(v) for v in values):
            return False
        x, y = self.position()
        speed = (math.hypot(self.vel_n_mps, self.vel_e_mps)
                 if self.vel_n_mps is not None and self.vel_e_mps is not None else 0.0)
        stds = [self.pos_std_m] if not self.polar else [self.range_std_m, self.bearing_std_rad]
        return (abs(x) <= MAX_POSITION_M and abs(y) <= MAX_POSITION_M
                and speed <= MAX_SPEED_MPS and all(0.0 < s <= MAX_POSITION_M for s in stds))


MAX_POSITION_M = 1.0e7
"""A position further than this from the origin is absurd (the tangent plane is local)."""
MAX_SPEED_MPS = 100.0
"""A reported speed above this is absurd for a vessel."""


AIS_SOG_STEP_MPS = 0.1 * 1852.0 / 3600.0
"""An AIS position report's SOG resolution: 0.1 kn (ITU-R M.1371-5, Table 50)."""
AIS_COG_STEP_RAD = math.radians(0.1)
"""... and its COG resolution: 0.1°."""


def ais_velocity_cov(sog_mps: float, cog_rad: float, vel_std_mps: float
                     ) -> tuple[tuple[float, float], tuple[float, float]]:
    """N/E covariance of the velocity an AIS report's SOG/COG gives: the transponder's GNSS
    velocity error, ``vel_std_mps`` on each of north and east (so the COG's error is
    σ/SOG, large at low speed), plus the message's rounding of SOG to 0.1 kn and COG to
    0.1° (uniform: step/√12), carried through J = ∂(v_n, v_e)/∂(SOG, COG)."""
    c, s = math.cos(cog_rad), math.sin(cog_rad)
    j = np.array([[c, -sog_mps * s], [s, sog_mps * c]])
    rounding = np.diag([AIS_SOG_STEP_MPS**2 / 12.0, AIS_COG_STEP_RAD**2 / 12.0])
    cov = j @ rounding @ j.T + np.eye(2) * (vel_std_mps**2 + 1e-6)
    return (float(cov[0, 0]), float(cov[0, 1])), (float(cov[1, 0]), float(cov[1, 1]))


@dataclass(frozen=True, slots=True)
class TrackEstimate:
    """The combined IMM state at ``t_s`` and what the tracker knows of it."""

    t_s: float
    x: NDArray[np.float64]
    """[x, y, v_n, v_e, ω]."""
    cov: NDArray[np.float64]
    mode_probabilities: tuple[float, ...]
    """Each model's probability (in `TrackerParams.models` order)."""
    age_s: float
    """Seconds since the last measurement taken."""
    coasting: bool
    speed_mps: float = math.nan
    """The mixture's mean speed Σ μ_j |v_j|. While coasting the turn models' velocities fan
    out, so the mean velocity vector (``x[2:4]``) shortens although no model slows down:
    this, not |mean v|, is the target's speed."""


@dataclass
class _Model:
    x: NDArray[np.float64]
    p: NDArray[np.float64]


@dataclass
class _Counts:
    accepted: int = 0
    rejected: int = 0
    """Refused: out of order, non-finite, or outside the gate."""
    gated: int = 0
    restarts: int = 0
    nis_sum: float = 0.0
    nis_n: int = 0
    intervals: list[float] = field(default_factory=list)


def _wrap(a: float) -> float:
    """An angle in (−π, π]."""
    return -((-a + math.pi) % (2.0 * math.pi) - math.pi)


class ImmTracker:
    """The IMM of `TrackerParams.models` on timestamped measurements (module docstring)."""

    def __init__(self, params: TrackerParams | None = None) -> None:
        self.params = params or TrackerParams()
        self._gate = self.params.gate_nis
        self._models: list[_Model] | None = None
        self._specs = self.params.models
        self._n = len(self._specs)
        self._mu = self._mu0()
        if not self._specs:
            raise ValueError("TrackerParams.models: at least one motion model is needed")
        self._t = -math.inf
        self._pending: Measurement | None = None
        self._refused: Measurement | None = None
        self._misses = 0
        self.counts = _Counts()

    # ---- state ---------------------------------------------------------------------------

    @property
    def started(self) -> bool:
        """True once a track exists (a velocity is known)."""
        return self._models is not None

    @property
    def last_update_s(self) -> float:
        """Time of the last measurement taken (-inf before the first)."""
        return self._t

    @property
    def report_interval_s(self) -> float:
        """Median interval between measurements taken (inf before two)."""
        iv = self.counts.intervals
        return float(np.median(iv)) if iv else math.inf

    @property
    def mode_probabilities(self) -> tuple[float, ...]:
        """Each model's probability after the last update (in `TrackerParams.models` order)."""
        return tuple(float(m) for m in self._mu)

    def _mu0(self) -> NDArray[np.float64]:
        mu = np.array([m.mu0 for m in self._specs], dtype=float)
        return mu / mu.sum()

    # ---- models --------------------------------------------------------------------------

    @property
    def _accel_max(self) -> float:
        """The largest acceleration noise of the models (what a manoeuvre may do)."""
        return max(m.accel_std_mps2 for m in self._specs)

    def _transition(self, dt: float) -> NDArray[np.float64]:
        """Mode transition matrix Π_ij = P(model j at t + dt | model i at t): model i is kept
        with probability exp(−dt / sojourn_i) (BLK Sec. 11.6.7: Π_ii = 1 − T/τ_i for
        T ≪ τ_i), and left for each other model alike."""
        n = self._n
        if n == 1:
            return np.ones((1, 1))
        pi = np.empty((n, n))
        for i, spec in enumerate(self._specs):
            stay = math.exp(-dt / spec.sojourn_s)
            pi[i, :] = (1.0 - stay) / (n - 1)
            pi[i, i] = stay
        return pi

    def _predict_model(self, j: int, m: _Model, dt: float) -> _Model:
        """One model's EKF prediction over dt, in steps of at most PREDICT_STEP_S (the CT
        model's linearisation holds over a few seconds, not over a 30 s dropout)."""
        n = max(1, math.ceil(dt / PREDICT_STEP_S - 1e-9))
        for _ in range(n):
            m = self._predict_step(j, m, dt / n)
        return m

    def _predict_step(self, j: int, m: _Model, dt: float) -> _Model:
        """One model's EKF prediction over one short step."""
        spec = self._specs[j]
        x = m.x
        vx, vy, w = float(x[2]), float(x[3]), float(x[4])
        f = np.eye(N_X)
        if not spec.turn:  # CV (BLK Eq. 6.2.2-12), ω held at 0
            f[0, 2] = f[1, 3] = dt
            f[4, 4] = 0.0
            xn = f @ x
            q = _white_accel_q(dt, spec.accel_std_mps2)
            q[4, 4] = 1e-10
        else:  # CT (BLK Eq. 11.7.2-4): velocity rotates at ω, position its integral
            fixed = spec.turn_rate_rad_s is not None
            if fixed:
                w = float(spec.turn_rate_rad_s)  # type: ignore[arg-type]
            wt = w * dt
            if abs(w) > 1e-6:
                s, c = math.sin(wt), math.cos(wt)
                a, b = s / w, (1.0 - c) / w
                da = (dt * c * w - s) / (w * w)
                db = (dt * s * w - (1.0 - c)) / (w * w)
            else:
                s, c = wt, 1.0 - 0.5 * wt * wt
                a, b = dt, 0.5 * w * dt * dt
                da, db = -w * dt**3 / 3.0, 0.5 * dt * dt
            xn = np.array([x[0] + a * vx - b * vy, x[1] + b * vx + a * vy,
                           c * vx - s * vy, s * vx + c * vy, w])
            f[0, 2], f[0, 3], f[1, 2], f[1, 3] = a, -b, b, a
            f[2, 2], f[2, 3], f[3, 2], f[3, 3] = c, -s, s, c
            f[0, 4] = da * vx - db * vy
            f[1, 4] = db * vx + da * vy
            f[2, 4] = dt * (-s * vx - c * vy)
            f[3, 4] = dt * (c * vx - s * vy)
            q = _white_accel_q(dt, spec.accel_std_mps2)
            q[4, 4] = spec.turn_accel_std_rad_s2**2 * dt
            if fixed:  # ω is the model's, not a state: no uncertainty flows from it
                f[:, 4] = 0.0
                q[4, 4] = 1e-10
        pn = f @ m.p @ f.T + q
        return _Model(xn, 0.5 * (pn + pn.T))

    def _mixed_prediction(self, dt: float) -> tuple[list[_Model], NDArray[np.float64]]:
        """IMM steps 1-2: mix the models for dt ahead and predict each; the predicted μ."""
        assert self._models is not None
        pi = self._transition(dt)
        c_bar = pi.T @ self._mu
        w_mix = (pi * self._mu[:, None]) / np.maximum(c_bar[None, :], 1e-300)
        xs = np.array([m.x for m in self._models])
        ps = np.array([m.p for m in self._models])
        x0s = w_mix.T @ xs  # row j: model j's mixed initial state
        out = []
        for j in range(self._n):
            d = xs - x0s[j]
            p0 = np.einsum("i,iab->ab", w_mix[:, j], ps + d[:, :, None] * d[:, None, :])
            out.append(self._predict_model(j, _Model(x0s[j], p0), dt))
        return out, c_bar

    @staticmethod
    def _combine(models: list[_Model], mu: NDArray[np.float64]
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Moment-matched mean and covariance of the model mixture (incl. the spread of the
        models' means)."""
        xs = np.array([m.x for m in models])
        x = mu @ xs
        d = xs - x
        p = np.einsum("i,iab->ab", mu, np.array([m.p for m in models])
                      + d[:, :, None] * d[:, None, :])
        return x, p

    # ---- measurement ---------------------------------------------------------------------

    @staticmethod
    def _h(meas: Measurement, x: NDArray[np.float64]
           ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                      NDArray[np.float64]]:
        """Measurement vector z, its prediction h(x), Jacobian H and noise R."""
        if meas.polar:
            assert meas.range_m is not None and meas.bearing_rad is not None
            dx, dy = float(x[0]) - meas.own_x_m, float(x[1]) - meas.own_y_m
            r2 = max(dx * dx + dy * dy, 1e-6)
            r = math.sqrt(r2)
            bearing = math.atan2(dy, dx)
            z = [meas.range_m, bearing + _wrap(meas.bearing_rad - bearing)]
            hx = [r, bearing]
            h = np.zeros((2, N_X))
            h[0, 0], h[0, 1] = dx / r, dy / r
            h[1, 0], h[1, 1] = -dy / r2, dx / r2
            r_diag = [meas.range_std_m**2, meas.bearing_std_rad**2]
            rm = np.diag(r_diag)
        else:
            assert meas.x_m is not None and meas.y_m is not None
            z = [meas.x_m, meas.y_m]
            hx = [float(x[0]), float(x[1])]
            h = np.zeros((2, N_X))
            h[0, 0] = h[1, 1] = 1.0
            rm = np.eye(2) * meas.pos_std_m**2
        if meas.has_velocity:
            assert meas.vel_n_mps is not None and meas.vel_e_mps is not None
            z += [meas.vel_n_mps, meas.vel_e_mps]
            hx += [float(x[2]), float(x[3])]
            hv = np.zeros((2, N_X))
            hv[0, 2] = hv[1, 3] = 1.0
            h = np.vstack([h, hv])
            vc = np.array(meas.vel_cov) if meas.vel_cov is not None else np.eye(2) * 0.04
            big = np.zeros((4, 4))
            big[:2, :2], big[2:, 2:] = rm, vc
            rm = big
        return np.array(z), np.array(hx), h, rm

    def update(self, meas: Measurement) -> bool:
        """Take one measurement; False if it was refused (out of order, absurd, gated)."""
        c = self.counts
        if not meas.finite() or meas.t_s < self._t:
            c.rejected += 1
            return False
        if self._models is None:
            return self._start(meas)
        dt = meas.t_s - self._t
        models, c_bar = self._mixed_prediction(dt)
        xc, pc = self._combine(models, c_bar)
        # The gate: the fix is taken if it is inside the gate of any model's prediction.
        nis = math.inf
        for m in models:
            z, hx, h, rm = self._h(meas, m.x)
            nu = z - hx
            s = h @ m.p @ h.T + rm
            nis = min(nis, float(nu[:2] @ np.linalg.solve(s[:2, :2], nu[:2])))
        if nis > self._gate:
            c.rejected += 1
            c.gated += 1
            self._misses += 1
            if self._misses >= self.params.misses_before_restart:
                self._restart(meas, xc, pc)
                return True
            self._refused = meas
            return False
        self._misses = 0
        self._refused = None
        c.nis_sum += nis
        c.nis_n += 1
        lik = np.empty(self._n)
        new = []
        for j, m in enumerate(models):
            # Likelihood on the prediction; the state by the iterated EKF (BLK Sec. 10.3.2):
            # a polar fix after a long coast is relinearised at the updated position.
            z, hx, h, rm = self._h(meas, m.x)
            nu = z - hx
            s = h @ m.p @ h.T + rm
            s = 0.5 * (s + s.T)
            _sign, logdet = np.linalg.slogdet(2.0 * math.pi * s)
            lik[j] = -0.5 * (float(nu @ np.linalg.solve(s, nu)) + logdet)
            x_i = m.x
            for _ in range(IEKF_ITERATIONS if meas.polar else 1):
                z, hx, h, rm = self._h(meas, x_i)
                s = h @ m.p @ h.T + rm
                s = 0.5 * (s + s.T)
                k = np.linalg.solve(s, h @ m.p).T
                x_i = m.x + k @ (z - hx - h @ (m.x - x_i))
            i_kh = np.eye(N_X) - k @ h
            p = i_kh @ m.p @ i_kh.T + k @ rm @ k.T  # Joseph form
            new.append(_Model(x_i, 0.5 * (p + p.T)))
        if not all(np.all(np.isfinite(m.x)) and np.all(np.isfinite(m.p)) for m in new) or not \
                np.all(np.isfinite(lik)):
            c.rejected += 1  # a numerically absurd update is refused, the track kept
            return False
        lik -= lik.max()
        mu = np.exp(lik) * c_bar
        self._mu = mu / mu.sum()
        self._mu = np.clip(self._mu, 1e-6, None)
        self._mu /= self._mu.sum()
        self._models = new
        self._accept(meas.t_s)
        return True

    def _accept(self, t_s: float) -> None:
        c = self.counts
        if math.isfinite(self._t) and t_s > self._t:
            c.intervals.append(t_s - self._t)
            del c.intervals[:-16]
        self._t = t_s
        c.accepted += 1

    def _start(self, meas: Measurement) -> bool:
        """A first measurement: with a velocity, a track; without, held for a second one."""
        p = self.params
        pos = np.array(meas.position())
        pcov = meas.position_cov()
        if meas.has_velocity:
            assert meas.vel_n_mps is not None and meas.vel_e_mps is not None
            vel = np.array([meas.vel_n_mps, meas.vel_e_mps])
            vcov = np.array(meas.vel_cov) if meas.vel_cov is not None else np.eye(2) * 0.04
        else:
            first = self._pending
            if (first is None or meas.t_s - first.t_s <= 0.0
                    or meas.t_s - first.t_s > p.max_start_gap_s):
                self._pending = meas
                self._accept(meas.t_s)
                return True
            dt = meas.t_s - first.t_s
            vel = (pos - np.array(first.position())) / dt
            # Two-point velocity: the fixes' noise over dt, plus what the target's
            # acceleration may have made of it in dt.
            vcov = (pcov + first.position_cov()) / dt**2 + np.eye(2) * self._accel_max**2 * dt
        self._init(meas.t_s, pos, pcov, vel, vcov)
        self._accept(meas.t_s)
        return True

    def _init(self, t_s: float, pos: NDArray[np.float64], pcov: NDArray[np.float64],
              vel: NDArray[np.float64], vcov: NDArray[np.float64]) -> None:
        p = self.params
        x = np.array([pos[0], pos[1], vel[0], vel[1], 0.0])
        cov = np.zeros((N_X, N_X))
        cov[:2, :2], cov[2:4, 2:4] = pcov, vcov
        cov[4, 4] = p.start_turn_std_rad_s**2
        self._models = [_Model(x.copy(), cov.copy()) for _ in range(self._n)]
        self._mu = self._mu0()
        self._pending = None
        self._misses = 0
        self._t = t_s

    def _restart(self, meas: Measurement, xc: NDArray[np.float64],
                 pc: NDArray[np.float64]) -> None:
        """Start over on a measurement the gate kept refusing, keeping the last velocity."""
        p = self.params
        self.counts.restarts += 1
        prev = self._refused
        if meas.has_velocity:
            assert meas.vel_n_mps is not None and meas.vel_e_mps is not None
            vel = np.array([meas.vel_n_mps, meas.vel_e_mps])
            vcov = np.array(meas.vel_cov) if meas.vel_cov is not None else np.eye(2) * 0.04
        elif prev is not None and 0.0 < meas.t_s - prev.t_s <= p.max_start_gap_s:
            # The refused fixes agree with each other: their two-point velocity.
            dt = meas.t_s - prev.t_s
            vel = (np.array(meas.position()) - np.array(prev.position())) / dt
            vcov = ((meas.position_cov() + prev.position_cov()) / dt**2
                    + np.eye(2) * self._accel_max**2 * dt)
        else:
            vel = xc[2:4].copy()
            vcov = pc[2:4, 2:4] + np.eye(2) * p.restart_vel_std_mps**2
        self._refused = None
        self._init(meas.t_s, np.array(meas.position()), meas.position_cov(), vel, vcov)
        self._accept(meas.t_s)

    # ---- output --------------------------------------------------------------------------

    def estimate(self, t_s: float) -> TrackEstimate | None:
        """The combined state predicted to ``t_s`` (None before a track exists)."""
        if self._models is None:
            return None
        dt = max(0.0, t_s - self._t)
        if dt > 0.0:
            models, mu = self._mixed_prediction(dt)
        else:
            models, mu = self._models, self._mu
        x, p = self._combine(models, mu)
        interval = self.report_interval_s
        coasting = math.isfinite(interval) and dt > self.params.coast_after_periods * interval
        speed = float(sum(float(w) * math.hypot(m.x[2], m.x[3]) for w, m in zip(mu, models,
                                                                                 strict=True)))
        return TrackEstimate(t_s, x, p, tuple(float(m) for m in mu), dt, coasting, speed)

    def forecast(self, t_s: float, n_steps: int, dt_s: float) -> TargetForecast | None:
        """The combined position and its covariance at t_s + j·dt_s, j = 0..n_steps."""
        if self._models is None:
            return None
        x = np.empty(n_steps + 1)
        y = np.empty(n_steps + 1)
        cov = np.empty((n_steps + 1, 2, 2))
        saved = (self._models, self._mu, self._t)
        try:
            dt0 = max(0.0, t_s - self._t)
            if dt0 > 0.0:
                self._models, self._mu = self._mixed_prediction(dt0)
                self._t = t_s
            for j in range(n_steps + 1):
                if j > 0:
                    self._models, self._mu = self._mixed_prediction(dt_s)
                xc, pc = self._combine(self._models, self._mu)
                x[j], y[j], cov[j] = xc[0], xc[1], pc[:2, :2]
        finally:
            self._models, self._mu, self._t = saved
        return TargetForecast(t_s, dt_s, x, y, cov)

    def mean_nis(self) -> float:
        """Mean NIS of the measurements taken (2 for a consistent filter on 2-D fixes)."""
        c = self.counts
        return c.nis_sum / c.nis_n if c.nis_n else math.nan


def _white_accel_q(dt: float, sigma_a: float) -> NDArray[np.float64]:
    """Discrete white-noise-acceleration Q for [x, y, v_n, v_e, ω] (BLK Eq. 6.3.2-4)."""
    q = np.zeros((N_X, N_X))
    q2 = sigma_a**2
    for pos, vel in ((0, 2), (1, 3)):
        q[pos, pos] = q2 * dt**3 / 3.0
        q[pos, vel] = q[vel, pos] = q2 * dt**2 / 2.0
        q[vel, vel] = q2 * dt
    return q


# ---- the single-model Singer filter behind the same interface ----------------------------

@dataclass(frozen=True, slots=True)
class SingerCounts:
    """What `SingerTracker` has done (the fields of `_Counts` that the daemon reports)."""

    accepted: int
    restarts: int
    rejected: int


SINGER_RADAR_FLOOR_M = 5.0
SINGER_RADAR_RANGE_FRACTION = 0.01
"""The Singer filter's radar fix: σ = max(SINGER_RADAR_FLOOR_M, this × range) per axis."""
SINGER_RESTART_VEL_STD_MPS = 1.5
"""A restart of the Singer filter keeps its last velocity, σ grown by this (as the IMM)."""
SINGER_VELOCITY_KNOWN_MPS = 2.0
"""The Singer filter's track is reported once its velocity's σ is below this (it starts at
5 m/s on a fix without a velocity; a second fix brings it to ~1-1.5 m/s)."""


class SingerTracker:
    """`mpc.target_filter.TargetFilter` (Singer manoeuvring-target model) on `Measurement`s.

    A radar's range and bearing become a position with σ = max(5 m, 1% of range) on each
    axis, the filter's own radar rule (it does not take the configured σ_r, σ_θ: with the
    polar error's ellipse, 10 m in range, its 0.05 m/s² gates out a 2°/s turn's fixes and
    restarts); a reported velocity goes in with ``vel_std_mps``. A restart keeps the last
    velocity, its σ grown by `SINGER_RESTART_VEL_STD_MPS`; a first fix without a velocity
    starts the filter at speed 0 with a 5 m/s σ, and no track is reported until the next
    fix has made one (`target_track`). The forecast is the Singer model's, with its
    covariance. It has no coasting flag of its own: `TargetFeed` sets it from the report
    interval."""

    def __init__(self, params: TargetFilterParams | None = None) -> None:
        self.filter = TargetFilter(params)
        self._refused = 0
        self._accepted = 0

    @property
    def started(self) -> bool:
        """True once a first fix has been taken."""
        return self.filter.initialised

    @property
    def last_update_s(self) -> float:
        """Time of the last fix taken (-inf before the first)."""
        return self.filter.last_update_s

    @property
    def counts(self) -> SingerCounts:
        return SingerCounts(accepted=self._accepted, restarts=self.filter.resets,
                            rejected=self.filter.rejected + self._refused)

    def update(self, meas: Measurement) -> bool:
        """Take one measurement; False if it was refused (absurd, out of order, gated)."""
        if not meas.finite():
            self._refused += 1
            return False
        x, y = meas.position()
        std = (max(SINGER_RADAR_FLOOR_M, SINGER_RADAR_RANGE_FRACTION * meas.range_m)
               if meas.range_m is not None else meas.pos_std_m)
        ok = self.filter.update(meas.t_s, x, y, meas.vel_n_mps if meas.has_velocity else None,
                                meas.vel_e_mps if meas.has_velocity else None, pos_std_m=std)
        self._accepted += ok
        return ok

    def target_track(self, t_s: float) -> TargetTrack | None:
        """The filter's track at ``t_s``, with the covariance of [x, y, v_n, v_e]; None
        while it has no velocity (σ above `SINGER_VELOCITY_KNOWN_MPS`: a start or restart
        on a fix without one, before the next fix), never a target at rest it made up."""
        if not self.filter.initialised:
            return None
        x, p = self.filter.state_at(t_s)
        tr = self.filter.track(t_s, x)
        if tr is None or self.filter.velocity_std_mps > SINGER_VELOCITY_KNOWN_MPS:
            return None
        cov = tuple(tuple(float(v) for v in row) for row in p[:4, :4])
        return TargetTrack(tr.t_s, tr.x_m, tr.y_m, tr.course_rad, tr.speed_mps,
                           tr.speed_rate_mps2, tr.turn_rate_rad_s, covariance=cov)

    def forecast(self, t_s: float, n_steps: int, dt_s: float) -> TargetForecast | None:
        """Position and its covariance at t_s + j·dt_s, j = 0..n_steps (the Singer model)."""
        if not self.filter.initialised:
            return None
        x, p = self.filter.state_at(t_s)
        rows, noise = self.filter.forecast_kernel(dt_s, n_steps)
        pos = rows @ x
        cov = rows @ p @ rows.transpose(0, 2, 1) + noise
        return TargetForecast(t_s, dt_s, pos[:, 0].copy(), pos[:, 1].copy(), cov)


def singer_params(source: str, noise: SourceNoise, period_s: float) -> TargetFilterParams:
    """The Singer filter's noise for a source: its position σ, and the σ of the velocity it
    reports (per axis: an AIS transponder's GNSS, MAVLink; a radar's own tracker's SOG/COG,
    `RADAR_VELOCITY_STD_MPS`)."""
    vel = noise.vel_std_mps if source in ("ais", "mavlink") else RADAR_VELOCITY_STD_MPS
    # A target the gate keeps refusing (a hard turn) is restarted on before the Target
    # failsafe's timeout would call it lost: within half of it.
    misses = max(2, min(5, int(0.5 * track_timeout_s(period_s) / period_s)))
    return TargetFilterParams(pos_std_m=noise.position_std_m, vel_std_mps=vel,
                              gate_misses_before_reset=misses,
                              restart_vel_std_mps=SINGER_RESTART_VEL_STD_MPS)


# ---- one target's reports → measurements → the IMM -----------------------------------------

SOURCE_PERIOD_S = {"radar": 2.5, "ais": 10.0, "mavlink": 1.0}
"""Expected report interval by source when none is configured: a navigation radar's 2.5 s
sweep; AIS Class A's longest interval under way (10 s at 0-14 kn on a steady course,
ITU-R M.1371-5 Table 1); a MAVLink position stream at 1 Hz."""


@dataclass(frozen=True, slots=True)
class SourceNoise:
    """1σ of one report of the source, as its measurement model takes it."""

    position_std_m: float = 10.0
    """A reported position (AIS's GNSS, MAVLink's RTK, a radar's TLL)."""
    range_std_m: float = 10.0
    bearing_std_rad: float = math.radians(0.5)
    vel_std_mps: float = 0.2
    """A reported velocity's error on each of north and east: MAVLink's, or the GNSS of an
    AIS transponder (its SOG/COG: `ais_velocity_cov`)."""

    @classmethod
    def for_source(cls, source: str, *, position_std_m: float = 0.0, range_std_m: float = 0.0,
                   bearing_std_rad: float = 0.0, velocity_std_mps: float = 0.0) -> SourceNoise:
        """The source's defaults, each overridden by a value > 0."""
        base = {"radar": cls(position_std_m=10.0, range_std_m=10.0,
                             bearing_std_rad=math.radians(0.5)),
                "ais": cls(position_std_m=10.0, vel_std_mps=0.1),
                "mavlink": cls(position_std_m=0.05, vel_std_mps=0.05)}.get(source, cls())
        return cls(
            position_std_m=position_std_m or base.position_std_m,
            range_std_m=range_std_m or base.range_std_m,
            bearing_std_rad=bearing_std_rad or base.bearing_std_rad,
            vel_std_mps=velocity_std_mps or base.vel_std_mps,
        )


SAME_FIX_FRACTION = 0.4
"""Reports of one target closer together than this share of the source's period (and than
`SAME_FIX_MAX_S`) are one fix: a radar sweep's TTM and TLL, a MAVLink GLOBAL_POSITION_INT and
FOLLOW_TARGET of one instant."""
SAME_FIX_MAX_S = 0.5
RADAR_VELOCITY_FOR_START = True
"""A radar's SOG/COG (its own tracker's output, not a measurement) starts a track; it is
never fused afterwards."""
RADAR_VELOCITY_STD_MPS = 0.5
"""The Singer filter takes a radar's SOG/COG (with this 1σ per axis) while its own
velocity is less certain: at the start and after a restart."""


IMM_SPEED_RATE_WINDOW_S = 30.0
"""The IMM's track reports its speed rate as the least-squares slope of its speed at the
fixes of this last window (its models carry no along-track acceleration: without it a
slowing target is forecast at constant speed, D31)."""
IMM_SPEED_RATE_MIN_FIXES = 3
IMM_SPEED_RATE_MAX_MPS2 = 1.0
"""The slope is clipped to ± this (the Singer filter's `speed_rate_max_mps2`)."""


def _slope(points: Iterable[tuple[float, float]]) -> float | None:
    """Least-squares slope of (t, y) points; None with fewer than two distinct times."""
    pts = list(points)
    n = len(pts)
    if n < 2:
        return None
    t_mean = sum(p[0] for p in pts) / n
    y_mean = sum(p[1] for p in pts) / n
    stt = sum((p[0] - t_mean) ** 2 for p in pts)
    if stt <= 0.0:
        return None
    return sum((p[0] - t_mean) * (p[1] - y_mean) for p in pts) / stt


def _num(v: object) -> float | None:
    return (float(v) if isinstance(v, int | float) and not isinstance(v, bool)
            and math.isfinite(v) else None)


class TargetFeed:
    """One target's reports of one source, one measurement per fix, into an `ImmTracker`.

    ``update(report, own_xy, to_ned)`` takes anything with the fields of
    ``drivers.messages.TargetObservation`` (t, lat_deg, lon_deg, range_m, bearing_rad,
    sog_mps, cog_rad). Radar: the TTM's range and bearing are the measurement (polar model);
    a TLL of the same sweep is the same fix and is dropped; a TLL alone is a position with
    the polar noise converted. AIS: position and SOG/COG. MAVLink: position and N/E velocity.
    """

    def __init__(self, source: str, noise: SourceNoise | None = None,
                 params: TrackerParams | None = None, *, period_s: float | None = None,
                 forecast_steps: int = 30, forecast_dt_s: float = 1.0,
                 tracker: str = "singer", weave: bool = False) -> None:
        if tracker not in TRACKERS:
            raise ValueError(f"tracker: {tracker!r} is not one of {', '.join(TRACKERS)}")
        self.source = source
        self.noise = noise or SourceNoise.for_source(source)
        self.period_s = float(period_s or SOURCE_PERIOD_S.get(source, 1.0))
        self.kind = tracker
        self.imm: ImmTracker | None = ImmTracker(params) if tracker == "imm" else None
        self.singer: SingerTracker | None = (
            SingerTracker(singer_params(source, self.noise, self.period_s))
            if tracker == "singer" else None)
        self.tracker: ImmTracker | SingerTracker = self.imm or self.singer  # type: ignore[assignment]
        self._coast_after_periods = (params or TrackerParams()).coast_after_periods
        self.forecast_steps = forecast_steps
        self.forecast_dt_s = forecast_dt_s
        self._last_fix_t = -math.inf
        self.duplicates = 0
        """Reports dropped as a second sentence of a fix already taken."""
        self.unusable = 0
        """Reports with no usable position (absurd, or no own ship / origin to place them)."""
        self._held_course = 0.0
        self._speeds: deque[tuple[float, float]] = deque()
        """(t, speed) of the IMM's track at its last fixes (`IMM_SPEED_RATE_WINDOW_S`)."""
        self._speed_rate = 0.0
        """The IMM track's speed rate, worked out at each fix (`_imm_speed_rate`)."""
        self.weave: WeaveForecaster | None = WeaveForecaster() if weave else None
        """The weave forecaster on the track's course (`mpc.weave`), or None (off)."""

    def measurement(self, report: object, own_xy: tuple[float, float] | None,
                    to_ned: object = None) -> Measurement | None:
        """The report as a `Measurement` (None if it has no usable position)."""
        t = _num(getattr(report, "t", None))
        lat, lon = _num(getattr(report, "lat_deg", None)), _num(getattr(report, "lon_deg", None))
        rng, brg = _num(getattr(report, "range_m", None)), _num(getattr(report, "bearing_rad",
                                                                        None))
        sog, cog = _num(getattr(report, "sog_mps", None)), _num(getattr(report, "cog_rad", None))
        n = self.noise
        if t is None:
            return None
        vel: dict[str, object] = {}
        use_vel = self.source in ("ais", "mavlink") or (
            self.source == "radar" and RADAR_VELOCITY_FOR_START and self._velocity_unknown())
        if use_vel and sog is not None and cog is not None and 0.0 <= sog <= 100.0:
            if self.source == "mavlink":
                cov = ((n.vel_std_mps**2, 0.0), (0.0, n.vel_std_mps**2))
            elif self.source == "ais":
                cov = ais_velocity_cov(sog, cog, n.vel_std_mps)
            else:  # a radar's own tracker's velocity, loosely
                cov = ((1.0, 0.0), (0.0, 1.0))
            vel = {"vel_n_mps": sog * math.cos(cog), "vel_e_mps": sog * math.sin(cog),
                   "vel_cov": cov}
        if rng is not None and brg is not None and own_xy is not None:
            if not 0.0 <= rng <= 1.0e6 or not all(math.isfinite(v) for v in own_xy):
                return None
            return Measurement(t, range_m=rng, bearing_rad=brg, own_x_m=float(own_xy[0]),
                               own_y_m=float(own_xy[1]), range_std_m=n.range_std_m,
                               bearing_std_rad=n.bearing_std_rad, **vel)  # type: ignore[arg-type]
        if lat is not None and lon is not None and callable(to_ned):
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
                return None
            xy = to_ned(lat, lon)
            if xy is None or not all(math.isfinite(v) for v in xy):
                return None
            std = n.position_std_m
            if self.source == "radar" and own_xy is not None:
                # A TLL alone: the radar's polar error, as a circle of the larger axis.
                r = math.hypot(xy[0] - own_xy[0], xy[1] - own_xy[1])
                std = max(n.range_std_m, r * n.bearing_std_rad)
            return Measurement(t, x_m=float(xy[0]), y_m=float(xy[1]), pos_std_m=std,
                               **vel)  # type: ignore[arg-type]
        return None

    def _velocity_unknown(self) -> bool:
        """True while the track has no velocity better than a radar's own SOG/COG: before
        the first fix, and for the Singer filter while its velocity's σ exceeds
        `RADAR_VELOCITY_STD_MPS` (after a restart, which starts with no velocity); the IMM
        keeps its velocity through a restart."""
        if self.singer is not None:
            return self.singer.filter.velocity_std_mps > RADAR_VELOCITY_STD_MPS
        return not self.tracker.started

    def update(self, report: object, own_xy: tuple[float, float] | None = None,
               to_ned: object = None) -> bool:
        """Take one report; True if it updated the track."""
        t = _num(getattr(report, "t", None))
        has_fix = any(_num(getattr(report, k, None)) is not None
                      for k in ("lat_deg", "range_m"))
        if t is None or not has_fix:
            return False
        if abs(t - self._last_fix_t) < min(SAME_FIX_FRACTION * self.period_s, SAME_FIX_MAX_S):
            self.duplicates += 1
            return False
        meas = self.measurement(report, own_xy, to_ned)
        if meas is None:
            self.unusable += 1
            return False
        self._last_fix_t = t
        taken = self.tracker.update(meas)
        if taken and self.weave is not None:
            self.weave.follow(t, self._course_at(t), self.tracker.counts.restarts)
        if taken and self.imm is not None:
            est = self.imm.estimate(t)
            if est is not None:
                self._speeds.append((t, est.speed_mps))
            while self._speeds and self._speeds[0][0] < t - IMM_SPEED_RATE_WINDOW_S:
                self._speeds.popleft()
            self._speed_rate = self._imm_speed_rate()
        return taken

    def _course_at(self, t: float) -> float | None:
        """The track's course at t, None without a track or below `STOPPED_SPEED_MPS`."""
        if self.singer is not None:
            tr = self.singer.target_track(t)
            if tr is None or tr.speed_mps < STOPPED_SPEED_MPS:
                return None
            return tr.course_rad
        assert self.imm is not None
        est = self.imm.estimate(t)
        if est is None or est.speed_mps < STOPPED_SPEED_MPS:
            return None
        return math.atan2(float(est.x[3]), float(est.x[2]))

    def _imm_speed_rate(self) -> float:
        """The IMM track's speed rate: the slope of its speed over the last fixes, or 0."""
        if len(self._speeds) < IMM_SPEED_RATE_MIN_FIXES:
            return 0.0
        rate = _slope(self._speeds)
        if rate is None or not math.isfinite(rate):
            return 0.0
        return max(-IMM_SPEED_RATE_MAX_MPS2, min(IMM_SPEED_RATE_MAX_MPS2, rate))

    def track(self, t_s: float, *, with_forecast: bool = True) -> TargetTrack | None:
        """The target at ``t_s`` as the controller takes it (None before a track exists)."""
        if self.singer is not None:
            tr = self.singer.target_track(t_s)
            if tr is None:
                return None
            age = t_s - self.singer.last_update_s
            fc = (self.singer.forecast(t_s, self.forecast_steps, self.forecast_dt_s)
                  if with_forecast else None)
            if fc is not None and self.weave is not None and tr.speed_mps >= STOPPED_SPEED_MPS:
                fc = self.weave.apply(fc, tr.course_rad)
            return replace(tr, forecast=fc,
                           coasting=age > self._coast_after_periods * self.period_s)
        assert self.imm is not None
        est = self.imm.estimate(t_s)
        if est is None:
            return None
        px, py, vn, ve, w = (float(v) for v in est.x)
        p = self.imm.params
        speed = est.speed_mps
        cov = tuple(tuple(float(v) for v in row) for row in est.cov[:4, :4])
        fc = (self.imm.forecast(t_s, self.forecast_steps, self.forecast_dt_s)
              if with_forecast else None)
        turn = max(-p.turn_rate_max_rad_s, min(p.turn_rate_max_rad_s, w))
        if fc is not None and self.weave is not None and speed >= STOPPED_SPEED_MPS:
            fc = self.weave.apply(fc, math.atan2(ve, vn))
        if speed < STOPPED_SPEED_MPS:
            # A stopped target has no course: hold the last one so the zone stays put.
            return TargetTrack(t_s, px, py, self._held_course, speed, 0.0, 0.0,
                               covariance=cov, forecast=fc, coasting=est.coasting)
        self._held_course = math.atan2(ve, vn)
        return TargetTrack(t_s, px, py, self._held_course, speed, self._speed_rate, turn,
                           covariance=cov, forecast=fc, coasting=est.coasting)


TRACK_TIMEOUT_PERIODS = 3.0
"""A track is lost (the Target failsafe) after at least this many report intervals with no
fix: two lost reports in a row (a radar's missed sweeps) are not a failsafe."""
TRACK_TIMEOUT_MIN_S = 10.0
"""... and not before this (FS_TGT_TMO's default)."""


def track_timeout_s(period_s: float, timeout_s: float = TRACK_TIMEOUT_MIN_S) -> float:
    """How old a track may get before it is lost: ``timeout_s``, but ≥ 3 report periods."""
    return max(timeout_s, TRACK_TIMEOUT_PERIODS * period_s)


STOPPED_SPEED_MPS = 0.15
"""Below this speed the course is held and the turn rate is zero (a stopped target)."""
