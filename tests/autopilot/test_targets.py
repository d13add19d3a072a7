"""TargetTracker: target selection by source id, NED conversion, and a steady filtered track."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pymap3d
import pytest
from hypothesis import given
from hypothesis import strategies as st

from autopilot.config import GnssConfig, TargetConfig
from autopilot.navigation import Navigator
from autopilot.targets import CONTACTS_MAX, TargetTracker, normalise_id
from drivers.messages import TargetObservation, wrap_2pi
from mpc.types import TRACKERS

ORIGIN = (43.1, 5.9, 0.0)
NAV = Navigator(GnssConfig(), origin=ORIGIN)


def _latlon(x: float, y: float) -> tuple[float, float]:
    """Geodetic position of a NED point (pymap3d), as a target's GNSS would report it."""
    lat, lon, _ = pymap3d.ned2geodetic(x, y, 0.0, *ORIGIN)
    return float(lat), float(lon)


def _ais(t: float, mmsi: str, x: float, y: float, sog: float | None = None,
         cog: float | None = None, source: str = "ais") -> TargetObservation:
    """A position report at NED (x, y)."""
    lat, lon = _latlon(x, y)
    return TargetObservation(t, source, mmsi, lat, lon, sog_mps=sog,
                             cog_rad=None if cog is None else wrap_2pi(cog))


def _tracker(**cfg: Any) -> TargetTracker:
    """A tracker using the test navigator's geodesy."""
    return TargetTracker(TargetConfig(**cfg), to_ned=NAV.geodetic_to_ned,
                         to_geodetic=NAV.ned_to_geodetic)


def test_ais_follows_the_configured_mmsi_and_ignores_others() -> None:
    """Only the configured MMSI feeds the filter; the others are kept as contacts."""
    tr = _tracker(source="ais", mmsi=257000001)
    for k in range(10):
        t = 6.0 * k
        assert tr.update(_ais(t, "257000001", 100.0 + 3.0 * t, 50.0, 3.0, 0.0))
        assert not tr.update(_ais(t + 1.0, "257999999", -400.0, 300.0, 5.0, 1.0))
    assert tr.target_id == "257000001" and tr.ignored == 10 and tr.accepted == 10
    track = tr.track(54.0)
    assert track is not None
    assert track.x_m == pytest.approx(100.0 + 3.0 * 54.0, abs=10.0)
    assert track.y_m == pytest.approx(50.0, abs=10.0)
    ids = [c.target_id for c in tr.contacts]
    assert ids == ["257999999", "257000001"]
    assert tr.contacts[1].count == 10 and tr.contacts[1].lat_deg is not None


def test_ais_mmsi_zero_takes_the_first_seen() -> None:
    """With mmsi = 0 the first MMSI heard is followed and later ones are ignored."""
    tr = _tracker(source="ais", mmsi=0)
    assert tr.target_id is None
    assert tr.update(_ais(0.0, "311000222", 0.0, 0.0))
    assert not tr.update(_ais(1.0, "311000333", 50.0, 0.0))
    assert tr.target_id == "311000222" and tr.switches == 1


def test_a_static_report_is_heard_but_not_filtered() -> None:
    """A name-only AIS report updates the contact table, not the track."""
    tr = _tracker(source="ais", mmsi=257000001)
    assert not tr.update(TargetObservation(0.0, "ais", "257000001", name="TARGET"))
    assert tr.track(0.0) is None and tr.rejected == 0
    assert tr.contacts[0].name == "TARGET"


def test_radar_range_and_bearing_become_ned_off_own_ship() -> None:
    """TTM range and true bearing are put off own ship's NED position."""
    tr = _tracker(source="radar", radar_target=3)
    own = (100.0, 50.0)
    obs = TargetObservation(0.0, "radar", "03", range_m=200.0, bearing_rad=math.radians(60.0),
                            sog_mps=3.0, cog_rad=0.0)
    assert tr.update(obs, own)
    assert not tr.update(TargetObservation(0.5, "radar", "4", range_m=90.0, bearing_rad=1.0),
                         own)
    track = tr.track(0.0)
    assert track is not None and tr.target_id == "3"
    assert track.x_m == pytest.approx(100.0 + 200.0 * 0.5)
    assert track.y_m == pytest.approx(50.0 + 200.0 * math.sqrt(3.0) / 2.0)


def test_radar_without_own_position_is_refused() -> None:
    """A range/bearing cannot be placed before own ship's position is known."""
    tr = _tracker(source="radar")
    assert not tr.update(TargetObservation(0.0, "radar", "1", range_m=200.0, bearing_rad=1.0))
    assert tr.rejected == 1 and tr.track(0.0) is None


@pytest.mark.parametrize("tracker", TRACKERS)
def test_radar_noise_grows_with_range_and_the_track_is_steady(tracker: str) -> None:
    """A stationary radar target at 1.5 km (10 m, 0.5° noise) settles within metres.

    One fix is off by 10 m in range and 13 m across; either tracker ends within 8 m with
    its speed near 0, and does not drift. The IMM (its CV model's 0.02 m/s²) also keeps the
    settled track (RMS over its last 40 fixes) under 8 m; the Singer filter (0.05 m/s²,
    made for a manoeuvring target) follows the noise more: ~10 m."""
    rng = np.random.default_rng(3)
    tr = _tracker(source="radar", tracker=tracker)
    truth = (900.0, 1200.0)
    r0, b0 = math.hypot(*truth), math.atan2(truth[1], truth[0])
    errs = []
    for k in range(120):
        obs = TargetObservation(2.5 * k, "radar", "1", range_m=r0 + rng.normal(0, 10.0),
                                bearing_rad=b0 + rng.normal(0, math.radians(0.5)))
        tr.update(obs, (0.0, 0.0))
        track = tr.track(2.5 * k)
        if k >= 80:
            assert track is not None
            errs.append(math.hypot(track.x_m - truth[0], track.y_m - truth[1]))
    track = tr.track(300.0)
    assert track is not None and tr.rejected == 0
    assert math.hypot(track.x_m - truth[0], track.y_m - truth[1]) < 8.0
    if tracker == "imm":
        assert float(np.sqrt(np.mean(np.square(errs)))) < 8.0
    assert track.speed_mps < 0.3


def test_mavlink_first_seen_is_forgotten_after_ten_seconds_of_silence() -> None:
    """FOLL_SYSID = 0: the first system is followed until 10 s without it, then the next."""
    tr = _tracker(source="mavlink", follow_sysid=0)
    for k in range(10):
        assert tr.update(_ais(0.5 * k, "2", 10.0 + 0.5 * k, 0.0, 1.0, 0.0, "mavlink"))
        assert not tr.update(_ais(0.5 * k, "3", -200.0, 0.0, source="mavlink"))
    assert tr.target_id == "2"
    # System 2 last heard at 4.5 s; system 3 keeps talking.
    assert not tr.update(_ais(14.0, "3", -200.0, 0.0, source="mavlink"))
    assert tr.target_id == "2"
    assert tr.update(_ais(14.6, "3", -200.0, 0.0, 0.0, 0.0, source="mavlink"))
    assert tr.target_id == "3" and tr.switches == 2
    track = tr.track(14.6)
    assert track is not None and track.x_m == pytest.approx(-200.0, abs=0.1)


def test_mavlink_configured_sysid_is_never_forgotten() -> None:
    """FOLL_SYSID = 2: silence makes the track invalid but another system is not taken."""
    tr = _tracker(source="mavlink", follow_sysid=2)
    assert tr.update(_ais(0.0, "2", 0.0, 0.0, source="mavlink"))
    assert not tr.update(_ais(30.0, "3", 5.0, 0.0, source="mavlink"))
    assert tr.target_id == "2" and not tr.valid(30.0) and tr.track(30.0) is None


def test_set_follow_id_switches_target() -> None:
    """DO_FOLLOW picks another id at once; 0 goes back to first-seen without dropping it."""
    tr = _tracker(source="mavlink")
    tr.update(_ais(0.0, "2", 0.0, 0.0, source="mavlink"))
    tr.set_follow_id(3)
    assert tr.target_id == "3" and tr.follow_id == "3" and tr.track(0.0) is None
    assert tr.update(_ais(1.0, "3", 40.0, 0.0, source="mavlink"))
    tr.set_follow_id(0)
    assert tr.target_id == "3" and tr.follow_id is None


def test_other_sources_are_ignored() -> None:
    """With source "ais" a MAVLink observation is not used."""
    tr = _tracker(source="ais")
    assert not tr.update(_ais(0.0, "2", 0.0, 0.0, source="mavlink"))
    assert tr.ignored == 1 and tr.target_id is None


def test_lost_after_silence_and_age() -> None:
    """valid, age_s and track follow the time since the last accepted observation."""
    tr = _tracker(source="ais", mmsi=5)
    assert tr.age_s(0.0) == math.inf and not tr.valid(0.0)
    tr.update(_ais(1.0, "5", 0.0, 0.0, 2.0, 0.0))
    assert tr.age_s(4.0) == pytest.approx(3.0) and tr.valid(11.0)
    assert not tr.valid(11.5) and tr.track(11.5) is None


def test_lat_lon_for_telemetry() -> None:
    """lat_lon gives the filtered position back in degrees."""
    tr = _tracker(source="mavlink", follow_sysid=7)
    tr.update(_ais(0.0, "7", 30.0, -20.0, 0.0, 0.0, source="mavlink"))
    lat_lon = tr.lat_lon(0.0)
    assert lat_lon is not None
    assert lat_lon == pytest.approx(_latlon(30.0, -20.0), abs=1e-7)
    assert TargetTracker(TargetConfig()).lat_lon(0.0) is None


def test_noisy_ais_gives_a_steady_track() -> None:
    """Class-A AIS every 6 s with 10 m position noise gives a steady course, speed and rate."""
    rng = np.random.default_rng(11)
    tr = _tracker(source="ais", mmsi=257000001)
    course, speed = math.radians(40.0), 4.0
    courses, speeds, rates, errs = [], [], [], []
    for k in range(60):
        t = 6.0 * k
        x, y = speed * t * math.cos(course), speed * t * math.sin(course)
        obs = _ais(t, "257000001", x + rng.normal(0, 10.0), y + rng.normal(0, 10.0),
                   speed + rng.normal(0, 0.1), course + rng.normal(0, math.radians(1.0)))
        tr.update(obs)
        track = tr.track(t)
        assert track is not None
        if t >= 60.0:
            courses.append(abs(math.remainder(track.course_rad - course, 2 * math.pi)))
            speeds.append(abs(track.speed_mps - speed))
            rates.append(abs(track.turn_rate_rad_s))
            errs.append(math.hypot(track.x_m - x, track.y_m - y))
    assert tr.rejected == 0 and tr.resets == 0
    assert max(courses) < math.radians(4.0)
    assert max(speeds) < 0.4
    assert max(rates) < math.radians(0.5)
    assert float(np.sqrt(np.mean(np.square(errs)))) < 7.0  # below one raw fix's 10 m


def test_contact_table_is_bounded_and_keeps_the_target() -> None:
    """The contact table holds at most CONTACTS_MAX and never drops the followed id."""
    tr = _tracker(source="ais", mmsi=0)
    tr.update(_ais(0.0, "1000", 0.0, 0.0))
    for k in range(CONTACTS_MAX + 10):
        tr.update(_ais(1.0 + 0.01 * k, str(2000 + k), 10.0, 0.0))
    assert len(tr.contacts) == CONTACTS_MAX
    assert "1000" in {c.target_id for c in tr.contacts}


def test_normalise_id() -> None:
    """Ids compare as text without leading zeros; 0 and empty mean "first seen"."""
    assert normalise_id(" 007 ") == "7" and normalise_id(0) is None and normalise_id("") is None
    assert normalise_id("ABC") == "ABC" and normalise_id(257000001) == "257000001"


def _raw(**values: Any) -> TargetObservation:
    """An observation built without its validation (what a buggy decoder might hand over)."""
    obj = object.__new__(TargetObservation)
    for f in dataclasses.fields(TargetObservation):
        default = None if f.default is dataclasses.MISSING else f.default
        object.__setattr__(obj, f.name, values.get(f.name, default))
    return obj


_F = st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e3, 1e3))
_OBS = st.builds(
    lambda t, src, tid, lat, lon, rng, brg, sog, cog: _raw(
        t=t, source=src, target_id=tid, lat_deg=lat, lon_deg=lon, range_m=rng,
        bearing_rad=brg, sog_mps=sog, cog_rad=cog),
    st.one_of(st.floats(0.0, 100.0), st.floats(allow_nan=True, allow_infinity=True)),
    st.sampled_from(["ais", "radar", "mavlink", "x"]),
    st.sampled_from(["0", "1", "2", "257000001", "", " 02"]),
    _F, _F, _F, _F, _F, _F,
)


@given(st.sampled_from(["ais", "radar", "mavlink"]), st.lists(_OBS, max_size=30),
       st.one_of(st.none(), st.tuples(st.floats(), st.floats())),
       st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(TRACKERS))
def test_random_observations_never_raise_or_give_a_non_finite_track(
    source: str, observations: list[TargetObservation], own: tuple[float, float] | None,
    t_query: float, tracker: str,
) -> None:
    """Whatever arrives, either tracker's update never raises and a track is finite."""
    tr = _tracker(source=source, tracker=tracker)
    for obs in observations:
        assert tr.update(obs, own) in (True, False)
    for t in (t_query, *(o.t for o in observations[-3:])):
        track = tr.track(t)
        if track is not None:
            scalars = [f.name for f in dataclasses.fields(track)
                       if f.name not in ("covariance", "forecast", "coasting")]
            assert all(math.isfinite(getattr(track, name)) for name in scalars)
            assert np.all(np.isfinite(np.asarray(track.covariance, dtype=float)))
            fc = track.forecast
            assert fc is not None and np.all(np.isfinite(fc.x_m)) and np.all(
                np.isfinite(fc.pos_cov))
        tr.lat_lon(t)
        tr.age_s(t)
