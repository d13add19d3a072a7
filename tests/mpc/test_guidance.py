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


def test_a_hull_that_can_only_coast_is_not_asked_to_close_faster_than_it_can_shed() -> None:
    """KVLCC2 L7 has no astern: closing on d_b at the range law's 0.45 m/s it would run
    through d_b. With its braking the closing speed is held to √(2·a·e), a at the target's
    speed; far from d_b (and for a hull that can brake astern) the range law is unchanged."""
    from mpc.steady import Braking
    from mpc.vessel import load_vessel

    zone = Zone(45.0, 25.0, 0.0)
    params = GuidanceParams(range_time_constant_s=4.4, closing_speed_max_mps=0.45,
                            speed_max_mps=1.6, turn_speed_mps=0.45)
    coasting = Braking.of(load_vessel("kvlcc2_l7")).decel
    astern = Braking.of(load_vessel("dtmb5415")).decel
    a = float(coasting(0.8))
    for err_m in (0.5, 2.0, 5.0, 15.0):
        args = (params, zone, [0.0], [0.0], [0.0], [35.0 + err_m], [0.0], [0.0], [0.8])
        plain = float(desired_speed(*args)[0][0])
        held = float(desired_speed(*args, coasting)[0][0])
        assert plain == pytest.approx(0.8 + min(err_m / 4.4, 0.45))
        assert held - 0.8 == pytest.approx(min(plain - 0.8, math.sqrt(2.0 * a * err_m)))
        assert held < plain
        assert float(desired_speed(*args, astern)[0][0]) == pytest.approx(plain)


def test_braking_is_the_model_s_deceleration_full_astern_or_coasting() -> None:
    """The table is the MMG model's surge deceleration in calm water, zero rudder: at
    n_min for a hull with astern thrust, the shaft stopped for one without."""
    from mpc.mmg_compiled import CompiledMmg
    from mpc.steady import Braking
    from mpc.vessel import load_vessel

    for name in ("kvlcc2_l7", "dtmb5415"):
        v = load_vessel(name)
        u = 0.7 * v.service_speed_mps
        udot = CompiledMmg.calm(v).derivs(u, 0.0, 0.0, 0.0, min(v.n_min_rps, 0.0), 0.0)[0]
        assert float(Braking.of(v).decel(u)) == pytest.approx(-udot, rel=0.02)
    assert float(Braking.of(load_vessel("kvlcc2_l7")).decel(0.8)) < 0.01
    assert float(Braking.of(load_vessel("dtmb5415")).decel(4.6)) > 0.1
    assert float(Braking.of(load_vessel("dtmb5415")).decel(0.0)) == 0.0
