"""Scenario files: every built-in loads; bad files give one-line errors naming the key."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from sitl.scenario import (
    FAULT_KINDS,
    Scenario,
    ScenarioError,
    builtin_scenarios,
    load_scenario,
    perturb_vessel,
    with_overrides,
)

BUILTINS = ("paper-square", "paper-sine", "straight", "u-turn", "stop-and-go")

MINIMAL = """
duration_s = 60.0
[vessel]
controller = "kvlcc2_l7"
[start]
range_m = 30.0
[target]
track = "legs"
speed_mps = 1.0
legs = [{ kind = "straight", duration_s = 60.0 }]
[zone]
d1_m = 40.0
d2_m = 20.0
"""


def _write(tmp_path: Path, text: str, name: str = "case.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _error(path: Path | str) -> str:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert "\n" not in message
    return message


def test_builtin_list_has_the_required_scenarios() -> None:
    """The package ships the five scenarios the issue names."""
    assert set(BUILTINS) <= set(builtin_scenarios())


@pytest.mark.parametrize("name", BUILTINS)
def test_every_builtin_loads(name: str) -> None:
    """Each built-in scenario parses into a frozen Scenario with sane values."""
    sc = load_scenario(name)
    assert isinstance(sc, Scenario)
    assert sc.name == name
    assert sc.duration_s > 0 and sc.dt_s > 0
    assert sc.zone.d2_m < sc.zone.d1_m
    assert all(0.0 <= t <= sc.duration_s for t in sc.snapshot_times_s)
    with pytest.raises(AttributeError):
        sc.seed = 5  # type: ignore[misc]


def test_paper_square_matches_the_paper() -> None:
    """paper-square carries the paper's zone, wind, current, start and 600 s."""
    sc = load_scenario("paper-square")
    assert sc.vessel.controller == "dtmb5415"
    assert (sc.zone.d1_m, sc.zone.d2_m) == (500.0, 300.0)
    assert sc.environment.wind_speed_mps == 7.0 and sc.environment.wind_from_rad == 0.0
    assert sc.environment.current_speed_mps == 1.5
    assert math.isclose(sc.environment.current_to_rad, math.pi)
    assert sc.start.range_m == 500.0 and sc.duration_s == 600.0
    assert sc.snapshot_times_s == (130.0, 210.0, 325.0, 500.0, 600.0)
    assert sc.target_source.kind == "radar"


def test_paper_sine_is_model_scale() -> None:
    """paper-sine runs the 2 m model in the 3-7 m band on a sinusoid."""
    sc = load_scenario("paper-sine")
    assert sc.vessel.controller == "dtmb5415_2m"
    assert (sc.zone.d1_m, sc.zone.d2_m) == (7.0, 3.0)
    assert sc.target.track == "sine" and sc.target.sine is not None


def test_minimal_file_takes_defaults(tmp_path: Path) -> None:
    """A file with only the required keys loads, with documented defaults."""
    sc = load_scenario(_write(tmp_path, MINIMAL))
    assert sc.name == "case" and sc.dt_s == 0.1 and sc.control_period_s == 1.0
    assert sc.vessel.plant == "kvlcc2_l7" and sc.faults == ()
    assert sc.target_source.kind == "radar" and sc.target_source.rate_hz == 0.4


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (("duration_s = 60.0", "duraton_s = 60.0"), "duraton_s"),
        (("range_m = 30.0", "range_m = 30.0\nheadin_deg = 3.0"), "[start] headin_deg"),
        (("d1_m = 40.0", "d1_m = \"forty\""), "[zone] d1_m"),
        (("duration_s = 60.0", "duration_s = -5.0"), "duration_s"),
        (("range_m = 30.0", "range_m = 0.0"), "[start] range_m"),
        (("speed_mps = 1.0", "speed_mps = true"), "[target] speed_mps"),
        (("d2_m = 20.0", "d2_m = 45.0"), "[zone] d2_m"),
        (("track = \"legs\"", "track = \"zigzag\""), "[target] track"),
        (("kind = \"straight\"", "kind = \"wiggle\""), "[target.legs[0]] kind"),
        (("controller = \"kvlcc2_l7\"", "controller = \"no_such_ship\""), "[vessel] controller"),
        (("[start]", "seed = -1\n[start]"), "seed"),
        (("[start]", "[sensors.target]\ntarget_timeout_s = 0.1\n[start]"),
         "[sensors.target] target_timeout_s"),
    ],
)
def test_bad_values_name_file_and_key(tmp_path: Path, edit: tuple[str, str], key: str) -> None:
    """A typo, a string for a number, a negative or out-of-range value names its key."""
    old, new = edit
    assert old in MINIMAL
    path = _write(tmp_path, MINIMAL.replace(old, new, 1))
    message = _error(path)
    assert str(path) in message
    assert key in message


def test_missing_required_key(tmp_path: Path) -> None:
    """A missing required key says so and names it."""
    message = _error(_write(tmp_path, MINIMAL.replace("range_m = 30.0", "")))
    assert "[start] range_m" in message and "missing" in message


def test_missing_required_table(tmp_path: Path) -> None:
    """A missing [zone] table is named."""
    text = MINIMAL[: MINIMAL.index("[zone]")]
    assert "zone" in _error(_write(tmp_path, text))


def test_missing_file_and_unknown_builtin(tmp_path: Path) -> None:
    """A path that does not exist, or a name that is not built in, is one line."""
    message = _error(tmp_path / "nope.toml")
    assert "nope.toml" in message
    message = _error("no-such-scenario")
    assert "no-such-scenario" in message and "paper-square" in message


def test_invalid_toml(tmp_path: Path) -> None:
    """A file that is not TOML gives a one-line error naming the file."""
    path = _write(tmp_path, "duration_s = = 3\n")
    assert str(path) in _error(path)


def test_unknown_perturbed_field(tmp_path: Path) -> None:
    """plant_perturb may only scale real-valued fields of the plant's vessel."""
    text = MINIMAL.replace('controller = "kvlcc2_l7"',
                           'controller = "kvlcc2_l7"\nplant_perturb = { nr_ndd = 1.1 }')
    assert "[vessel] plant_perturb.nr_ndd" in _error(_write(tmp_path, text))
    text = MINIMAL.replace('controller = "kvlcc2_l7"',
                           'controller = "kvlcc2_l7"\nplant_perturb = { nr_nd = -1.0 }')
    message = _error(_write(tmp_path, text))
    assert "plant_perturb" in message and "nr_nd" in message


def test_perturb_vessel_scales_fields() -> None:
    """perturb_vessel multiplies the named fields and leaves the rest alone."""
    from mpc.vessel import load_vessel

    v = load_vessel("kvlcc2_l7")
    p = perturb_vessel(v, (("nr_nd", 1.2), ("r0_nd", 0.5)))
    assert math.isclose(p.nr_nd, 1.2 * v.nr_nd) and math.isclose(p.r0_nd, 0.5 * v.r0_nd)
    assert p.yv_nd == v.yv_nd


FAULTS = """
[[faults]]
time_s = 10.0
kind = "gnss_outage"
duration_s = 5.0

[[faults]]
time_s = 20.0
kind = "rudder_stuck"
duration_s = 8.0
params = { angle_deg = 10.0, side = "port" }
"""


def test_faults_are_parsed(tmp_path: Path) -> None:
    """[[faults]] entries are parsed in order with their params."""
    sc = load_scenario(_write(tmp_path, MINIMAL + FAULTS))
    assert [f.kind for f in sc.faults] == ["gnss_outage", "rudder_stuck"]
    assert sc.faults[1].time_s == 20.0 and sc.faults[1].duration_s == 8.0
    assert dict(sc.faults[1].params) == {"angle_deg": 10.0, "side": "port"}
    assert set(f.kind for f in sc.faults) <= set(FAULT_KINDS)


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (('kind = "gnss_outage"', 'kind = "gremlins"'), "[faults[0]] kind"),
        (("time_s = 10.0", "time_s = 100.0"), "[faults[0]] time_s"),
        (("duration_s = 5.0", "duration_s = 0.0"), "[faults[0]] duration_s"),
        (("duration_s = 5.0", "duration_s = 5.0\nwhen = 3"), "[faults[0]] when"),
    ],
)
def test_bad_faults(tmp_path: Path, edit: tuple[str, str], key: str) -> None:
    """An unknown fault kind, a fault after the run or a zero duration names the key."""
    text = MINIMAL + FAULTS.replace(edit[0], edit[1], 1)
    assert key in _error(_write(tmp_path, text))


def test_controller_and_guidance_overrides(tmp_path: Path) -> None:
    """[guidance] sets GuidanceParams; [controller.NAME] carries per-controller overrides."""
    text = MINIMAL + ("[guidance]\nrange_time_constant_s = 20.0\n"
                      "[controller.pid]\nspeed_speedup = 2\n")
    sc = load_scenario(_write(tmp_path, text))
    assert sc.guidance.range_time_constant_s == 20.0
    assert sc.overrides_for("pid") == {"speed_speedup": 2.0}
    assert sc.overrides_for("bompc") == {}
    bad = MINIMAL + "[guidance]\nrange_time_constant = 20.0\n"
    assert "[guidance] range_time_constant" in _error(_write(tmp_path, bad))


def test_with_overrides() -> None:
    """--seed and --duration replace the scenario's values and trim the snapshots."""
    sc = with_overrides(load_scenario("paper-square"), seed=7, duration_s=250.0)
    assert sc.seed == 7 and sc.duration_s == 250.0
    assert sc.snapshot_times_s == (130.0, 210.0)
    with pytest.raises(ScenarioError, match="duration_s"):
        with_overrides(sc, duration_s=-1.0)
