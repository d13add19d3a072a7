"""The target's course along BOMPC's horizon from the tracker's forecast (docs/decisions.md
D35).

Eq. 4 extrapolates the track's turn rate: on a target reversing ±3°/s turns every 30 s the
IMM follows each turn, so Eq. 4 swings the target's course 30° over the 10 s horizon, the
desired speed with it, and BOMPC brakes astern at each dip. The IMM's forecast mixes its
turning and straight models; the chord to it is the course the target's position keeps.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mpc.bompc import chord_courses
from mpc.target_filter import predict_target
from mpc.types import TargetForecast, TargetTrack
from sitl.evaluate import run_scenario
from sitl.scenario import load_scenario


def _turning_track(forecast: TargetForecast | None) -> TargetTrack:
    return TargetTrack(t_s=100.0, x_m=0.0, y_m=0.0, course_rad=0.0, speed_mps=7.0,
                       turn_rate_rad_s=math.radians(3.0), forecast=forecast)


def test_the_courses_are_the_forecast_s_chords_and_eq4_stays_without_one() -> None:
    j = np.arange(11)
    # A forecast along 30° true (north-east), while Eq. 4 turns at 3°/s from north.
    fc = TargetForecast(100.0, 1.0, 7.0 * j * math.cos(math.radians(30.0)),
                        7.0 * j * math.sin(math.radians(30.0)), np.zeros((11, 2, 2)))
    track = _turning_track(fc)
    eq4 = predict_target(track, 10, 1.0)
    out = chord_courses(eq4, track, 10, 1.0)
    assert out.course_rad[0] == eq4.course_rad[0]
    assert np.allclose(out.course_rad[1:], math.radians(30.0))
    assert np.array_equal(out.x_m, eq4.x_m) and np.array_equal(out.speed_mps, eq4.speed_mps)
    # No forecast, or one at another step or too short: Eq. 4's courses.
    for other in (None, dataclasses.replace(fc, dt_s=2.0),
                  dataclasses.replace(fc, x_m=fc.x_m[:5], y_m=fc.y_m[:5])):
        same = chord_courses(eq4, _turning_track(other), 10, 1.0)
        assert np.array_equal(same.course_rad, eq4.course_rad)


def test_bompc_with_the_imm_on_a_zigzag_keeps_closer_with_the_forecast_s_courses() -> None:
    sc = load_scenario("zigzag")
    sc = dataclasses.replace(sc, target_source=dataclasses.replace(sc.target_source,
                                                                   tracker="imm"))
    eq4 = run_scenario(sc, "bompc", seed=1)
    chords = run_scenario(sc, "bompc", seed=1, course_from_forecast=True)
    assert chords.metrics["range_rms_m"] < 0.6 * eq4.metrics["range_rms_m"]
    assert chords.metrics["prop_energy_kj"] < eq4.metrics["prop_energy_kj"]
    assert chords.metrics["in_zone_fraction"] == 1.0 and chords.held_steps == 0
