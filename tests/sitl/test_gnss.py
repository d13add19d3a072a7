"""The GNSS receiver emulator: its bytes decode with drivers.gnss into the plant's truth."""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest

from autopilot.vtime import run_virtual
from drivers.gnss import GnssDecoder
from drivers.messages import (
    FixQuality,
    GnssAccuracy,
    GnssHeading,
    GnssMessage,
    GnssPosition,
    GnssVelocity,
)
from drivers.transport import memory_pipe
from mpc.vessel import load_vessel
from sitl.devices.clock import SimClock
from sitl.devices.gnss import GnssNoise, GnssReceiverSim
from sitl.plant import Plant

BOW = (0.8, 0.1)
STERN = (-0.8, 0.0)


def _plant() -> Plant:
    """A 2 m model running at 1 m/s on heading 30°, turning slowly."""
    vessel = load_vessel("dtmb5415_2m")
    return Plant(vessel, state0=(1.0, 0.02, 0.05, 3.0, -2.0, math.radians(30.0)),
                 n_rps=10.0, delta_rad=math.radians(5.0))


def _decode(rx: GnssReceiverSim, t: float) -> list[GnssMessage]:
    """One epoch of ``rx`` through the daemon's own decoder (a fresh one: no partial data)."""
    decoder = GnssDecoder(rx.name)
    out = decoder.feed(rx.epoch(t), t)
    assert decoder.bad_checksum == decoder.bad_frames == decoder.bad_values == 0
    return out


def _errors(plant: Plant, rx: GnssReceiverSim, epochs: int) -> np.ndarray:
    """North/east position errors of ``epochs`` epochs at 10 Hz, the plant moving between."""
    errs = np.empty((epochs, 2))
    for k in range(epochs):
        plant.step(0.1)
        pos = [m for m in _decode(rx, plant.t_s) if isinstance(m, GnssPosition)]
        assert len(pos) == 1
        n, e, _ = plant.from_geodetic(pos[0].lat_deg, pos[0].lon_deg, pos[0].alt_m)
        x, y, _, _ = plant.antenna_ned(rx.antenna_xy_m, plant.t_s)
        errs[k] = (n - x, e - y)
    return errs


@pytest.mark.parametrize("protocol", ["nmea", "ubx", "auto"])
def test_position_is_the_antenna_truth_within_rtk_noise(protocol: str) -> None:
    """Each antenna's decoded fix is plant truth + lever arm, off by the RTK-fixed σ only."""
    plant = _plant()
    rxs = [GnssReceiverSim(n, plant, xy, protocol, 10.0, GnssNoise(),
                           np.random.default_rng(i)) for i, (n, xy) in
           enumerate((("bow", BOW), ("stern", STERN)))]
    for rx in rxs:
        errs = _errors(plant, rx, 60)
        assert np.all(np.abs(errs) < 5 * 0.015)
        assert 0.008 < float(np.std(errs)) < 0.025
    # The two antennas are 1.6 m apart along the hull at the plant's heading.
    fixes = [next(m for m in _decode(rx, plant.t_s) if isinstance(m, GnssPosition))
             for rx in rxs]
    (n1, e1, _), (n2, e2, _) = (plant.from_geodetic(f.lat_deg, f.lon_deg, f.alt_m)
                                for f in fixes)
    psi = plant.state_at(plant.t_s)[5]
    heading = math.atan2(e1 - e2, n1 - n2) - math.atan2(BOW[1] - STERN[1], BOW[0] - STERN[0])
    assert math.degrees(abs(math.remainder(heading - psi, 2 * math.pi))) < 3.0


def test_nmea_epoch_has_gga_rmc_vtg_gst_with_quality_and_velocity() -> None:
    """An NMEA epoch gives a fixed position, the antenna's velocity twice, and GST's σ."""
    plant = _plant()
    rx = GnssReceiverSim("bow", plant, BOW, "nmea", 10.0, GnssNoise(velocity_sigma_mps=0.0),
                         np.random.default_rng(1))
    msgs = _decode(rx, 0.0)
    kinds = [type(m).__name__ for m in msgs]
    assert kinds == ["GnssPosition", "GnssVelocity", "GnssVelocity", "GnssAccuracy"]
    pos = msgs[0]
    assert isinstance(pos, GnssPosition)
    assert pos.quality == FixQuality.RTK_FIXED and pos.fix_time_s == pytest.approx(43200.0)
    _, _, vn, ve = plant.antenna_ned(BOW, 0.0)
    for vel in msgs[1:3]:
        assert isinstance(vel, GnssVelocity) and vel.cog_rad is not None
        assert vel.sog_mps == pytest.approx(math.hypot(vn, ve), abs=0.002)
        assert vel.cog_rad == pytest.approx(math.atan2(ve, vn) % (2 * math.pi), abs=0.001)
    acc = msgs[3]
    assert isinstance(acc, GnssAccuracy) and acc.std_north_m == pytest.approx(0.015)


def test_ubx_velocity_components_and_relposned_heading() -> None:
    """NAV-PVT carries the antenna's NED velocity; NAV-RELPOSNED the base → rover heading."""
    plant = _plant()
    base = GnssReceiverSim("stern", plant, STERN, "ubx", 10.0, GnssNoise(),
                           np.random.default_rng(2))
    rover = GnssReceiverSim("bow", plant, BOW, "ubx", 10.0,
                            GnssNoise(velocity_sigma_mps=0.0, heading_sigma_rad=0.0),
                            np.random.default_rng(3), heading="relposned", moving_base=base)
    msgs = _decode(rover, 0.0)
    vel = next(m for m in msgs if isinstance(m, GnssVelocity))
    _, _, vn, ve = plant.antenna_ned(BOW, 0.0)
    assert (vel.vel_n_mps, vel.vel_e_mps) == pytest.approx((vn, ve), abs=0.001)
    head = next(m for m in msgs if isinstance(m, GnssHeading))
    psi = plant.state_at(0.0)[5]
    body = math.atan2(BOW[1] - STERN[1], BOW[0] - STERN[0])
    assert head.source == "ubx-relposned" and head.quality == FixQuality.RTK_FIXED
    assert head.heading_rad == pytest.approx(psi + body, abs=1e-4)
    assert head.baseline_m == pytest.approx(math.hypot(1.6, 0.1), abs=1e-3)
    # The base loses its fix: no heading any more.
    base.outage(5.0, at_s=0.0)
    assert not [m for m in _decode(rover, 1.0) if isinstance(m, GnssHeading)]


def test_hdt_is_the_hull_heading() -> None:
    """HDT on the designated receiver reports ψ (within its σ); heading_lost empties it."""
    plant = _plant()
    rx = GnssReceiverSim("bow", plant, BOW, "nmea", 10.0, GnssNoise(),
                         np.random.default_rng(4), heading="hdt")
    head = next(m for m in _decode(rx, 0.0) if isinstance(m, GnssHeading))
    assert head.source == "hdt"
    assert head.heading_rad == pytest.approx(math.radians(30.0), abs=math.radians(1.0))
    rx.heading_lost(1.0, at_s=0.0)
    assert not [m for m in _decode(rx, 0.5) if isinstance(m, GnssHeading)]


@pytest.mark.parametrize(("quality", "sigma"), [(FixQuality.RTK_FLOAT, 0.2),
                                                (FixQuality.SINGLE, 1.5)])
def test_noise_follows_the_fix_quality(quality: FixQuality, sigma: float) -> None:
    """Float and single fixes are reported with their quality and wander by about their σ."""
    plant = _plant()
    noise = GnssNoise(float_tau_s=0.0, single_tau_s=0.0)  # white, to measure σ quickly
    rx = GnssReceiverSim("bow", plant, BOW, "nmea", 10.0, noise, np.random.default_rng(5),
                         quality=quality)
    errs = _errors(plant, rx, 400)
    assert float(np.std(errs)) == pytest.approx(sigma, rel=0.15)
    fix = next(m for m in _decode(rx, plant.t_s) if isinstance(m, GnssPosition))
    assert fix.quality == quality


def test_outage_then_reconvergence_and_temporary_degrade() -> None:
    """An outage gives no fixes, then single, float, fixed; set_quality for a while reverts."""
    plant = _plant()
    rx = GnssReceiverSim("bow", plant, BOW, "nmea", 10.0, GnssNoise(), np.random.default_rng(6),
                         reacquire_single_s=1.0, reacquire_float_s=3.0)

    def quality(t: float) -> FixQuality | None:
        fixes = [m for m in _decode(rx, t) if isinstance(m, GnssPosition)]
        return fixes[0].quality if fixes else None

    rx.outage(2.0, at_s=10.0)
    assert [quality(t) for t in (9.9, 10.0, 11.9, 12.5, 13.5, 16.1)] == [
        FixQuality.RTK_FIXED, None, None, FixQuality.SINGLE, FixQuality.RTK_FLOAT,
        FixQuality.RTK_FIXED]
    rx.set_quality(FixQuality.DGPS, 2.0, at_s=20.0)
    assert [quality(t) for t in (20.5, 22.5)] == [FixQuality.DGPS, FixQuality.RTK_FIXED]
    rx.set_quality(FixQuality.RTK_FLOAT)
    assert quality(30.0) == FixQuality.RTK_FLOAT


def test_jump_is_one_bad_fix() -> None:
    """jump(dx, dy) moves exactly the next fix by (dx, dy); the one after is back."""
    plant = _plant()
    rx = GnssReceiverSim("bow", plant, BOW, "nmea", 10.0, GnssNoise(), np.random.default_rng(7))
    rx.jump(5.0, -3.0)
    errs = _errors(plant, rx, 2)
    assert errs[0] == pytest.approx((5.0, -3.0), abs=0.08)
    assert errs[1] == pytest.approx((0.0, 0.0), abs=0.08)


def test_clock_offset_shifts_fix_times() -> None:
    """clock_offset moves the reported UTC fix time (and back after its duration)."""
    plant = _plant()
    rx = GnssReceiverSim("bow", plant, BOW, "ubx", 10.0, GnssNoise(), np.random.default_rng(8))
    rx.clock_offset(2.5, 1.0, at_s=5.0)

    def fix_time(t: float) -> float | None:
        return next(m for m in _decode(rx, t) if isinstance(m, GnssPosition)).fix_time_s

    assert fix_time(5.0) == pytest.approx(43200.0 + 7.5, abs=1e-3)
    assert fix_time(6.0) == pytest.approx(43200.0 + 6.0, abs=1e-3)


def test_serve_emits_at_the_rate_with_latency() -> None:
    """Served on a pipe in virtual time: one epoch per 1/rate_hz, written latency_s after it."""

    async def main() -> list[tuple[float, float]]:
        plant = _plant()
        clock = SimClock()
        rx = GnssReceiverSim("bow", plant, BOW, "nmea", 5.0, GnssNoise(),
                             np.random.default_rng(9), clock=clock, latency_s=0.03)
        ours, theirs = memory_pipe()
        task = asyncio.ensure_future(rx.serve(theirs))
        decoder = GnssDecoder("bow")
        got: list[tuple[float, float]] = []
        loop = asyncio.get_running_loop()
        while len(got) < 5:
            data = await ours.read()
            got += [(loop.time(), m.fix_time_s or 0.0) for m in decoder.feed(data, loop.time())
                    if isinstance(m, GnssPosition)]
        await ours.aclose()
        await asyncio.wait_for(task, 1.0)  # the peer closed: serve returns
        return got

    got = run_virtual(main())
    assert [round(t, 6) for t, _ in got] == [0.03, 0.23, 0.43, 0.63, 0.83]
    assert [round(f - 43200.0, 6) for _, f in got] == [0.0, 0.2, 0.4, 0.6, 0.8]
