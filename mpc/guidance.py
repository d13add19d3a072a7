"""Distance-keeping guidance: the tracking zone, the optimal distance, desired heading and speed.

Geometry after the BOMPC paper, "Target tracking strategy" (Eq. 1-3), with the corrections
in docs/decisions.md: T is the target, the zone is the 180° annulus astern of T between
d2 and d1, B is the point astern of T at d_b along the target's course, and β_T is the
angle at T between the target's stern axis and the direction from T to own ship.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

TWO_PI = 2.0 * math.pi


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to (-π, π]."""
    a = math.fmod(angle_rad + math.pi, TWO_PI)
    if a <= 0.0:
        a += TWO_PI
    return a - math.pi


def wrap_pi_array(angle_rad: ArrayLike) -> NDArray[np.float64]:
    """Wrap an array of angles to (-π, π]."""
    a = np.asarray(angle_rad, dtype=float)
    return -(np.mod(-a + math.pi, TWO_PI) - math.pi)


@dataclass(frozen=True, slots=True)
class Zone:
    """The tracking zone: a 180° annulus astern of the target, radii d2 < d1 (m)."""

    d1_m: float
    d2_m: float
    d_t_m_per_rad: float = 0.0

    def __post_init__(self) -> None:
        if not (0.0 < self.d2_m < self.d1_m):
            raise ValueError(f"tracking zone needs 0 < d2 < d1, got d2={self.d2_m} d1={self.d1_m}")

    @property
    def d_mid_m(self) -> float:
        """The zone's centre distance (d1 + d2) / 2."""
        return 0.5 * (self.d1_m + self.d2_m)


def stern_angle(
    own_x_m: ArrayLike, own_y_m: ArrayLike, tgt_x_m: ArrayLike, tgt_y_m: ArrayLike,
    tgt_course_rad: ArrayLike,
) -> NDArray[np.float64]:
    """Signed angle at T from the target's stern axis to own ship (rad, (-π, π]).

    Positive when own ship lies to the target's port side of its stern axis (clockwise from
    the stern axis in NED). |β_T| is the paper's β_T (Eq. 1, without the sign it loses).
    """
    bearing_t_to_own = np.arctan2(
        np.asarray(own_y_m) - np.asarray(tgt_y_m), np.asarray(own_x_m) - np.asarray(tgt_x_m)
    )
    stern_axis = np.asarray(tgt_course_rad) + math.pi
    return wrap_pi_array(bearing_t_to_own - stern_axis)


def optimal_distance(zone: Zone, beta_t_rad: ArrayLike) -> NDArray[np.float64]:
    """Eq. 3, corrected: d_b = (d1 + d2)/2 + d_T·|β_T|, clamped to [d2, d1]."""
    d_b = zone.d_mid_m + zone.d_t_m_per_rad * np.abs(np.asarray(beta_t_rad, dtype=float))
    return np.clip(d_b, zone.d2_m, zone.d1_m)


def in_zone(
    zone: Zone, own_x_m: ArrayLike, own_y_m: ArrayLike, tgt_x_m: ArrayLike, tgt_y_m: ArrayLike,
    tgt_course_rad: ArrayLike,
) -> NDArray[np.bool_]:
    """True where own ship is inside the 180° annulus astern of the target."""
    dx = np.asarray(own_x_m) - np.asarray(tgt_x_m)
    dy = np.asarray(own_y_m) - np.asarray(tgt_y_m)
    rng = np.hypot(dx, dy)
    course = np.asarray(tgt_course_rad)
    # Astern half-plane: the vector T→own has no component along the target's course.
    along = dx * np.cos(course) + dy * np.sin(course)
    return (rng >= zone.d2_m) & (rng <= zone.d1_m) & (along <= 0.0)


@dataclass(frozen=True, slots=True)
class GuidanceParams:
    """Tunables of the desired-heading and desired-speed laws (docs/decisions.md)."""

    astern_gain: float = 0.0
    """Heading bias towards the target's stern axis per rad of β_T; 0 is the paper's pure LOS."""
    astern_bias_max_rad: float = math.radians(30.0)
    range_time_constant_s: float = 30.0
    """Time constant of the commanded range-error decay (range rate = -error / τ)."""
    closing_speed_max_mps: float = 3.0
    """Largest speed over the target's the range law may ask for (either sign)."""
    speed_min_mps: float = 0.0
    speed_max_mps: float = 15.0
    turn_speed_mps: float = 3.0
    """Least desired speed while the target bears abaft own beam, i.e. while own ship has
    to turn round to it: steerage way, since a stopped hull cannot turn. Full scale (a
    third of the 5415's service speed); scale it with the hull (docs/decisions.md D23)."""


def los_heading(
    own_x_m: ArrayLike, own_y_m: ArrayLike, tgt_x_m: ArrayLike, tgt_y_m: ArrayLike
) -> NDArray[np.float64]:
    """Eq. 2, corrected: Ψ2 is the line-of-sight bearing from own ship to target (NED)."""
    return np.arctan2(
        np.asarray(tgt_y_m) - np.asarray(own_y_m), np.asarray(tgt_x_m) - np.asarray(own_x_m)
    )


def desired_heading(
    params: GuidanceParams, own_x_m: ArrayLike, own_y_m: ArrayLike, tgt_x_m: ArrayLike,
    tgt_y_m: ArrayLike, tgt_course_rad: ArrayLike,
) -> NDArray[np.float64]:
    """Desired heading Ψ_h: LOS to the target, biased towards its stern axis.

    The bias steers own ship round onto the stern axis when the target has turned
    (β_T large), so that the range law does not hold it abeam at the zone's edge.
    """
    psi_los = los_heading(own_x_m, own_y_m, tgt_x_m, tgt_y_m)
    if params.astern_gain == 0.0:
        return psi_los
    beta = stern_angle(own_x_m, own_y_m, tgt_x_m, tgt_y_m, tgt_course_rad)
    bias = np.clip(params.astern_gain * beta, -params.astern_bias_max_rad,
                   params.astern_bias_max_rad)
    return wrap_pi_array(psi_los + bias)


def desired_speed(
    params: GuidanceParams, zone: Zone, own_x_m: ArrayLike, own_y_m: ArrayLike,
    own_psi_rad: ArrayLike, tgt_x_m: ArrayLike, tgt_y_m: ArrayLike, tgt_course_rad: ArrayLike,
    tgt_speed_mps: ArrayLike, braking: Callable[[NDArray[np.float64]], NDArray[np.float64]]
    | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Desired surge speed u_h, range and d_b at each point (the paper leaves u_h open).

    u_h makes the range error decay with time constant τ: the target's velocity along the
    line of sight, plus the saturated range error over τ, divided by the cosine of own
    heading to the line of sight (own ship closes only along its heading); at least the turn
    speed while the target bears abaft the beam. With ``braking`` (the hull's hardest
    deceleration by speed, `mpc.steady.Braking.decel`) the closing speed is also held to
    what the hull can shed over the range error left, √(2·a·|range − d_b|), with a taken at
    the target's speed (or the turn speed, if more): the speed own ship has to come down to.
    A hull that can only coast (no astern) then arrives at d_b without running through it.
    Returns (u_h, range_m, d_b_m).
    """
    dx = np.asarray(tgt_x_m) - np.asarray(own_x_m)
    dy = np.asarray(tgt_y_m) - np.asarray(own_y_m)
    rng = np.hypot(dx, dy)
    psi_los = np.arctan2(dy, dx)
    beta = stern_angle(own_x_m, own_y_m, tgt_x_m, tgt_y_m, tgt_course_rad)
    d_b = optimal_distance(zone, beta)
    v_t_los = np.asarray(tgt_speed_mps) * np.cos(np.asarray(tgt_course_rad) - psi_los)
    closing = np.clip((rng - d_b) / params.range_time_constant_s,
                      -params.closing_speed_max_mps, params.closing_speed_max_mps)
    if braking is not None:
        u_end = np.maximum(np.abs(np.asarray(tgt_speed_mps, dtype=float)), params.turn_speed_mps)
        shed = np.sqrt(2.0 * braking(u_end) * np.abs(rng - d_b))
        closing = np.clip(closing, -shed, shed)
    cos_los = np.cos(np.asarray(own_psi_rad) - psi_los)
    u_h = (v_t_los + closing) / np.maximum(cos_los, 0.5)
    # Target abaft the beam: keep steerage way to come round (D23).
    u_h = np.where(cos_los < 0.0, np.maximum(u_h, params.turn_speed_mps), u_h)
    u_h = np.clip(u_h, params.speed_min_mps, params.speed_max_mps)
    return u_h, rng, d_b
