"""Astern propeller thrust (n < 0) in the MMG model: physics, continuity, files, crash stop.

Published references held here:
- IMO MSC.137(76) (2002), Standards for ship manoeuvrability, stopping ability: track reach
  in the full astern stopping test <= 15 L. IMO MSC/Circ.1053 (2002) Annex Appendix 3: only
  large tankers are likely to need more; its straight-line model (resistance ~ u², astern
  thrust constant and equal to its value with the ship dead in the water) is the reference
  formula below.
- Head reach of a 100 000 dwt supertanker 10-15 L (J. Navigation, "Reverse stopping ability
  of supertankers"): the slow, heavy end of the range; a fine, powerful frigate stops in a
  small fraction of that.
No measured crash stop of DTMB 5415 (or of its full-scale DDG-51) was found; the test checks
the model against the IMO limit, the tanker upper end and the MSC/Circ.1053 formula.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from mpc.estimate import HullParticulars, estimate_vessel
from mpc.integrate import simulate
from mpc.mmg import derivatives, forces, propeller_thrust_torque
from mpc.vessel import ASTERN_KT_RATIO_DEFAULT, VESSEL_DIR, VesselFileError, load_vessel
from sitl.manoeuvre import approach_n_rps

FULL = load_vessel("dtmb5415")
MODEL = load_vessel("dtmb5415_2m")
L7 = load_vessel("kvlcc2_l7")


def _straight(u: float) -> np.ndarray:
    return np.array([u, 0.0, 0.0, 0.0, 0.0, 0.0])


def _crash_stop(vessel):
    """Full astern from the service speed, helm amidships, until the ahead speed changes sign."""
    u0 = vessel.service_speed_mps
    n0 = approach_n_rps(vessel, u0)
    dt = vessel.lpp_m / u0 / 100.0
    tr = simulate(_straight(u0), dt, 60.0 * vessel.lpp_m / u0, vessel,
                  command=(vessel.n_min_rps, 0.0), n0_rps=n0,
                  stop=lambda _t, s: s[0] <= 0.0)
    return tr, n0


def test_astern_decelerates_faster_than_coasting() -> None:
    """At 5 m/s full astern sheds speed many times faster than a stopped propeller does."""
    coast = derivatives(_straight(5.0), 0.0, 0.0, FULL)[0]
    half = derivatives(_straight(5.0), 0.5 * FULL.n_min_rps, 0.0, FULL)[0]
    full = derivatives(_straight(5.0), FULL.n_min_rps, 0.0, FULL)[0]
    assert -0.02 < coast < 0.0  # coasting: about 0.007 m/s² (hull resistance only)
    assert full < half < coast
    assert full < 10.0 * coast  # more than ten times the coasting deceleration
    runs = {n: simulate(_straight(5.0), 1.0, 120.0, FULL, command=(n, 0.0), n0_rps=0.0)
            for n in (0.0, FULL.n_min_rps)}
    assert runs[FULL.n_min_rps].states[-1, 0] < runs[0.0].states[-1, 0] - 3.0


def test_crash_stop_distance_is_plausible() -> None:
    """Crash stop from 18 kn: a few ship lengths, inside IMO's 15 L and the MSC/Circ.1053 formula.

    Compared against: IMO MSC.137(76) track reach <= 15 L; supertanker head reach 10-15 L (the
    slow end); and MSC/Circ.1053 App. 3's straight-line distance S = m'/(2a) ln(1 + a u0²/T_A)
    for this model's own resistance a u² and full-astern bollard thrust T_A, which a run with
    the propeller reversal at the rate limit must exceed by less than u0 × reversal time.
    """
    tr, n0 = _crash_stop(FULL)
    L, u0 = FULL.lpp_m, FULL.service_speed_mps
    reach = float(tr.states[-1, 3])
    assert tr.states[-1, 0] <= 0.0 and abs(tr.states[-1, 4]) < 1e-9  # stopped, on the track
    assert 1.5 * L < reach < 15.0 * L
    assert reach == pytest.approx(2.95 * L, rel=0.02)  # regression: 2.95 L in 89.7 s
    assert tr.t_s[-1] == pytest.approx(89.7, abs=1.0)
    # MSC/Circ.1053 App. 3 straight-line model with this model's terms.
    rho, d = FULL.rho_kg_m3, FULL.draft_m
    m_eff = FULL.mass_kg + FULL.mx_nd * 0.5 * rho * L * L * d
    a = 0.5 * rho * L * d * FULL.r0_nd
    t_astern = -(1.0 - FULL.t_p) * propeller_thrust_torque(0.0, 0.0, 0.0, FULL.n_min_rps,
                                                           FULL)[0]
    s_formula = m_eff / (2.0 * a) * math.log(1.0 + a * u0 * u0 / t_astern)
    t_reverse = (n0 - FULL.n_min_rps) / FULL.n_rate_max_rps_s
    assert s_formula < reach < s_formula + u0 * t_reverse


def test_crash_stop_is_froude_consistent() -> None:
    """The 2 m model stops in the same number of its own lengths as the full-scale ship."""
    full, _ = _crash_stop(FULL)
    model, _ = _crash_stop(MODEL)
    assert model.states[-1, 3] / MODEL.lpp_m == pytest.approx(
        full.states[-1, 3] / FULL.lpp_m, rel=0.01)
    assert model.t_s[-1] * math.sqrt(71.0) == pytest.approx(full.t_s[-1], rel=0.02)


@pytest.mark.parametrize("u", [-1.0, 0.0, 0.5, 5.0, 9.26, 12.0])
def test_thrust_is_continuous_at_zero_and_monotone(u: float) -> None:
    """Thrust and surge force are continuous at n = 0 and never fall as n rises, at any u."""
    eps = 1e-7
    t_plus, q_plus = propeller_thrust_torque(u, 0.0, 0.0, eps, FULL)
    t_minus, q_minus = propeller_thrust_torque(u, 0.0, 0.0, -eps, FULL)
    t_zero, _ = propeller_thrust_torque(u, 0.0, 0.0, 0.0, FULL)
    assert t_zero == 0.0 and abs(t_plus) < 1.0 and abs(t_minus) < 1.0  # N, against ~1e6 N
    assert abs(q_plus) < 1.0 and abs(q_minus) < 1.0
    x_plus, _, _ = forces(u, 0.0, 0.0, eps, 0.2, FULL)
    x_minus, _, _ = forces(u, 0.0, 0.0, -eps, 0.2, FULL)
    assert x_plus == pytest.approx(x_minus, abs=1.0)
    n = np.linspace(FULL.n_min_rps, FULL.n_max_rps, 801)
    thrust, torque = propeller_thrust_torque(np.full_like(n, u), np.zeros_like(n),
                                             np.zeros_like(n), n, FULL)
    assert np.all(np.diff(thrust) >= -1e-6)  # (round-off of K_T(J_max) = 0 in the dead band)
    assert np.all(thrust[n < 0.0] < 0.0) and np.all(torque[n < 0.0] < 0.0)
    assert np.all(n * torque >= 0.0)  # shaft power 2π n Q never negative


def test_astern_bollard_thrust_is_the_documented_ratio() -> None:
    """Dead in the water, astern thrust is K_T,astern(0)/K_T(0) of the ahead thrust at |n|."""
    for v in (FULL, MODEL, L7):
        n = 0.5 * v.n_max_rps
        ahead, _ = propeller_thrust_torque(0.0, 0.0, 0.0, n, v)
        astern, _ = propeller_thrust_torque(0.0, 0.0, 0.0, -n, v)
        assert -astern / ahead == pytest.approx(v.kt_astern_ratio, rel=1e-12)
    assert FULL.kt_astern_ratio == pytest.approx(0.6)
    assert L7.kt_astern_k0 is None and L7.kt_astern_ratio == ASTERN_KT_RATIO_DEFAULT
    # Second quadrant: the coefficient stays at its bollard value whatever the ahead speed.
    n = FULL.n_min_rps
    t0, _ = propeller_thrust_torque(0.0, 0.0, 0.0, n, FULL)
    t9, _ = propeller_thrust_torque(9.26, 0.0, 0.0, n, FULL)
    assert t9 == pytest.approx(t0, rel=1e-12)
    # Third quadrant (going astern, propeller astern): thrust falls with astern speed.
    t_back, _ = propeller_thrust_torque(-3.0, 0.0, 0.0, n, FULL)
    assert t0 < t_back < 0.0


def test_rudder_gets_no_propeller_race_astern() -> None:
    """With n ≤ 0 the rudder sees the hull wake only: Y and N do not depend on n."""
    state = (6.0, 0.3, 0.002)
    delta = math.radians(20.0)
    _, y0, n0 = forces(*state, 0.0, delta, FULL)
    for n in (-0.01, 0.5 * FULL.n_min_rps, FULL.n_min_rps):
        _, y, nn = forces(*state, n, delta, FULL)
        assert y == pytest.approx(y0, rel=1e-12) and nn == pytest.approx(n0, rel=1e-12)
    _, y_ahead, _ = forces(*state, FULL.n_max_rps, delta, FULL)
    assert abs(y_ahead) > 1.5 * abs(y0)  # ahead, the race strengthens the rudder


@pytest.mark.parametrize("vessel", [FULL, MODEL], ids=["dtmb5415", "dtmb5415_2m"])
def test_scalar_and_batch_agree_astern(vessel) -> None:
    """The float path and the numpy path agree for n of both signs and u of both signs."""
    rng = np.random.default_rng(5)
    scale = math.sqrt(vessel.lpp_m / FULL.lpp_m)
    batch = np.column_stack([
        rng.uniform(-2.0, 12.0, 128) * scale, rng.uniform(-1.0, 1.0, 128) * scale,
        rng.uniform(-0.02, 0.02, 128) / scale, rng.normal(0, 100, 128),
        rng.normal(0, 100, 128), rng.uniform(-math.pi, math.pi, 128),
    ])
    n = rng.uniform(vessel.n_min_rps, vessel.n_max_rps, 128)
    n[:3] = (0.0, vessel.n_min_rps, -1e-9)
    delta = rng.uniform(-vessel.rudder_max_rad, vessel.rudder_max_rad, 128)
    out = derivatives(batch, n, delta, vessel)
    for k in range(batch.shape[0]):
        np.testing.assert_allclose(out[k], derivatives(batch[k], n[k], delta[k], vessel),
                                   rtol=1e-12, atol=1e-15)
    t_arr, q_arr = propeller_thrust_torque(batch[:, 0], batch[:, 1], batch[:, 2], n, vessel)
    for k in range(0, 128, 7):
        t_one, q_one = propeller_thrust_torque(batch[k, 0], batch[k, 1], batch[k, 2], n[k],
                                               vessel)
        assert t_one == pytest.approx(t_arr[k], rel=1e-12, abs=1e-9)
        assert q_one == pytest.approx(q_arr[k], rel=1e-12, abs=1e-9)


def test_ahead_thrust_is_still_yasukawa() -> None:
    """For n ≥ 0 the thrust is the MMG standard's, T = ρ D⁴ n² K_T(J) on J ∈ [0, J_max]."""
    v = FULL
    for u, n in ((9.26, 1.533), (3.0, 0.4), (0.0, 1.0), (9.26, 0.5), (-1.0, 1.2)):
        u_p = (1.0 - v.w_p0) * u
        j = min(max(u_p / (n * v.prop_diameter_m), 0.0), v.kt_j_max)
        kt = max(v.kt_k0 + v.kt_k1 * j + v.kt_k2 * j * j, 0.0)
        expect = v.n_propellers * v.rho_kg_m3 * v.prop_diameter_m**4 * n * n * kt
        thrust, _ = propeller_thrust_torque(u, 0.0, 0.0, n, v)
        assert thrust == pytest.approx(expect, rel=1e-9, abs=1e-6)


@pytest.mark.parametrize("vessel", [FULL, MODEL], ids=["dtmb5415", "dtmb5415_2m"])
def test_no_nan_anywhere_astern_or_ahead(vessel) -> None:
    """A sweep of u ∈ [−2, 12] m/s (full scale), n ∈ [n_min, n_max], with drift, yaw and helm."""
    scale = math.sqrt(vessel.lpp_m / FULL.lpp_m)  # Froude-scaled speeds for the 2 m model
    u = np.linspace(-2.0, 12.0, 57) * scale
    n = np.linspace(vessel.n_min_rps, vessel.n_max_rps, 41)
    uu, nn = (a.ravel() for a in np.meshgrid(u, n))
    with np.errstate(all="raise"):
        for v_frac, r_nd, delta in ((0.0, 0.0, 0.0), (0.1, 0.3, vessel.rudder_max_rad),
                                    (-0.3, -0.5, -vessel.rudder_max_rad)):
            states = np.column_stack([uu, v_frac * np.abs(uu) + 0.01 * scale,
                                      r_nd * np.abs(uu) / vessel.lpp_m, np.zeros_like(uu),
                                      np.zeros_like(uu), np.full_like(uu, 0.4)])
            d = derivatives(states, nn, delta, vessel)
            assert np.all(np.isfinite(d))
            thrust, torque = propeller_thrust_torque(states[:, 0], states[:, 1],
                                                     states[:, 2], nn, vessel)
            assert np.all(np.isfinite(thrust)) and np.all(np.isfinite(torque))
    for k in range(0, uu.size, 97):  # the scalar path on part of the grid
        assert all(math.isfinite(x) for x in derivatives(_straight(uu[k]), nn[k], 0.3, vessel))


def test_going_astern_settles_at_a_finite_speed() -> None:
    """Held full astern, the ship stops, then backs up to a steady speed below the ahead one.

    The hull keeps its ahead resistance R'_0 going astern (a stated limit), so the astern
    speed, about 7 m/s, is too high for a real hull; it is bounded and below the ahead speed.
    """
    n = FULL.n_min_rps
    tr = simulate(_straight(FULL.service_speed_mps), 1.0, 3000.0, FULL,
                  command=(n, 0.0), n0_rps=approach_n_rps(FULL, 9.26))
    u_end = tr.states[-1, 0]
    assert np.all(np.isfinite(tr.states))
    assert abs(derivatives(tr.states[-1], n, 0.0, FULL)[0]) < 1e-4  # settled
    ahead = simulate(_straight(FULL.service_speed_mps), 1.0, 3000.0, FULL, command=(-n, 0.0))
    assert -ahead.states[-1, 0] < u_end < -1.0


def test_vessel_files_allow_astern_where_stated() -> None:
    """5415 files go astern to −0.6 n_max with sourced values; the KVLCC2 files stay ahead-only."""
    for v in (FULL, MODEL):
        assert v.reverse_allowed and v.n_min_rps == pytest.approx(-0.6 * v.n_max_rps, rel=1e-3)
        assert v.kt_astern_k0 == pytest.approx(0.6 * v.kt_k0)
        for key in ("n_min_rps", "reverse_allowed", "kt_astern_k0"):
            assert "assumption" in v.sources[key] or "MSC/Circ.1053" in v.sources[key], key
    assert MODEL.n_min_rps == pytest.approx(FULL.n_min_rps * math.sqrt(71.0), rel=1e-9)
    for name in ("kvlcc2", "kvlcc2_l7"):
        v = load_vessel(name)
        assert not v.reverse_allowed and v.n_min_rps == 0.0


def test_estimate_with_reverse_reproduces_the_5415_file() -> None:
    """estimate_vessel(reverse=True) gives the file's astern fields; without, none of them."""
    base = dict(name="dtmb5415", lpp_m=142.0, beam_m=19.06, draft_m=6.15, cb=0.507,
                service_speed_mps=18 * 1852 / 3600, displacement_m3=8440.0, x_g_m=-0.652,
                n_propellers=2, prop_diameter_m=6.15, pitch_ratio=0.87, blade_area_ratio=0.58,
                n_blades=5, x_p_nd=-0.45, n_rudders=2, rudder_area_m2=15.4,
                rudder_max_deg=35.0, rudder_rate_max_deg_s=9.0, n_rate_max_rps_s=0.5,
                n_max_margin=1.3)
    est = estimate_vessel(HullParticulars(**base, reverse=True))
    assert replace(est, description=FULL.description) == FULL  # every field equals the file
    ahead = estimate_vessel(HullParticulars(**base))
    assert not ahead.reverse_allowed and ahead.n_min_rps == 0.0 and ahead.kt_astern_k0 is None
    with pytest.raises(ValueError, match="astern_n_fraction"):
        HullParticulars(**base, reverse=True, astern_n_fraction=1.5)


def test_astern_coefficient_is_checked(tmp_path) -> None:
    """kt_astern_k0 must be a positive number; the error names the key."""
    text = (VESSEL_DIR / "dtmb5415.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("kt_astern_k0 = { value = 0.232428,",
                                "kt_astern_k0 = { value = -0.2,"))
    with pytest.raises(VesselFileError, match=r"propeller\.kt_astern_k0.*out of range"):
        load_vessel(bad)
    no_reverse = replace(FULL, reverse_allowed=False)
    assert no_reverse.kt_astern_ratio == FULL.kt_astern_ratio  # physics, not the drive flag
