"""Guidance: the zone, the optimal distance (Eq. 3, corrected) and the desired speed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc.guidance import GuidanceParams, Zone, desired_speed, in_zone, optimal_distance

ZONE = Zone(500.0, 300.0, 20.0)
G = GuidanceParams(speed_max_mps=12.0)


def _u_h(own_x: float, own_psi: float, tgt_x: float = 0.0, tgt_course: float = 0.0,
         tgt_speed: float = 7.0, params: GuidanceParams = G) -> float:
    u_h, _, _ = desired_speed(params, ZONE, [own_x], [0.0], [own_psi], [tgt_x], [0.0],
                              [tgt_course], [tgt_speed])
    return float(u_h[0])


def test_optimal_distance_grows_with_beta_and_is_clamped() -> None:
    """d_b = (d1 + d2)/2 + d_T|β_T|, inside [d2, d1]."""
    assert optimal_distance(ZONE, 0.0) == pytest.approx(400.0)
    assert optimal_distance(ZONE, -math.pi / 2) == pytest.approx(400.0 + 20.0 * math.pi / 2)
    assert optimal_distance(Zone(500.0, 300.0, 1000.0), 1.0) == pytest.approx(500.0)


def test_zone_is_the_annulus_astern() -> None:
    """Astern inside the radii is in; ahead of the target or outside the radii is out."""
    assert in_zone(ZONE, -400.0, 0.0, 0.0, 0.0, 0.0)
    assert not in_zone(ZONE, 400.0, 0.0, 0.0, 0.0, 0.0)  # ahead of the target
    assert not in_zone(ZONE, -250.0, 0.0, 0.0, 0.0, 0.0)
    assert not in_zone(ZONE, -550.0, 0.0, 0.0, 0.0, 0.0)


def test_desired_speed_closes_a_long_range_and_opens_a_short_one() -> None:
    """On the stern axis: faster than the target when far, slower when close."""
    assert _u_h(-480.0, 0.0) > 7.0
    assert _u_h(-320.0, 0.0) < 7.0
    assert _u_h(-400.0, 0.0) == pytest.approx(7.0)


def test_turn_speed_keeps_steerage_with_the_target_abaft_the_beam() -> None:
    """A target behind own ship (own ship must come round): u_h is at least the turn speed.

    Here own ship heads away from a target that comes towards it, so the range law alone
    asks for nothing (u_h = 0); a stopped hull cannot turn, so the guidance keeps way on.
    """
    # Own ship 400 m north of the target, heading north; target heading north at 7 m/s,
    # so it bears right astern of own ship.
    no_floor = GuidanceParams(speed_max_mps=12.0, turn_speed_mps=0.0)
    assert _u_h(400.0, 0.0, params=no_floor) == pytest.approx(0.0)
    assert _u_h(400.0, 0.0) == pytest.approx(G.turn_speed_mps)
    # Ahead of the beam the floor does not apply: a stopped target close ahead means stop.
    assert _u_h(-320.0, 0.0, tgt_speed=0.0) == pytest.approx(0.0)
    assert _u_h(-320.0, 0.0) == pytest.approx(_u_h(-320.0, 0.0, params=no_floor))
    # The floor never exceeds the speed limit.
    capped = GuidanceParams(speed_max_mps=2.0, turn_speed_mps=3.0)
    assert _u_h(400.0, 0.0, params=capped) == pytest.approx(2.0)
    assert np.isfinite(_u_h(400.0, math.pi / 2))
