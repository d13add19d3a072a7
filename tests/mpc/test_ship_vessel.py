"""Vessel files: loading, sources, refusal of bad files, Froude scaling."""

from __future__ import annotations

import math
from dataclasses import fields
from pathlib import Path

import pytest

from mpc.vessel import Vessel, VesselFileError, list_vessels, load_vessel

VESSELS = ("kvlcc2_l7", "kvlcc2", "dtmb5415", "dtmb5415_2m")


def test_shipped_vessels_are_listed_and_load() -> None:
    """Every shipped file loads and every coefficient has a non-empty source."""
    assert set(VESSELS) <= set(list_vessels())
    for name in VESSELS:
        v = load_vessel(name)
        assert v.name == name
        numeric = [f.name for f in fields(Vessel)
                   if f.name not in ("name", "description", "sources", "reverse_allowed")
                   and getattr(v, f.name) is not None]
        missing = [k for k in numeric if not v.sources.get(k, "").strip()]
        assert not missing, f"{name}: no source for {missing}"


def test_load_by_path(tmp_path: Path) -> None:
    """A path loads that file; the name comes from the file, not the path."""
    src = Path(__file__).parents[2] / "mpc" / "vessels" / "kvlcc2_l7.toml"
    dst = tmp_path / "my_boat.toml"
    dst.write_text(src.read_text())
    assert load_vessel(dst) == load_vessel("kvlcc2_l7")
    assert load_vessel(str(dst)).name == "kvlcc2_l7"


def test_kvlcc2_l7_values_are_the_published_ones() -> None:
    """Spot-check the file against Yasukawa & Yoshimura (2015) and SIMMAN 2008."""
    v = load_vessel("kvlcc2_l7")
    assert (v.lpp_m, v.beam_m, v.draft_m, v.displacement_m3) == (7.0, 1.27, 0.46, 3.27)
    assert (v.yv_nd, v.nr_nd, v.nvvr_nd, v.f_alpha) == (-0.315, -0.049, -0.294, 2.747)
    assert math.degrees(v.rudder_rate_max_rad_s) == pytest.approx(15.68)
    assert v.service_speed_mps == pytest.approx(1.179)


def _write_modified(tmp_path: Path, old: str, new: str) -> Path:
    """The shipped L7 file with one line replaced (old must occur exactly once)."""
    text = (Path(__file__).parents[2] / "mpc" / "vessels" / "kvlcc2_l7.toml").read_text()
    assert text.count(old) == 1, old
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new))
    return path


@pytest.mark.parametrize(
    ("old", "new", "key", "rule"),
    [
        ('cb = { value = 0.810, source = "Y&Y 2015 Table 1 (C_b)" }\n', "", "particulars.cb",
         "missing"),
        ("lpp_m = { value = 7.0,", "lpp_m = { value = -7.0,", "particulars.lpp_m",
         "out of range"),
        ("yv_nd = { value = -0.315,", 'yv_nd = { value = "-0.315",', "hull.yv_nd",
         "must be a number"),
        ("n_rudders = { value = 1,", "n_rudders = { value = 1.5,", "rudder.n_rudders",
         "must be an integer"),
        ("[hull]\n", "[hull]\nyv_dash = { value = 1.0, source = \"x\" }\n", "hull.yv_dash",
         "unknown key"),
        ('[wind]\n', '[winds]\nx = 1\n[wind]\n', "winds", "unknown key"),
        ('kappa = { value = 0.50, source = "Y&Y 2015 (kappa)" }',
         "kappa = { value = 0.50 }", "rudder.kappa.source", "missing"),
        ("kappa = { value = 0.50, source", "kappa = { value = 0.50, unit = \"-\", source",
         "rudder.kappa.unit", "unknown key"),
        ("kappa = { value = 0.50, source = \"Y&Y 2015 (kappa)\" }", "kappa = 0.50",
         "rudder.kappa", "inline table"),
        ("n_min_rps = { value = 0.0,", "n_min_rps = { value = -1.0,", "actuators.n_min_rps",
         "reverse_allowed"),
        ("rudder_max_deg = { value = 35.0,", "rudder_max_deg = { value = 120.0,",
         "actuators.rudder_max_deg", "out of range"),
    ],
)
def test_bad_files_are_refused_naming_the_key(tmp_path: Path, old: str, new: str, key: str,
                                               rule: str) -> None:
    """Missing key, out of range, wrong type, unknown key: a one-line error names file+key."""
    path = _write_modified(tmp_path, old, new)
    with pytest.raises(VesselFileError) as err:
        load_vessel(path)
    msg = str(err.value)
    assert "\n" not in msg
    assert str(path) in msg and key in msg and rule in msg


def test_unknown_name_and_broken_toml(tmp_path: Path) -> None:
    """An unknown name lists the known ones; unparsable TOML is a one-line error."""
    with pytest.raises(VesselFileError, match=r"no such vessel.*kvlcc2_l7"):
        load_vessel("no_such_boat")
    bad = tmp_path / "broken.toml"
    bad.write_text("name = \n")
    with pytest.raises(VesselFileError, match="toml") as err:
        load_vessel(bad)
    assert "\n" not in str(err.value)
    with pytest.raises(VesselFileError, match="not found"):
        load_vessel(tmp_path / "absent.toml")


def test_froude_scaling_rules() -> None:
    """Lengths /λ, areas /λ², volume /λ³, speeds and times /√λ, rev/s and rates ×√λ."""
    v = load_vessel("dtmb5415")
    lam = 71.0
    s = v.scaled(lam)
    r = math.sqrt(lam)
    assert s.lpp_m == pytest.approx(v.lpp_m / lam)
    assert s.rudder_area_m2 == pytest.approx(v.rudder_area_m2 / lam**2)
    assert s.displacement_m3 == pytest.approx(v.displacement_m3 / lam**3)
    assert s.service_speed_mps == pytest.approx(v.service_speed_mps / r)
    assert s.n_max_rps == pytest.approx(v.n_max_rps * r)
    assert s.rudder_rate_max_rad_s == pytest.approx(v.rudder_rate_max_rad_s * r)
    assert s.n_rate_max_rps_s == pytest.approx(v.n_rate_max_rps_s * lam)
    assert (s.yv_nd, s.r0_nd, s.kt_k0) == (v.yv_nd, v.r0_nd, v.kt_k0)
    assert "Froude-scaled 1:71" in s.sources["lpp_m"]
    with pytest.raises(ValueError):
        v.scaled(0.0)


def test_2m_file_is_the_full_scale_file_froude_scaled() -> None:
    """dtmb5415_2m.toml equals dtmb5415.toml scaled 1:71 (to the written precision)."""
    full = load_vessel("dtmb5415")
    model = load_vessel("dtmb5415_2m")
    expect = full.scaled(71.0, name="dtmb5415_2m")
    for f in fields(Vessel):
        if f.name in ("name", "description", "sources", "rho_kg_m3"):
            continue
        a, b = getattr(model, f.name), getattr(expect, f.name)
        if isinstance(a, float):
            assert a == pytest.approx(b, rel=1e-8), f.name
        else:
            assert a == b, f.name
    assert model.lpp_m == pytest.approx(2.0)
