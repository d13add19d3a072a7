"""Empirical estimate of a vessel from particulars."""

from __future__ import annotations

import numpy as np
import pytest

from mpc.estimate import (
    HullParticulars,
    bseries_kt_kq,
    estimate_vessel,
    fit_bseries_quadratic,
    vessel_file_text,
)
from mpc.vessel import load_vessel, vessel_from_document


def _kvlcc2_particulars() -> HullParticulars:
    return HullParticulars(name="kvlcc2_est", lpp_m=7.0, beam_m=1.27, draft_m=0.46, cb=0.81,
                           service_speed_mps=1.179, displacement_m3=3.27, x_g_m=0.25,
                           prop_diameter_m=0.216, rudder_area_m2=0.0539, rudder_span_m=0.345,
                           rho_kg_m3=1000.0, rudder_rate_max_deg_s=15.68)


def test_added_mass_regressions_reproduce_kvlcc2() -> None:
    """Zhou et al. (1983) m'_y and J'_z land on the measured KVLCC2 values (0.223, 0.011)."""
    est = estimate_vessel(_kvlcc2_particulars())
    assert est.my_nd == pytest.approx(0.223, rel=0.05)
    assert est.jz_nd == pytest.approx(0.011, rel=0.10)
    ref = load_vessel("kvlcc2_l7")
    # Linear hull derivatives of the regression: right sign and order of magnitude.
    for name in ("yv_nd", "nv_nd", "nr_nd", "yr_nd"):
        a, b = getattr(est, name), getattr(ref, name)
        assert np.sign(a) == np.sign(b) and 0.3 < a / b < 3.0, name


def test_bseries_fit() -> None:
    """The quadratic K_T fit follows the B-series polynomial and K_T(0) is plausible."""
    kt0, _ = bseries_kt_kq(np.array([0.0]), 1.0, 0.7, 4)
    assert 0.40 < kt0[0] < 0.50  # B4-70, P/D 1.0: K_T(0) about 0.45
    (k0, k1, k2), (q0, q1, q2), j0 = fit_bseries_quadratic(0.87, 0.58, 5)
    j = np.linspace(0.0, j0, 50)
    kt, kq = bseries_kt_kq(j, 0.87, 0.58, 5)
    assert np.max(np.abs(k0 + k1 * j + k2 * j * j - kt)) < 0.02
    assert np.max(np.abs(q0 + q1 * j + q2 * j * j - kq)) < 0.003
    assert 0.8 < j0 < 1.1


def test_estimate_is_complete_and_round_trips() -> None:
    """Every field is sourced and the written text loads back to the same vessel."""
    est = estimate_vessel(_kvlcc2_particulars())
    assert all(est.sources[k].strip() for k in est.sources)
    import tomllib

    text = vessel_file_text(est)
    again = vessel_from_document(tomllib.loads(text), "<text>")
    assert again == est
    assert est.n_max_rps > 0.0 and "service speed" in est.sources["n_max_rps"]


def test_twin_screw_is_an_equivalent_pair() -> None:
    """Twin screws: counts recorded, epsilon = 1 assumption, sources say so."""
    v = load_vessel("dtmb5415")
    assert v.n_propellers == 2 and v.n_rudders == 2
    assert "equivalent single" in v.sources["n_propellers"]
    assert v.kq_k0 is not None


def test_particulars_are_checked() -> None:
    """Values outside the regressions' domain are refused with the field name."""
    with pytest.raises(ValueError, match="cb"):
        HullParticulars(name="x", lpp_m=10, beam_m=3, draft_m=1, cb=1.2, service_speed_mps=2)
    with pytest.raises(ValueError, match="pitch_ratio"):
        HullParticulars(name="x", lpp_m=10, beam_m=3, draft_m=1, cb=0.5, service_speed_mps=2,
                        pitch_ratio=2.0)
