"""Fixed-step RK4 for the MMG model, kept apart from the model itself.

``rk4_step`` advances one state (shape (6,)) or a batch (shape (B, 6)) with the controls held
over the step. ``simulate`` runs a closed loop (command function → actuator limits → plant)
into preallocated arrays. ``check_step`` refuses a step that makes RK4 unstable for a vessel:
the eigenvalues λ of the surge-sway-yaw dynamics linearised at service speed must satisfy
|R(λ dt)| ≤ 1 with R(z) = 1 + z + z²/2 + z³/6 + z⁴/24 (RK4's stability function).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpc.actuators import step_actuators
from mpc.environment import CALM, Environment
from mpc.mmg import derivatives, derivs_tuple
from mpc.vessel import Vessel

__all__ = [
    "IntegrationStepError",
    "Trajectory",
    "check_step",
    "max_stable_step",
    "rk4_step",
    "simulate",
]

_DIVERGED = 1e6  # |u|, |v| (m/s) or |r| (rad/s) beyond this is a diverged integration
CommandFn = Callable[[float, np.ndarray], tuple[float, float]]


class IntegrationStepError(ValueError):
    """A time step that RK4 cannot integrate stably for the vessel (one-line message)."""


def _rk4_scalar(state: tuple[float, ...], n: float, delta: float, dt: float, vessel: Vessel,
                env: Environment) -> tuple[float, ...]:
    """One RK4 step on Python floats (the fast path for single-ship simulation)."""
    u, v, r, _x, _y, psi = state
    h = 0.5 * dt
    k1 = derivs_tuple(u, v, r, psi, n, delta, vessel, env)
    k2 = derivs_tuple(u + h * k1[0], v + h * k1[1], r + h * k1[2], psi + h * k1[5],
                      n, delta, vessel, env)
    k3 = derivs_tuple(u + h * k2[0], v + h * k2[1], r + h * k2[2], psi + h * k2[5],
                      n, delta, vessel, env)
    k4 = derivs_tuple(u + dt * k3[0], v + dt * k3[1], r + dt * k3[2], psi + dt * k3[5],
                      n, delta, vessel, env)
    s = dt / 6.0
    return tuple(
        q + s * (a + 2.0 * b + 2.0 * c + d)
        for q, a, b, c, d in zip(state, k1, k2, k3, k4, strict=True)
    )


def rk4_step(state: np.ndarray, n_rps: Any, delta_rad: Any, dt_s: float, vessel: Vessel,
             env: Environment = CALM) -> np.ndarray:
    """Advance one state (6,) or a batch (B, 6) by dt_s with the controls held constant."""
    arr = np.asarray(state, dtype=float)
    if arr.ndim == 1:
        out = _rk4_scalar(tuple(arr.tolist()), float(n_rps), float(delta_rad), float(dt_s),
                          vessel, env)
        return np.array(out)
    k1 = derivatives(arr, n_rps, delta_rad, vessel, env)
    k2 = derivatives(arr + 0.5 * dt_s * k1, n_rps, delta_rad, vessel, env)
    k3 = derivatives(arr + 0.5 * dt_s * k2, n_rps, delta_rad, vessel, env)
    k4 = derivatives(arr + dt_s * k3, n_rps, delta_rad, vessel, env)
    return arr + (dt_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


@dataclass(frozen=True)
class Trajectory:
    """A simulated run: time (N+1,), states (N+1, 6), actual n and δ (N+1,) at each sample."""

    t_s: np.ndarray
    states: np.ndarray
    n_rps: np.ndarray
    delta_rad: np.ndarray


def simulate(state0: np.ndarray, dt_s: float, duration_s: float, vessel: Vessel,
             env: Environment = CALM, *, command: CommandFn | tuple[float, float],
             n0_rps: float | None = None, delta0_rad: float = 0.0,
             actuators: bool = True, stop: Callable[[float, np.ndarray], bool] | None = None,
             check: bool = True) -> Trajectory:
    """Closed-loop run: command(t, state) → actuator limits (optional) → RK4 plant.

    ``command`` is a function of (t, state) giving (n_cmd, delta_cmd), or a constant pair.
    ``stop(t, state)`` ends the run early (the arrays are then trimmed). Arrays are
    preallocated; nothing is appended in the loop.
    """
    if check:
        check_step(vessel, dt_s)
    if not duration_s > 0.0:
        raise ValueError(f"duration_s must be > 0, got {duration_s!r}")
    n_steps = math.ceil(duration_s / dt_s - 1e-9)
    t_s = np.arange(n_steps + 1) * dt_s
    states = np.empty((n_steps + 1, 6))
    n_hist = np.empty(n_steps + 1)
    d_hist = np.empty(n_steps + 1)
    x = tuple(float(q) for q in np.asarray(state0, dtype=float))
    cmd_fn: CommandFn
    if callable(command):
        cmd_fn = command
    else:
        const = (float(command[0]), float(command[1]))

        def cmd_fn(_t: float, _s: np.ndarray) -> tuple[float, float]:
            return const

    n_act = float(n0_rps) if n0_rps is not None else cmd_fn(0.0, np.array(x))[0]
    d_act = float(delta0_rad)
    last = n_steps
    for k in range(n_steps + 1):
        row = states[k]
        row[:] = x
        n_hist[k] = n_act
        d_hist[k] = d_act
        if k == n_steps:
            break
        t = k * dt_s
        if stop is not None and stop(t, row):
            last = k
            break
        n_cmd, d_cmd = cmd_fn(t, row)
        if actuators:
            n_act, d_act = step_actuators(n_cmd, d_cmd, n_act, d_act, dt_s, vessel)
        else:
            n_act, d_act = float(n_cmd), float(d_cmd)
        try:
            x = _rk4_scalar(x, n_act, d_act, dt_s, vessel, env)
        except (ValueError, OverflowError):  # math domain error on a diverged state
            x = (math.nan,) * 6
        if not (abs(x[0]) < _DIVERGED and abs(x[1]) < _DIVERGED and abs(x[2]) < _DIVERGED):
            raise IntegrationStepError(
                f"state diverged at t = {t + dt_s:g} s (vessel {vessel.name!r}, dt_s = "
                f"{dt_s:g} s)")
    sl = slice(0, last + 1)
    return Trajectory(t_s[sl], states[sl], n_hist[sl], d_hist[sl])


# ------------------------------------------------------------------------------------------
def _rk4_gain(z: complex) -> float:
    """|R(z)| for RK4, R(z) = 1 + z + z²/2 + z³/6 + z⁴/24."""
    return abs(1.0 + z * (1.0 + z * (0.5 + z * (1.0 / 6.0 + z / 24.0))))


def _bisect(f: Callable[[float], float], lo: float, hi: float, xtol: float) -> float:
    """A root of f in [lo, hi] (f(lo) < 0 < f(hi)) to within xtol, by bisection.

    For the one root a stable-step check needs, on every start: scipy.optimize's brentq
    would cost its import (~0.2 s, most of it scipy.special and scipy.fft) each time.
    """
    while hi - lo > xtol:
        mid = 0.5 * (lo + hi)
        if f(mid) > 0.0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def _service_n(vessel: Vessel) -> float:
    """Propeller rev/s holding the service speed in calm water (surge equilibrium)."""
    u0 = vessel.service_speed_mps
    state = np.array([u0, 0.0, 0.0, 0.0, 0.0, 0.0])

    def surge(n: float) -> float:
        return float(derivatives(state, n, 0.0, vessel)[0])

    hi = max(vessel.n_max_rps, 1e-3)
    for _ in range(8):
        if surge(hi) > 0.0:
            break
        hi *= 2.0
    else:  # the service speed cannot be held at any n: linearise at n_max instead
        return vessel.n_max_rps
    if surge(0.0) >= 0.0:
        return 0.0
    return _bisect(surge, 0.0, hi, xtol=1e-9)


def _jacobian_eigs(vessel: Vessel, delta_rad: float) -> np.ndarray:
    """Eigenvalues of ∂(u̇, v̇, ṙ)/∂(u, v, r) at service speed and the given rudder."""
    n0 = _service_n(vessel)
    u0 = vessel.service_speed_mps
    base = np.array([u0, 0.0, 0.0, 0.0, 0.0, 0.0])
    jac = np.empty((3, 3))
    scales = (max(u0, 1e-3) * 1e-4, max(u0, 1e-3) * 1e-4, max(u0, 1e-3) / vessel.lpp_m * 1e-4)
    for j, h in enumerate(scales):
        plus = base.copy()
        minus = base.copy()
        plus[j] += h
        minus[j] -= h
        jac[:, j] = (derivatives(plus, n0, delta_rad, vessel)[:3]
                     - derivatives(minus, n0, delta_rad, vessel)[:3]) / (2.0 * h)
    return np.linalg.eigvals(jac)


def max_stable_step(vessel: Vessel) -> float:
    """Largest dt (s) for which RK4 is stable on the linearised dynamics of the vessel."""
    eigs = np.concatenate([_jacobian_eigs(vessel, 0.0),
                           _jacobian_eigs(vessel, vessel.rudder_max_rad)])
    eigs = eigs[np.abs(eigs) > 1e-12]

    def stable(dt: float) -> bool:
        return all(_rk4_gain(complex(lam) * dt) <= 1.0 + 1e-12 for lam in eigs
                   if lam.real < 0.0) and all(
            _rk4_gain(complex(lam) * dt) <= math.exp(lam.real * dt) * (1.0 + 1e-9) + 1e-12
            for lam in eigs if lam.real >= 0.0)

    lo, hi = 0.0, 1.0
    while stable(hi):
        lo, hi = hi, hi * 2.0
        if hi > 1e6:
            return math.inf
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if stable(mid):
            lo = mid
        else:
            hi = mid
    return lo


_STEP_CACHE: dict[int, tuple[Vessel, float]] = {}


def check_step(vessel: Vessel, dt_s: float) -> None:
    """Raise IntegrationStepError if dt_s is not a positive step RK4 integrates stably."""
    if not (isinstance(dt_s, int | float) and math.isfinite(dt_s) and dt_s > 0.0):
        raise IntegrationStepError(f"dt_s must be a finite number > 0, got {dt_s!r}")
    cached = _STEP_CACHE.get(id(vessel))
    if cached is None or cached[0] is not vessel:
        cached = (vessel, max_stable_step(vessel))
        _STEP_CACHE[id(vessel)] = cached
    dt_max = cached[1]
    if dt_s > dt_max:
        raise IntegrationStepError(
            f"dt_s = {dt_s:g} s makes RK4 unstable for vessel {vessel.name!r} "
            f"(linearised surge-sway-yaw eigenvalues at service speed need dt_s <= {dt_max:.3g} s)"
        )
