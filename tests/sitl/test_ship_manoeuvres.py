"""Standard manoeuvres: KVLCC2 L7 against free-running tests, DTMB 5415 against IMO.

Published references held here:
- Free-running KVLCC2 L7 (1:45.7) test conditions, SIMMAN 2008: approach 1.179 m/s,
  self-propulsion about 10.4 rev/s, rudder rate 15.8 deg/s (Lee, Toxopeus & Quadvlieg 2007,
  "Free sailing manoeuvring tests on KVLCC1 and KVLCC2", MARIN, as quoted in public SIMMAN
  model code; SIMMAN 2020 case 1.2: Fn 0.142, 15.68 deg/s).
- The measured turning indices and zig-zag overshoots of those free-running tests, with the
  MMG standard method's own calculation beside them: Yasukawa & Yoshimura 2015, "Introduction
  of MMG standard method for ship maneuvering predictions", J. Mar. Sci. Technol. 20:37-52
  (the paper's comparison of calculated and measured manoeuvres), as transcribed in a public
  KVLCC2 validation checklist. The +10/10 measured overshoots were checked independently
  against the digitised heading history of that test in ENSM-Nantes/Man3DdlCpp
  (emp_data/psi_ZZ10.dat: peak 18.31 deg, trough -31.79 deg, i.e. 8.3 and 21.8 deg).
- IMO MSC.137(76): advance <= 4.5 L, tactical diameter <= 5 L, 10/10 first overshoot
  <= 10 deg, 20/20 first overshoot <= 25 deg.

"+" is the first rudder order to starboard, "-" to port.
"""

from __future__ import annotations

import math

import pytest

from mpc.vessel import load_vessel
from sitl.manoeuvre import ManoeuvreError, approach_n_rps, turning_circle, zigzag

L7 = load_vessel("kvlcc2_l7")
FULL = load_vessel("dtmb5415")
MODEL = load_vessel("dtmb5415_2m")

# MARIN self-propulsion rev/s at 1.179 m/s (Lee, Toxopeus & Quadvlieg 2007).
MARIN_N_RPS = 10.4


def test_kvlcc2_self_propulsion_point() -> None:
    """At the SIMMAN approach speed the model needs a rev/s near MARIN's measured 10.4.

    The MMG standard coefficients (R'_0 = 0.022, w_P0 = 0.40, t_P = 0.22) need 11.87 rev/s:
    14 % above the free-running model. Held within 15 % so that a change is noticed.
    """
    n = approach_n_rps(L7, 1.179)
    assert n == pytest.approx(11.87, abs=0.01)
    assert abs(n / MARIN_N_RPS - 1.0) < 0.15


# Free-running test conditions: approach speed and the measured propeller rev/s, held.
FREE_RUNNING = {"speed_mps": 1.179, "n_rps": MARIN_N_RPS}

# (measured, MMG standard method's calculation), Yasukawa & Yoshimura 2015.
TURNING_L = {  # advance / L_pp, tactical diameter / L_pp
    ("+", "advance"): (3.25, 3.31), ("+", "tactical"): (3.34, 3.36),
    ("-", "advance"): (3.11, 3.26), ("-", "tactical"): (3.08, 3.26),
}
OVERSHOOT_DEG = {  # (angle, side, which overshoot)
    (10.0, "+", 1): (8.2, 5.2), (10.0, "+", 2): (21.9, 15.8),
    (10.0, "-", 1): (9.5, 7.6), (10.0, "-", 2): (15.0, 10.2),
    (20.0, "+", 1): (13.7, 10.9), (20.0, "-", 1): (15.1, 14.5),
}
SIDE = {"+": ("starboard", 1.0), "-": ("port", -1.0)}


@pytest.fixture(scope="module")
def kvlcc2_turns() -> dict[str, object]:
    """35 deg turning circles to starboard and port at the free-running conditions."""
    return {side: turning_circle(L7, sign * 35.0, **FREE_RUNNING)
            for side, (_, sign) in SIDE.items()}


@pytest.fixture(scope="module")
def kvlcc2_zigzags() -> dict[tuple[float, str], object]:
    """10/10 and 20/20 zig-zags, first to either side, at the free-running conditions."""
    return {(angle, side): zigzag(L7, angle, first=SIDE[side][0], **FREE_RUNNING)
            for angle in (10.0, 20.0) for side in SIDE}


@pytest.mark.parametrize(("side", "index"), sorted(TURNING_L))
def test_kvlcc2_turning_matches_free_running(kvlcc2_turns, side: str, index: str) -> None:
    """Advance and tactical diameter within 10 % of the measured (typical MMG accuracy).

    This model gives 3.28/3.21 L (+) and 3.14/2.94 L (-): within 1 % (advance) and 5 %
    (tactical diameter) of the tests, and within 0.32 L of the standard method's own figures.
    """
    measured, calculated = TURNING_L[(side, index)]
    r = kvlcc2_turns[side]
    value = (r.advance_m if index == "advance" else r.tactical_diameter_m) / L7.lpp_m
    assert value == pytest.approx(measured, rel=0.10)
    assert value == pytest.approx(calculated, rel=0.10)


@pytest.mark.parametrize(("angle", "side", "which"), sorted(OVERSHOOT_DEG))
def test_kvlcc2_zigzag_against_free_running(kvlcc2_zigzags, angle: float, side: str,
                                            which: int) -> None:
    """Overshoots: the first within 3 deg of the measured; each within 2 deg of the method's.

    The MMG standard method itself under-predicts this tanker's second overshoots by
    6.1 deg (+10/10) and 4.8 deg (-10/10); this model does so by 7.7 and 5.5 deg. The
    first overshoots, which the method predicts within 3 deg, this model predicts within
    3.0 deg (5.2 / 7.4 / 11.0 / 14.2 against 8.2 / 9.5 / 13.7 / 15.1).
    """
    measured, calculated = OVERSHOOT_DEG[(angle, side, which)]
    z = kvlcc2_zigzags[(angle, side)]
    value = z.overshoot1_deg if which == 1 else z.overshoot2_deg
    assert value == pytest.approx(calculated, abs=2.0)
    if which == 1:
        assert value == pytest.approx(measured, abs=3.0)
    else:
        # Second overshoots: off the measured by no more than the method is, plus 2 deg.
        assert abs(measured - value) <= abs(measured - calculated) + 2.0


def test_kvlcc2_regression_at_the_model_trim(kvlcc2_turns) -> None:
    """At the model's own trim rev/s (11.87) the indices are pinned, so a change is noticed."""
    stbd = turning_circle(L7, 35.0, speed_mps=1.179)
    port = turning_circle(L7, -35.0, speed_mps=1.179)
    L = L7.lpp_m
    assert stbd.approach_n_rps == pytest.approx(11.87, abs=0.01)
    assert stbd.advance_m / L == pytest.approx(3.11, abs=0.02)
    assert stbd.tactical_diameter_m / L == pytest.approx(3.09, abs=0.02)
    assert port.advance_m / L == pytest.approx(2.97, abs=0.02)
    assert port.tactical_diameter_m / L == pytest.approx(2.82, abs=0.02)
    for r in (stbd, port, *kvlcc2_turns.values()):
        assert 0.25 < r.steady_speed_mps / r.approach_speed_mps < 0.6  # large speed loss
        assert r.steady_diameter_m < r.tactical_diameter_m
    # The propeller makes the tanker asymmetric (gamma_R differs with the sign of beta_R),
    # as in the tests: the port turn is the tighter one.
    assert port.tactical_diameter_m < stbd.tactical_diameter_m
    assert kvlcc2_turns["-"].tactical_diameter_m < kvlcc2_turns["+"].tactical_diameter_m


@pytest.mark.parametrize(
    ("angle", "first", "os1", "os2"),
    [(10.0, "starboard", 4.98, 13.52), (10.0, "port", 7.00, 9.13),
     (20.0, "starboard", 10.65, 15.59), (20.0, "port", 13.58, 12.07)],
)
def test_kvlcc2_zigzag_regression(angle: float, first: str, os1: float, os2: float) -> None:
    """Zig-zag overshoots at the model's own trim rev/s: pinned (a change is noticed)."""
    z = zigzag(L7, angle, first=first)
    assert z.overshoot1_deg == pytest.approx(os1, abs=0.05)
    assert z.overshoot2_deg == pytest.approx(os2, abs=0.05)
    assert z.period_s > 0.0


def test_manoeuvre_propeller_can_be_held_at_a_given_rev_s() -> None:
    """--rps holds the given rev/s; one outside (0, n_max] is refused with the vessel named."""
    r = turning_circle(L7, 35.0, speed_mps=1.179, n_rps=10.4)
    assert r.approach_n_rps == 10.4
    with pytest.raises(ManoeuvreError, match="kvlcc2_l7"):
        zigzag(L7, 10.0, n_rps=L7.n_max_rps + 1.0)
    with pytest.raises(ManoeuvreError, match="rev/s"):
        turning_circle(L7, 35.0, n_rps=float("nan"))


@pytest.fixture(scope="module")
def d5415() -> dict[str, object]:
    """Turning circles and zig-zags of the full-scale and 2 m DTMB 5415."""
    out: dict[str, object] = {}
    for label, v in (("full", FULL), ("model", MODEL)):
        out[f"{label}_stbd"] = turning_circle(v, 35.0)
        out[f"{label}_port"] = turning_circle(v, -35.0)
        out[f"{label}_z10"] = zigzag(v, 10.0)
        out[f"{label}_z10p"] = zigzag(v, 10.0, first="port")
        out[f"{label}_z20"] = zigzag(v, 20.0)
    return out


def test_dtmb5415_meets_imo_msc137(d5415) -> None:
    """Full scale and 2 m model: advance <= 4.5 L, tactical <= 5 L, overshoots <= 10/25 deg."""
    for label, v in (("full", FULL), ("model", MODEL)):
        L = v.lpp_m
        for side in ("stbd", "port"):
            t = d5415[f"{label}_{side}"]
            assert t.advance_m <= 4.5 * L
            assert t.tactical_diameter_m <= 5.0 * L
        assert d5415[f"{label}_z10"].overshoot1_deg <= 10.0
        assert d5415[f"{label}_z20"].overshoot1_deg <= 25.0


def test_dtmb5415_full_and_model_are_froude_consistent(d5415) -> None:
    """advance/L and tactical diameter/L of the 2 m model within 2 % of full scale."""
    full, model = d5415["full_stbd"], d5415["model_stbd"]
    for attr in ("advance_m", "tactical_diameter_m", "transfer_m", "steady_diameter_m"):
        a = getattr(full, attr) / FULL.lpp_m
        b = getattr(model, attr) / MODEL.lpp_m
        assert b == pytest.approx(a, rel=0.02), attr
    # Times scale with sqrt(lambda).
    assert model.time_to_90_s * math.sqrt(71.0) == pytest.approx(full.time_to_90_s, rel=0.02)
    assert d5415["model_z10"].overshoot1_deg == pytest.approx(
        d5415["full_z10"].overshoot1_deg, abs=0.2)


def test_dtmb5415_port_and_starboard_mirror(d5415) -> None:
    """The (symmetric) 5415 turns and zig-zags the same to port and to starboard."""
    for label in ("full", "model"):
        s, p = d5415[f"{label}_stbd"], d5415[f"{label}_port"]
        assert p.advance_m == pytest.approx(s.advance_m, rel=1e-6)
        assert p.tactical_diameter_m == pytest.approx(s.tactical_diameter_m, rel=1e-6)
        zs, zp = d5415[f"{label}_z10"], d5415[f"{label}_z10p"]
        assert zp.overshoot1_deg == pytest.approx(zs.overshoot1_deg, abs=1e-6)
    track_s = d5415["full_stbd"].trajectory.states
    track_p = d5415["full_port"].trajectory.states
    assert track_p[-1, 4] == pytest.approx(-track_s[-1, 4], rel=1e-6, abs=1e-6)


def test_dtmb5415_service_speed_is_reachable_with_margin() -> None:
    """18 kn needs less than n_max: the recorded n_max is 1.3 x the service rev/s."""
    n = approach_n_rps(FULL, FULL.service_speed_mps)
    assert n < FULL.n_max_rps / 1.25
    assert FULL.n_max_rps == pytest.approx(1.99)


def test_manoeuvre_input_is_checked() -> None:
    """Zero or excessive rudder, unreachable speed and bad sides are refused."""
    with pytest.raises(ManoeuvreError):
        turning_circle(L7, 0.0)
    with pytest.raises(ManoeuvreError, match="exceeds"):
        turning_circle(L7, 40.0)
    with pytest.raises(ManoeuvreError, match="not reachable"):
        turning_circle(L7, 35.0, speed_mps=5.0)
    with pytest.raises(ManoeuvreError):
        zigzag(L7, 10.0, first="aft")
