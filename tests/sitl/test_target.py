"""The target emulator: AIS, radar and MAVLink reports decode to the target's truth."""

from __future__ import annotations

import asyncio
import dataclasses
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from autopilot.vtime import run_virtual
from drivers.ais import AisDecoder
from drivers.mavlink_target import target_from_mavlink
from drivers.messages import TargetObservation
from drivers.radar import RadarDecoder
from drivers.transport import memory_pipe
from sitl.devices.clock import SimClock
from sitl.devices.target import DEFAULT_MMSI, TargetSim
from sitl.plant import Plant
from sitl.scenario import Scenario, TargetSourceSpec, load_scenario
from sitl.target import TargetTrajectory


def _setup(name: str, **source: float) -> tuple[Scenario, Plant, TargetTrajectory]:
    """A built-in scenario (its source spec overridden), its plant and target truth."""
    sc = load_scenario(name)
    if source:
        spec = dataclasses.replace(sc.target_source, **source)  # type: ignore[arg-type]
        sc = dataclasses.replace(sc, target_source=spec)
    traj = TargetTrajectory(sc.target, sc.duration_s)
    return sc, Plant.from_scenario(sc, traj), traj


def _sim(sc: Scenario, plant: Plant, traj: TargetTrajectory, seed: int = 1) -> TargetSim:
    return TargetSim(sc.target_source, traj, plant, np.random.default_rng(seed))


def test_ais_reports_decode_to_the_truth_with_name_and_mmsi() -> None:
    """Type 5 (name) then type 1: MMSI, position within the AIS σ, SOG/COG of the target."""
    sc, plant, traj = _setup("straight")
    sim = _sim(sc, plant, traj)
    decoder = AisDecoder()
    obs: list[TargetObservation] = []
    for k in range(20):
        t = k * 6.0
        obs += decoder.feed(sim.report(t), t)
    names = [o for o in obs if o.name is not None and o.lat_deg is None]
    positions = [o for o in obs if o.lat_deg is not None]
    assert len(names) == 1 and names[0].name == "TARGET"  # one type 5 in the first 6 min
    assert len(positions) == 20
    errs = []
    for o in positions:
        assert o.lat_deg is not None and o.lon_deg is not None and o.target_id == str(
            DEFAULT_MMSI)
        truth = traj.state(o.t)
        n, e, _ = plant.from_geodetic(o.lat_deg, o.lon_deg)
        errs.append(math.hypot(n - truth.x_m, e - truth.y_m))
        assert o.sog_mps == pytest.approx(truth.speed_mps, abs=0.6)
        assert o.cog_rad is not None
        assert math.remainder(o.cog_rad - truth.course_rad, 2 * math.pi) == pytest.approx(
            0.0, abs=0.05)
        assert o.heading_rad == pytest.approx(round(math.degrees(truth.course_rad)) % 360 *
                                              math.pi / 180, abs=1e-9)
    assert max(errs) < 4 * math.sqrt(2) * sc.target_source.position_sigma_m
    # After six minutes the static report comes again.
    again = decoder.feed(sim.report(361.0), 361.0)
    assert [o.name for o in again if o.lat_deg is None] == ["TARGET"]


def test_radar_ttm_and_tll_give_range_and_bearing_from_own_ship() -> None:
    """TTM: range/bearing from own ship within the radar σ, true course; TLL: the same fix."""
    sc, plant, traj = _setup("paper-square")
    sim = _sim(sc, plant, traj)
    decoder = RadarDecoder()
    for k in range(30):
        t = k * 2.5
        ttm, tll = decoder.feed(sim.report(t), t)
        truth = traj.state(t)
        own = plant.state_at(t)
        dx, dy = truth.x_m - own[3], truth.y_m - own[4]
        assert ttm.target_id == tll.target_id == "1"
        assert ttm.range_m == pytest.approx(math.hypot(dx, dy), abs=5 * sc.target_source.
                                            range_sigma_m)
        assert ttm.bearing_rad is not None and ttm.range_m is not None
        brg_err = math.remainder(ttm.bearing_rad - math.atan2(dy, dx), 2 * math.pi)
        assert abs(brg_err) < 5 * sc.target_source.bearing_sigma_rad + 1e-3
        assert ttm.sog_mps == pytest.approx(truth.speed_mps, abs=0.02)
        assert tll.lat_deg is not None and tll.lon_deg is not None
        n, e, _ = plant.from_geodetic(tll.lat_deg, tll.lon_deg)
        x_ttm = own[3] + ttm.range_m * math.cos(ttm.bearing_rad)
        y_ttm = own[4] + ttm.range_m * math.sin(ttm.bearing_rad)
        assert math.hypot(n - x_ttm, e - y_ttm) < 3.0  # TTM rounding (1e-4 nm, 0.1°)


def test_mavlink_global_position_int_from_the_targets_system_id() -> None:
    """GLOBAL_POSITION_INT parses with pymavlink and maps to the truth, sysid 2, velocity."""
    sc, plant, traj = _setup("paper-sine")
    sim = _sim(sc, plant, traj)
    parser = mavlink2.MAVLink(None)
    for k in range(10):
        t = k * 0.2
        msgs = parser.parse_buffer(sim.report(t)) or []
        assert [m.get_type() for m in msgs] == ["GLOBAL_POSITION_INT"]
        obs = target_from_mavlink(msgs[0], t)
        assert obs.target_id == "2" and obs.lat_deg is not None and obs.lon_deg is not None
        truth = traj.state(t)
        n, e, _ = plant.from_geodetic(obs.lat_deg, obs.lon_deg)
        assert math.hypot(n - truth.x_m, e - truth.y_m) < 0.1  # 2 cm σ, 1e-7° steps
        assert obs.sog_mps == pytest.approx(truth.speed_mps, abs=0.15)
    hb = parser.parse_buffer(sim.mavlink_heartbeat()) or []
    assert hb[0].get_type() == "HEARTBEAT" and hb[0].type == mavlink2.MAV_TYPE_SURFACE_BOAT


def test_silent_and_jump() -> None:
    """Served in virtual time: silent(4 s) leaves a gap; jump(dx, dy) moves one fix only."""
    sc, plant, traj = _setup("paper-sine", position_sigma_m=0.0, rate_hz=2.0)

    async def main() -> list[tuple[float, float, float]]:
        clock = SimClock()
        sim = TargetSim(sc.target_source, traj, plant, np.random.default_rng(3), clock=clock)
        ours, theirs = memory_pipe()
        task = asyncio.ensure_future(sim.serve(theirs))
        parser = mavlink2.MAVLink(None)
        out: list[tuple[float, float, float]] = []

        async def faults() -> None:
            await clock.sleep_until(2.0)
            sim.silent(4.0)
            await clock.sleep_until(7.0)
            sim.jump(10.0, -5.0)

        hooks = asyncio.ensure_future(faults())
        while clock.now() < 9.9:
            data = await ours.read()
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "GLOBAL_POSITION_INT":
                    t = clock.now()
                    n, e, _ = plant.from_geodetic(m.lat / 1e7, m.lon / 1e7)
                    truth = traj.state(t)
                    out.append((round(t, 6), n - truth.x_m, e - truth.y_m))
        await ours.aclose()
        await asyncio.gather(task, hooks)
        return out

    got = run_virtual(main())
    times = [t for t, _, _ in got]
    assert not [t for t in times if 2.0 < t < 6.0]
    assert 1.5 in times and 6.0 in times
    jumped = [(t, dn, de) for t, dn, de in got if math.hypot(dn, de) > 1.0]
    assert len(jumped) == 1 and jumped[0][0] == 7.0
    assert jumped[0][1:] == pytest.approx((10.0, -5.0), abs=0.05)


def test_unknown_kind_is_refused() -> None:
    """A source kind the emulator does not speak is a ValueError at construction."""
    _, plant, traj = _setup("straight")
    with pytest.raises(ValueError, match="kind"):
        TargetSim(TargetSourceSpec(kind="sonar"), traj, plant)


@pytest.mark.parametrize("name", ["paper-sine", "standard/sine-2m-12s", "paper-square"])
def test_one_state_is_the_same_floats_as_the_arrays(name: str) -> None:
    """`state(t)` (floats for a sinusoid, the last one kept) gives the bits `states` gives at
    that time, before the run's start, through it and past its end, asked once or twice."""
    sc = load_scenario(name)
    traj = TargetTrajectory(sc.target, 600.0)
    rng = np.random.default_rng(7)
    times = np.concatenate([[0.0, -0.0, -30.0, 600.0, 700.0], rng.uniform(-50.0, 650.0, 2000)])
    x, y, c, v, r, a = traj.states(times)
    for i, t in enumerate(times.tolist()):
        for _ in range(2):  # the second from the kept state
            st = traj.state(t)
            assert (st.t_s, st.x_m, st.y_m, st.course_rad, st.speed_mps, st.turn_rate_rad_s,
                    st.speed_rate_mps2) == (t, x[i], y[i], c[i], v[i], r[i], a[i]), t
            assert math.copysign(1.0, st.t_s) == math.copysign(1.0, t)
