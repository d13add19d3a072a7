"""Navigator: dual-antenna own-ship state at the reference point, and its degradation ladder."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from autopilot.navigation import STATUSES, Navigator
from drivers.messages import (
    FixQuality,
    GnssAccuracy,
    GnssHeading,
    GnssMessage,
    GnssPosition,
    GnssVelocity,
    wrap_2pi,
)
from tests.helpers.nav import ORIGIN, Truth, _cfg, _feed, _position, _stream


def _errors(nav: Navigator, truth: Truth, t: float) -> dict[str, float]:
    """Absolute errors of the solution at t against the truth."""
    sol = nav.solution(t)
    assert sol.own is not None, sol.status
    x, y = truth.xy(t)
    return {
        "pos": math.hypot(sol.own.x_m - x, sol.own.y_m - y),
        "psi": abs(math.remainder(sol.own.psi_rad - truth.psi(t), 2 * math.pi)),
        "u": abs(sol.own.u_mps - truth.u),
        "v": abs(sol.own.v_mps - truth.v),
        "r": abs(sol.own.r_rad_s - truth.r),
    }


def _worst(nav: Navigator, truth: Truth, msgs: Iterator[GnssMessage],
           settle_s: float = 3.0) -> dict[str, float]:
    """Worst errors over a run (and the rms of r), once the rate window is full."""
    worst = dict.fromkeys(("pos", "psi", "u", "v", "r"), 0.0)
    r_sq = []
    for m in msgs:
        nav.update(m)
        if isinstance(m, GnssVelocity) and m.receiver == "stern" and m.t >= settle_s:
            err = _errors(nav, truth, m.t)
            r_sq.append(err["r"] ** 2)
            for k, v in err.items():
                worst[k] = max(worst[k], v)
    worst["r_rms"] = math.sqrt(sum(r_sq) / len(r_sq)) if r_sq else 0.0
    return worst


@pytest.mark.parametrize(("u", "v", "r_deg_s"), [(1.5, 0.0, 0.0), (1.2, 0.1, 3.0),
                                                  (0.8, -0.15, -6.0)])
def test_dual_antenna_gives_the_reference_point_state(u: float, v: float, r_deg_s: float) -> None:
    """Two RTK antennas ±0.8 m give position, heading, u, v and r of the reference point."""
    cfg = _cfg()
    truth = Truth(u, v, math.radians(r_deg_s))
    nav = Navigator(cfg, origin=ORIGIN)
    worst = _worst(nav, truth, _stream(truth, cfg, 30.0))
    sol = nav.solution(30.0)
    assert sol.status == "dual" and sol.valid and sol.antennas == 2 and not sol.degraded
    assert sol.quality == FixQuality.RTK_FIXED
    assert worst["pos"] < 0.06
    assert worst["psi"] < math.radians(3.0)
    # Sway error is mostly heading noise × speed (1.5 m/s × ~0.5°).
    assert worst["u"] < 0.08 and worst["v"] < 0.08
    # 2 cm on a 1.6 m baseline is ~1° of heading noise: a 2 s fit of 10 epochs leaves
    # σ_r = 1°/√(Σ(t − t̄)²) ≈ 0.56°/s.
    assert worst["r_rms"] < math.radians(0.8) and worst["r"] < math.radians(2.5)


def test_turn_rate_is_smooth_not_differenced() -> None:
    """The turn rate's noise is far below what raw differencing of 1° heading noise gives."""
    cfg = _cfg()
    truth = Truth(1.0, 0.0, math.radians(2.0))
    nav = Navigator(cfg, origin=ORIGIN)
    rates = []
    for m in _stream(truth, cfg, 40.0, seed=7):
        nav.update(m)
        if isinstance(m, GnssVelocity) and m.receiver == "stern" and m.t > 3.0:
            sol = nav.solution(m.t)
            assert sol.own is not None
            rates.append(sol.own.r_rad_s)
    # Raw differencing at 5 Hz of ~0.018 rad heading noise would give ~0.12 rad/s (7°/s) std.
    assert float(np.std(rates)) < math.radians(0.8)
    assert abs(float(np.mean(rates)) - truth.r) < math.radians(0.2)


def test_lever_arm_is_taken_out_of_position_and_velocity() -> None:
    """Off-centre antennas: the state is at the reference point, not at the antennas."""
    cfg = _cfg(bow=(1.6, 0.4), stern=(0.0, 0.4))
    truth = Truth(1.0, 0.05, 0.1)  # 5.7°/s: r × lever arm = 0.16 m/s at the bow
    nav = Navigator(cfg, origin=ORIGIN)
    worst = _worst(nav, truth, _stream(truth, cfg, 20.0, velocities=("bow",)))
    assert worst["pos"] < 0.06
    assert worst["u"] < 0.05 and worst["v"] < 0.05
    # The antennas' midpoint is 0.89 m from the reference point; the bow's sway is 0.21 m/s.
    sol = nav.solution(20.0)
    assert sol.own is not None and sol.status == "dual"
    _, _, bvn, bve = truth.antenna(20.0, 1.6, 0.4)
    bow_sway = -math.sin(truth.psi(20.0)) * bvn + math.cos(truth.psi(20.0)) * bve
    assert abs(bow_sway - sol.own.v_mps) > 0.1


def test_relposned_heading_is_corrected_for_the_baseline_direction() -> None:
    """RELPOSNED from the stern rover (vector bow → stern) gives the hull heading."""
    cfg = _cfg(heading_source="relposned")
    truth = Truth(1.0, 0.0, 0.0, psi0=1.0)
    nav = Navigator(cfg, origin=ORIGIN)
    for m in _stream(truth, cfg, 4.0):
        nav.update(m)
        if isinstance(m, GnssPosition) and m.receiver == "stern":
            nav.update(GnssHeading(m.t, "stern", wrap_2pi(truth.psi(m.t) + math.pi),
                                   "ubx-relposned", 1.6, FixQuality.RTK_FIXED))
    sol = nav.solution(4.0)
    assert sol.status == "relposned" and sol.own is not None and sol.valid
    assert abs(math.remainder(sol.own.psi_rad - 1.0, 2 * math.pi)) < 1e-9


def test_relposned_with_a_wrong_baseline_length_falls_back_to_dual() -> None:
    """A RELPOSNED baseline far from the antennas' distance (wrong fix) is not used."""
    cfg = _cfg(heading_source="relposned")
    truth = Truth(1.0, 0.0, 0.0)
    nav = Navigator(cfg, origin=ORIGIN)
    for m in _stream(truth, cfg, 4.0):
        nav.update(m)
        if isinstance(m, GnssPosition) and m.receiver == "stern":
            assert not nav.update(GnssHeading(m.t, "stern", 2.0, "ubx-relposned", 3.1))
    assert nav.rejected_heading > 0
    assert nav.solution(4.0).status == "dual"


def test_hdt_heading_is_the_hull_heading() -> None:
    """heading_source "hdt": the receiver's HDT is used as the heading."""
    cfg = _cfg(heading_source="hdt")
    truth = Truth(1.0, 0.0, 0.0, psi0=5.0)
    nav = Navigator(cfg, origin=ORIGIN)
    for m in _stream(truth, cfg, 3.0):
        nav.update(m)
        if isinstance(m, GnssPosition) and m.receiver == "bow":
            nav.update(GnssHeading(m.t, "bow", 5.0, "hdt", None))
    sol = nav.solution(3.0)
    assert sol.status == "hdt" and sol.own is not None
    assert sol.own.psi_rad == pytest.approx(5.0, abs=1e-9)
    assert _errors(nav, truth, 3.0)["pos"] < 0.05


def test_heading_message_ignored_when_config_says_baseline() -> None:
    """With heading_source "baseline" a receiver heading is not used."""
    nav = Navigator(_cfg(), origin=ORIGIN)
    assert not nav.update(GnssHeading(1.0, "bow", 1.0, "hdt", None))
    assert nav.rejected_heading == 1


def test_single_antenna_at_speed_takes_heading_from_cog() -> None:
    """With the stern silent and the boat moving, heading is the bow's course over ground."""
    cfg = _cfg()
    truth = Truth(2.0, 0.0, 0.0, psi0=2.5)
    nav = Navigator(cfg, origin=ORIGIN)
    t = _feed(nav, _stream(truth, cfg, 6.0, receivers=("bow",)))
    sol = nav.solution(t)
    assert sol.status == "single-bow" and sol.valid and sol.degraded and sol.antennas == 1
    err = _errors(nav, truth, t)
    assert err["psi"] < math.radians(2.0)
    assert err["pos"] < 0.08 and err["u"] < 0.05


def test_single_antenna_when_slow_has_no_heading() -> None:
    """Below cog_min_speed_mps one antenna gives a position but no heading and no OwnShip."""
    cfg = _cfg()
    truth = Truth(0.2, 0.0, 0.0)
    nav = Navigator(cfg, origin=ORIGIN)
    t = _feed(nav, _stream(truth, cfg, 3.0, receivers=("stern",)))
    sol = nav.solution(t)
    assert sol.status == "no-heading" and sol.own is None and not sol.valid
    assert sol.heading_age_s == math.inf and sol.fix_age_s < 0.5
    assert sol.position_lat_lon_alt is not None


def test_stern_going_silent_degrades_to_single_bow() -> None:
    """When one receiver stops, the solution steps down to the other after the timeout."""
    cfg = _cfg()
    truth = Truth(1.5, 0.0, 0.0)
    nav = Navigator(cfg, timeout_s=1.0, origin=ORIGIN)
    _feed(nav, _stream(truth, cfg, 5.0))
    assert nav.solution(5.0).status == "dual"
    t = _feed(nav, _stream(truth, cfg, 3.0, receivers=("bow",), t0=5.0))
    sol = nav.solution(t)
    assert sol.status == "single-bow" and sol.valid
    assert _errors(nav, truth, t)["pos"] < 0.08


def test_fixes_below_min_quality_do_not_count() -> None:
    """A stern in RTK float with min_quality "fixed" is ignored for control but still shown."""
    cfg = _cfg(min_quality="fixed")
    truth = Truth(1.5, 0.0, 0.0)
    nav = Navigator(cfg, origin=ORIGIN)
    t = _feed(nav, _stream(truth, cfg, 3.0, quality={"stern": FixQuality.RTK_FLOAT}))
    sol = nav.solution(t)
    assert sol.status == "single-bow" and sol.quality == FixQuality.RTK_FIXED
    assert nav.below_quality == 15
    assert sol.stern_fix is not None and sol.stern_fix.quality == FixQuality.RTK_FLOAT


def test_quality_is_the_worse_of_the_antennas_in_use() -> None:
    """Bow fixed and stern float (min "float"): the solution reports RTK_FLOAT."""
    cfg = _cfg(min_quality="float")
    truth = Truth(1.0, 0.0, 0.0)
    nav = Navigator(cfg, origin=ORIGIN)
    t = _feed(nav, _stream(truth, cfg, 3.0, quality={"stern": FixQuality.RTK_FLOAT}))
    assert nav.solution(t).quality == FixQuality.RTK_FLOAT


def test_stale_fixes_make_the_solution_invalid() -> None:
    """After the timeout without fixes there is no fix and no OwnShip."""
    cfg = _cfg()
    truth = Truth(1.0, 0.0, 0.0)
    nav = Navigator(cfg, timeout_s=1.5, origin=ORIGIN)
    t = _feed(nav, _stream(truth, cfg, 3.0))
    assert nav.solution(t + 1.0).valid
    sol = nav.solution(t + 1.6)
    assert sol.status == "no-fix" and not sol.valid and sol.own is None
    assert sol.fix_age_s == math.inf and sol.bow_fix is not None


def test_solution_is_extrapolated_to_the_query_time() -> None:
    """Asking 0.5 s after the last fix gives the position the boat has reached by then."""
    cfg = _cfg()
    truth = Truth(2.0, 0.0, math.radians(2.0))
    nav = Navigator(cfg, origin=ORIGIN)
    t = _feed(nav, _stream(truth, cfg, 10.0))
    sol = nav.solution(t + 0.5)
    assert sol.age_s == pytest.approx(0.5, abs=0.01)
    assert _errors(nav, truth, t + 0.5)["pos"] < 0.08


def test_multipath_jump_is_rejected_and_counted() -> None:
    """A single 5 m spike in the bow fixes is refused; the solution does not move."""
    cfg = _cfg()
    truth = Truth(1.5, 0.0, 0.0)
    nav = Navigator(cfg, origin=ORIGIN)
    for m in _stream(truth, cfg, 10.0):
        if isinstance(m, GnssPosition) and m.receiver == "bow" and m.t == 6.0:
            n, e, _, _ = truth.antenna(m.t, 0.8, 0.0)
            assert not nav.update(_position(m.t, "bow", n + 4.0, e - 3.0))
            assert _errors(nav, truth, m.t)["pos"] < 0.06
            continue
        nav.update(m)
    assert nav.rejected_jump == 1 and nav.jump_resets == 0
    assert _errors(nav, truth, 10.0 - 0.2)["pos"] < 0.06


def test_a_lasting_offset_is_taken_after_repeated_rejections() -> None:
    """A receiver that really moved (a new position held) is followed after a few epochs."""
    nav = Navigator(_cfg(), origin=ORIGIN, jump_misses_before_reset=3)
    assert nav.update(_position(0.0, "bow", 0.0, 0.0))
    assert not nav.update(_position(0.2, "bow", 30.0, 0.0))
    assert not nav.update(_position(0.4, "bow", 30.0, 0.0))
    assert nav.update(_position(0.6, "bow", 30.0, 0.0))
    assert nav.rejected_jump == 2 and nav.jump_resets == 1
    assert nav.update(_position(0.8, "bow", 30.0, 0.0))


def _raw(cls: type, **values: Any) -> Any:
    """A message built without its validation (what a buggy decoder might hand over)."""
    obj = object.__new__(cls)
    for f in dataclasses.fields(cls):
        default = None if f.default is dataclasses.MISSING else f.default
        object.__setattr__(obj, f.name, values.get(f.name, default))
    return obj


@pytest.mark.parametrize("bad", [
    {"lat_deg": math.nan}, {"lat_deg": 95.0}, {"lon_deg": -181.0}, {"alt_m": math.inf},
    {"t": math.nan}, {"receiver": "mast"}, {"quality": 9}, {"lat_deg": "59"},
])
def test_absurd_fixes_are_refused(bad: dict[str, Any]) -> None:
    """NaN, out-of-range or mistyped values, or an unknown receiver, are refused and counted."""
    nav = Navigator(_cfg())
    good = {"t": 1.0, "receiver": "bow", "lat_deg": 59.4, "lon_deg": 10.5, "alt_m": 1.0,
            "quality": FixQuality.RTK_FIXED, "num_sats": 12, "hdop": 0.7, "fix_time_s": None}
    assert not nav.update(_raw(GnssPosition, **(good | bad)))
    assert nav.rejected_absurd == 1 and nav.origin is None and nav.accepted == 0


def test_absurd_velocity_heading_and_accuracy_are_refused() -> None:
    """Non-finite velocities, headings and accuracies are refused and counted."""
    nav = Navigator(_cfg(heading_source="hdt"))
    assert not nav.update(_raw(GnssVelocity, t=1.0, receiver="bow", sog_mps=math.nan))
    assert not nav.update(_raw(GnssVelocity, t=1.0, receiver="bow", sog_mps=1.0,
                               vel_n_mps=math.inf, vel_e_mps=0.0))
    assert not nav.update(_raw(GnssHeading, t=1.0, receiver="bow", heading_rad=math.nan,
                               source="hdt"))
    assert not nav.update(_raw(GnssAccuracy, t=1.0, receiver="bow", std_north_m=-1.0,
                               std_east_m=1.0, std_alt_m=1.0))
    assert not nav.update("not a message")
    assert nav.rejected_absurd == 5


def test_origin_is_the_first_good_fix_and_geodesy_round_trips() -> None:
    """The tangent plane is fixed at the first good fix; NED ⇄ geodetic round-trips."""
    nav = Navigator(_cfg(min_quality="fixed"))
    assert nav.geodetic_to_ned(59.0, 10.0) is None and nav.ned_to_geodetic(0.0, 0.0) is None
    nav.update(GnssPosition(0.0, "bow", 59.0, 10.0, 5.0, FixQuality.RTK_FLOAT, 9, None, None))
    assert nav.origin is None  # below min quality
    nav.update(GnssPosition(0.2, "bow", 59.1, 10.2, 5.0, FixQuality.RTK_FIXED, 9, None, None))
    assert nav.origin == (59.1, 10.2, 5.0)
    geo = nav.ned_to_geodetic(120.0, -45.0)
    assert geo is not None
    back = nav.geodetic_to_ned(geo[0], geo[1], geo[2])
    assert back is not None
    assert back[0] == pytest.approx(120.0, abs=1e-6) and back[1] == pytest.approx(-45.0, abs=1e-6)
    assert nav.geodetic_to_ned(math.nan, 0.0) is None


def test_velocity_from_positions_when_the_receivers_send_none() -> None:
    """With GGA only (no RMC/VTG) u and v come from the slope of the positions."""
    cfg = _cfg()
    truth = Truth(1.5, 0.1, 0.0)
    nav = Navigator(cfg, origin=ORIGIN)
    t = _feed(nav, _stream(truth, cfg, 6.0, velocities=()))
    err = _errors(nav, truth, t)
    assert err["u"] < 0.05 and err["v"] < 0.05 and err["pos"] < 0.06


def test_with_actuators_fills_n_and_delta() -> None:
    """with_actuators and solution(n, δ) put the actuator state into the OwnShip."""
    cfg = _cfg()
    nav = Navigator(cfg, origin=ORIGIN)
    t = _feed(nav, _stream(Truth(1.0, 0.0, 0.0), cfg, 2.0))
    sol = nav.solution(t).with_actuators(8.5, -0.1)
    assert sol.own is not None and (sol.own.n_rps, sol.own.delta_rad) == (8.5, -0.1)
    own = nav.solution(t, 3.0, 0.2).own
    assert own is not None and (own.n_rps, own.delta_rad) == (3.0, 0.2)


def test_gst_accuracy_is_reported() -> None:
    """GST error estimates of the antennas in use show up as h_acc_m."""
    cfg = _cfg()
    nav = Navigator(cfg, origin=ORIGIN)
    t = _feed(nav, _stream(Truth(1.0, 0.0, 0.0), cfg, 2.0))
    nav.update(GnssAccuracy(t, "bow", 0.03, 0.04, 0.1))
    assert nav.solution(t).h_acc_m == pytest.approx(0.05)


def test_receiver_motion_reports_what_gps_raw_int_carries() -> None:
    """Speed and course over ground, GST h/v accuracy, speed accuracy; NaN when stale."""
    cfg = _cfg()
    nav = Navigator(cfg, origin=ORIGIN)
    t = _feed(nav, _stream(Truth(1.0, 0.0, 0.0), cfg, 2.0))
    nav.update(GnssAccuracy(t, "bow", 0.03, 0.04, 0.1))
    nav.update(GnssVelocity(t, "bow", 2.0, 0.5 * math.pi, 0.0, 2.0, speed_acc_mps=0.07))
    m = nav.receiver_motion("bow", t)
    assert m.sog_mps == pytest.approx(2.0) and m.cog_rad == pytest.approx(0.5 * math.pi)
    assert (m.h_acc_m, m.v_acc_m, m.speed_acc_mps) == pytest.approx((0.05, 0.1, 0.07))
    late = nav.receiver_motion("bow", t + 60.0)
    assert math.isnan(late.sog_mps) and math.isnan(late.h_acc_m)
    assert math.isnan(nav.receiver_motion("mast", t).sog_mps)

    rel = Navigator(_cfg(heading_source="relposned"), origin=ORIGIN)
    t = _feed(rel, _stream(Truth(1.0, 0.0, 0.0), cfg, 2.0))
    assert rel.update(GnssHeading(t, "bow", 0.0, "ubx-relposned", 1.6, FixQuality.RTK_FIXED,
                                  0.004))
    assert rel.receiver_motion("bow", t).heading_std_rad == pytest.approx(0.004)
    assert math.isnan(rel.receiver_motion("stern", t).heading_std_rad)


_FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                    st.floats(-2.0, 2.0), st.sampled_from([0.0, math.nan, math.inf, -math.inf]))
_LAT = st.one_of(_FLOATS, st.floats(ORIGIN[0] - 1e-4, ORIGIN[0] + 1e-4))
_LON = st.one_of(_FLOATS, st.floats(ORIGIN[1] - 1e-4, ORIGIN[1] + 1e-4))
_RX = st.sampled_from(["bow", "stern", "bow", "stern", "mast"])
_T = st.one_of(st.floats(0.0, 20.0), _FLOATS)
_MSG = st.one_of(
    st.builds(lambda t, rx, lat, lon, alt, q: _raw(
        GnssPosition, t=t, receiver=rx, lat_deg=lat, lon_deg=lon, alt_m=alt, quality=q,
        num_sats=10, hdop=None, fix_time_s=None),
        _T, _RX, _LAT, _LON, _FLOATS, st.sampled_from(list(FixQuality))),
    st.builds(lambda t, rx, sog, cog, vn, ve: _raw(
        GnssVelocity, t=t, receiver=rx, sog_mps=sog, cog_rad=cog, vel_n_mps=vn, vel_e_mps=ve),
        _T, _RX, _FLOATS, st.none() | _FLOATS, st.none() | _FLOATS, st.none() | _FLOATS),
    st.builds(lambda t, rx, h, src, base, q: _raw(
        GnssHeading, t=t, receiver=rx, heading_rad=h, source=src, baseline_m=base, quality=q),
        _T, _RX, _FLOATS, st.sampled_from(["hdt", "ubx-relposned"]), st.none() | _FLOATS,
        st.none() | st.sampled_from([*FixQuality, 7, "fixed", math.nan])),
    st.builds(lambda t, rx, sn, se: _raw(
        GnssAccuracy, t=t, receiver=rx, std_north_m=sn, std_east_m=se, std_alt_m=1.0),
        _T, _RX, _FLOATS, _FLOATS),
)


@given(st.lists(_MSG, max_size=40), st.lists(_T, min_size=1, max_size=5),
       st.sampled_from(["baseline", "relposned", "hdt"]))
def test_random_inputs_never_raise_or_give_a_non_finite_state(
    msgs: list[Any], times: list[float], heading_source: str
) -> None:
    """Whatever arrives, update never raises and an OwnShip, when given, is all finite."""
    nav = Navigator(_cfg(heading_source=heading_source, min_quality="single"))
    for m in msgs:
        assert nav.update(m) in (True, False)
    for t in times:
        sol = nav.solution(t)
        assert sol.status in STATUSES
        if sol.own is not None:
            assert all(math.isfinite(getattr(sol.own, f.name))
                       for f in dataclasses.fields(sol.own))
        if sol.valid:
            assert sol.own is not None and math.isfinite(sol.age_s)


_GOOD = list(_stream(Truth(1.2, 0.05, 0.05), _cfg(), 4.0))


@given(st.lists(st.tuples(st.integers(0, len(_GOOD) - 1), st.integers(0, 20), _FLOATS),
                max_size=12),
       st.floats(0.0, 6.0))
def test_corrupted_fields_in_a_good_stream_never_give_a_non_finite_state(
    edits: list[tuple[int, int, float]], t_query: float
) -> None:
    """A good stream with some fields swapped for random floats keeps the OwnShip finite."""
    msgs = list(_GOOD)
    for i, which, value in edits:
        names = [f.name for f in dataclasses.fields(msgs[i]) if f.name != "receiver"]
        name = names[which % len(names)]
        msgs[i] = _raw(type(msgs[i]), **(dataclasses.asdict(msgs[i]) | {name: value}))
    nav = Navigator(_cfg())
    for m in msgs:
        nav.update(m)
    sol = nav.solution(t_query)
    if sol.own is not None:
        assert all(math.isfinite(getattr(sol.own, f.name)) for f in dataclasses.fields(sol.own))
