"""Standard manoeuvres of a vessel file: turning circle and zig-zag (ITTC 7.5-04-02-01).

The ship approaches straight at a steady speed with the propeller at the rev/s that holds
that speed in calm water (found by solving the surge equilibrium). At t = 0 the rudder is
ordered and moves at the vessel's rudder rate; the propeller rev/s stays constant.

Turning circle (midship track, original course along +x): advance = distance along the
original course when the heading has changed by 90°, transfer = distance across it at 90°,
tactical diameter = distance across at 180°, steady diameter = 2 U / |r| averaged over the
second full turn (360°-720°). Zig-zag δ/ψ: the rudder is reversed each time the heading
change reaches ±ψ; overshoot 1 and 2 are the heading excursions beyond ψ after the first and
second reversal; period is the time between the first and third reversal.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mpc.environment import CALM, Environment
from mpc.integrate import Trajectory, max_stable_step, simulate
from mpc.mmg import derivatives
from mpc.vessel import Vessel

__all__ = [
    "ManoeuvreError",
    "TurningResult",
    "ZigzagResult",
    "approach_n_rps",
    "default_dt_s",
    "plot_turning",
    "plot_zigzag",
    "turning_circle",
    "zigzag",
]


class ManoeuvreError(ValueError):
    """A manoeuvre that cannot be run or evaluated (one-line message)."""


def approach_n_rps(vessel: Vessel, speed_mps: float, env: Environment = CALM) -> float:
    """Propeller rev/s that holds speed_mps straight ahead (u̇ = 0, δ = 0)."""
    if not (math.isfinite(speed_mps) and speed_mps > 0.0):
        raise ManoeuvreError(f"approach speed must be > 0 m/s, got {speed_mps!r}")
    state = np.array([speed_mps, 0.0, 0.0, 0.0, 0.0, 0.0])

    def surge(n: float) -> float:
        return float(derivatives(state, n, 0.0, vessel, env)[0])

    if surge(vessel.n_max_rps) < 0.0:
        raise ManoeuvreError(
            f"approach speed {speed_mps:g} m/s not reachable by vessel {vessel.name!r} "
            f"within n_max_rps = {vessel.n_max_rps:g}")
    lo = max(vessel.n_min_rps, 0.0)
    if surge(lo) >= 0.0:
        return lo
    # Imported here: scipy.optimize costs ~0.3 s, and every `sitl` command imports this
    # module (for ManoeuvreError) while only the manoeuvres need the root finder.
    from scipy.optimize import brentq

    return float(brentq(surge, lo, vessel.n_max_rps, xtol=1e-10))


def _propeller(vessel: Vessel, speed_mps: float, env: Environment, n_rps: float | None) -> float:
    """The held propeller rev/s: the given one (checked), else the approach trim."""
    if n_rps is None:
        return approach_n_rps(vessel, speed_mps, env)
    if not (math.isfinite(n_rps) and 0.0 < n_rps <= vessel.n_max_rps):
        raise ManoeuvreError(
            f"propeller rev/s must be in (0, {vessel.n_max_rps:g}] for vessel "
            f"{vessel.name!r}, got {n_rps!r}")
    return float(n_rps)


def default_dt_s(vessel: Vessel, speed_mps: float) -> float:
    """Integration step: L/U / 100, and at most half the RK4 stability limit."""
    return min(vessel.lpp_m / speed_mps / 100.0, 0.5 * max_stable_step(vessel))


def _crossing(t: np.ndarray, f: np.ndarray, level: float) -> float | None:
    """Linear-interpolated index position where f first reaches level (f increasing)."""
    idx = np.nonzero(f >= level)[0]
    if idx.size == 0:
        return None
    k = int(idx[0])
    if k == 0:
        return 0.0
    f0, f1 = f[k - 1], f[k]
    return (k - 1) + (level - f0) / (f1 - f0)


def _at(arr: np.ndarray, pos: float) -> float:
    """Linear interpolation of arr at fractional index pos."""
    k = math.floor(pos)
    if k >= arr.size - 1:
        return float(arr[-1])
    frac = pos - k
    return float(arr[k] * (1.0 - frac) + arr[k + 1] * frac)


@dataclass(frozen=True)
class TurningResult:
    """Turning-circle indices (magnitudes, m, m/s, s) and the run they come from."""

    vessel: str
    lpp_m: float
    rudder_deg: float
    approach_speed_mps: float
    approach_n_rps: float
    advance_m: float
    transfer_m: float
    tactical_diameter_m: float
    steady_diameter_m: float
    steady_speed_mps: float
    time_to_90_s: float
    trajectory: Trajectory = field(repr=False, compare=False)

    def to_dict(self) -> dict[str, Any]:
        """The indices as a JSON-ready dict (no trajectory)."""
        d = asdict(self)
        d.pop("trajectory")
        return d


def turning_circle(vessel: Vessel, rudder_deg: float = 35.0, speed_mps: float | None = None,
                   env: Environment = CALM, dt_s: float | None = None,
                   n_rps: float | None = None) -> TurningResult:
    """Simulate a turning circle (negative rudder_deg turns to port) and measure it.

    The propeller is held at ``n_rps``, by default the rev/s that holds the approach speed
    in this model; a test's own measured rev/s can be given instead (free-running tests
    hold the propeller at the model's measured self-propulsion point).
    """
    if not (math.isfinite(rudder_deg) and rudder_deg != 0.0):
        raise ManoeuvreError(f"rudder angle must be non-zero degrees, got {rudder_deg!r}")
    if abs(math.radians(rudder_deg)) > vessel.rudder_max_rad + 1e-12:
        raise ManoeuvreError(
            f"rudder {rudder_deg:g} deg exceeds the vessel's limit "
            f"{math.degrees(vessel.rudder_max_rad):g} deg")
    speed = vessel.service_speed_mps if speed_mps is None else float(speed_mps)
    n0 = _propeller(vessel, speed, env, n_rps)
    dt = default_dt_s(vessel, speed) if dt_s is None else dt_s
    side = 1.0 if rudder_deg > 0 else -1.0
    delta_cmd = math.radians(rudder_deg)
    state0 = np.array([speed, 0.0, 0.0, 0.0, 0.0, 0.0])
    t_max = 300.0 * vessel.lpp_m / speed

    def stop(_t: float, s: np.ndarray) -> bool:
        return side * s[5] >= math.radians(725.0)

    traj = simulate(state0, dt, t_max, vessel, env, command=(n0, delta_cmd), n0_rps=n0,
                    stop=stop)
    st = traj.states
    turn = side * st[:, 5]
    along = st[:, 3]
    across = side * st[:, 4]
    p90 = _crossing(traj.t_s, turn, math.pi / 2)
    p180 = _crossing(traj.t_s, turn, math.pi)
    if p90 is None or p180 is None:
        raise ManoeuvreError(
            f"vessel {vessel.name!r} did not turn 180 deg within {t_max:.0f} s "
            f"at rudder {rudder_deg:g} deg")
    speed_over_ground = np.hypot(st[:, 0], st[:, 1])
    steady = (turn >= 2.0 * math.pi) & (turn <= 4.0 * math.pi)
    if np.count_nonzero(steady) < 10:
        steady = turn >= turn[-1] - math.pi / 2  # fall back on the last quarter turn
    u_ss = float(np.mean(speed_over_ground[steady]))
    r_ss = float(np.mean(np.abs(st[steady, 2])))
    return TurningResult(
        vessel=vessel.name,
        lpp_m=vessel.lpp_m,
        rudder_deg=float(rudder_deg),
        approach_speed_mps=speed,
        approach_n_rps=n0,
        advance_m=_at(along, p90),
        transfer_m=_at(across, p90),
        tactical_diameter_m=_at(across, p180),
        steady_diameter_m=2.0 * u_ss / r_ss,
        steady_speed_mps=u_ss,
        time_to_90_s=_at(traj.t_s, p90),
        trajectory=traj,
    )


@dataclass(frozen=True)
class ZigzagResult:
    """Zig-zag overshoots (deg) and period (s) and the run they come from."""

    vessel: str
    lpp_m: float
    rudder_deg: float
    heading_deg: float
    first: str
    approach_speed_mps: float
    approach_n_rps: float
    overshoot1_deg: float
    overshoot2_deg: float
    period_s: float
    reversal_times_s: tuple[float, ...]
    trajectory: Trajectory = field(repr=False, compare=False)

    def to_dict(self) -> dict[str, Any]:
        """The indices as a JSON-ready dict (no trajectory)."""
        d = asdict(self)
        d.pop("trajectory")
        d["reversal_times_s"] = list(self.reversal_times_s)
        return d


def zigzag(vessel: Vessel, angle_deg: float, heading_deg: float | None = None,
           speed_mps: float | None = None, first: str = "starboard",
           env: Environment = CALM, dt_s: float | None = None,
           n_rps: float | None = None) -> ZigzagResult:
    """Simulate a δ/ψ zig-zag (ψ = δ unless heading_deg is given), first rudder to ``first``.

    ``n_rps`` holds the propeller as in :func:`turning_circle`.
    """
    if not (math.isfinite(angle_deg) and angle_deg > 0.0):
        raise ManoeuvreError(f"zig-zag angle must be > 0 degrees, got {angle_deg!r}")
    if math.radians(angle_deg) > vessel.rudder_max_rad + 1e-12:
        raise ManoeuvreError(
            f"rudder {angle_deg:g} deg exceeds the vessel's limit "
            f"{math.degrees(vessel.rudder_max_rad):g} deg")
    if first not in ("starboard", "port"):
        raise ManoeuvreError(f"first must be 'starboard' or 'port', got {first!r}")
    psi_check_deg = angle_deg if heading_deg is None else float(heading_deg)
    if not psi_check_deg > 0.0:
        raise ManoeuvreError(f"zig-zag heading must be > 0 degrees, got {heading_deg!r}")
    speed = vessel.service_speed_mps if speed_mps is None else float(speed_mps)
    n0 = _propeller(vessel, speed, env, n_rps)
    dt = default_dt_s(vessel, speed) if dt_s is None else dt_s
    side = 1.0 if first == "starboard" else -1.0
    delta = math.radians(angle_deg)
    psi_check = math.radians(psi_check_deg)
    order = [side]  # sign of the current rudder order, in the frame of `side`
    reversals: list[float] = []

    def command(t: float, s: np.ndarray) -> tuple[float, float]:
        turn = side * s[5]
        if order[0] > 0 and turn >= psi_check:
            order[0] = -1.0
            reversals.append(t)
        elif order[0] < 0 and turn <= -psi_check:
            order[0] = 1.0
            reversals.append(t)
        return n0, side * order[0] * delta

    def stop(t: float, _s: np.ndarray) -> bool:
        return len(reversals) >= 4

    state0 = np.array([speed, 0.0, 0.0, 0.0, 0.0, 0.0])
    t_max = 400.0 * vessel.lpp_m / speed
    # Seed the sign state: the first order is to `side` (order[0] = +1 in that frame).
    order[0] = 1.0
    traj = simulate(state0, dt, t_max, vessel, env, command=command, n0_rps=n0, stop=stop)
    if len(reversals) < 3:
        raise ManoeuvreError(
            f"vessel {vessel.name!r} made only {len(reversals)} rudder reversals within "
            f"{t_max:.0f} s of a {angle_deg:g}/{psi_check_deg:g} zig-zag")
    t = traj.t_s
    turn = side * traj.states[:, 5]
    seg1 = (t >= reversals[0]) & (t <= reversals[1])
    seg2 = (t >= reversals[1]) & (t <= reversals[2])
    os1 = math.degrees(float(np.max(turn[seg1]))) - psi_check_deg
    os2 = math.degrees(float(-np.min(turn[seg2]))) - psi_check_deg
    return ZigzagResult(
        vessel=vessel.name,
        lpp_m=vessel.lpp_m,
        rudder_deg=float(angle_deg),
        heading_deg=psi_check_deg,
        first=first,
        approach_speed_mps=speed,
        approach_n_rps=n0,
        overshoot1_deg=os1,
        overshoot2_deg=os2,
        period_s=reversals[2] - reversals[0],
        reversal_times_s=tuple(reversals),
        trajectory=traj,
    )


# ------------------------------------------------------------------------------------------
def _figure(n_rows: int) -> tuple[Any, Any]:
    """A headless matplotlib figure (Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(n_rows, 1, figsize=(8, 3.0 * n_rows), squeeze=False)
    return fig, axes[:, 0]


def _save(fig: Any, path: Path) -> Path:
    """Write the figure as a PNG and release it; return the path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_turning(result: TurningResult, path: Path) -> Path:
    """Write a PNG of the turning track and its time series; return the path."""
    tr = result.trajectory
    fig, ax = _figure(3)
    L = result.lpp_m
    ax[0].plot(tr.states[:, 4] / L, tr.states[:, 3] / L)
    ax[0].set_xlabel("y / L (east)")
    ax[0].set_ylabel("x / L (north)")
    ax[0].set_aspect("equal")
    ax[0].set_title(f"{result.vessel}: {result.rudder_deg:g} deg turning circle — "
                    f"advance {result.advance_m / L:.2f} L, tactical "
                    f"{result.tactical_diameter_m / L:.2f} L")
    ax[1].plot(tr.t_s, np.hypot(tr.states[:, 0], tr.states[:, 1]), label="U m/s")
    ax[1].plot(tr.t_s, np.degrees(tr.states[:, 2]), label="r deg/s")
    ax[1].legend()
    ax[2].plot(tr.t_s, np.degrees(tr.states[:, 5]), label="heading deg")
    ax[2].plot(tr.t_s, np.degrees(tr.delta_rad), label="rudder deg")
    ax[2].set_xlabel("t s")
    ax[2].legend()
    return _save(fig, path)


def plot_zigzag(result: ZigzagResult, path: Path) -> Path:
    """Write a PNG of the zig-zag track and heading/rudder time series; return the path."""
    tr = result.trajectory
    fig, ax = _figure(2)
    L = result.lpp_m
    ax[0].plot(tr.states[:, 3] / L, tr.states[:, 4] / L)
    ax[0].set_xlabel("x / L (north)")
    ax[0].set_ylabel("y / L (east)")
    ax[0].set_title(f"{result.vessel}: {result.rudder_deg:g}/{result.heading_deg:g} zig-zag — "
                    f"overshoots {result.overshoot1_deg:.1f}, {result.overshoot2_deg:.1f} deg")
    ax[1].plot(tr.t_s, np.degrees(tr.states[:, 5]), label="heading deg")
    ax[1].plot(tr.t_s, np.degrees(tr.delta_rad), label="rudder deg")
    ax[1].set_xlabel("t s")
    ax[1].legend()
    return _save(fig, path)
