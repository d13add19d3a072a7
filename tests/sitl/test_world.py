"""The World on a MemoryHub: a fake daemon connects, the truth is recorded, faults fire on time."""

from __future__ import annotations

import asyncio
import dataclasses
import hashlib
import math
import time
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from autopilot.vtime import run_virtual
from drivers.gnss import GnssDecoder
from drivers.mavlink_target import target_from_mavlink
from drivers.messages import (
    ActuatorFeedback,
    ActuatorSetpoint,
    FixQuality,
    GnssHeading,
    GnssPosition,
)
from drivers.stm32 import Stm32Decoder, Stm32Encoder
from drivers.targets import TargetDecoder
from drivers.transport import MemoryHub
from sitl.evaluate import SERIES_KEYS
from sitl.metrics import METRIC_KEYS
from sitl.scenario import FaultSpec, Scenario, load_scenario
from sitl.world import TRUTH_KEYS, World

N_CMD_RPS = 12.0
RUDDER_CMD_RAD = math.radians(5.0)


class FakeDaemon:
    """The daemon's side of every device link, decoding with the daemon's own decoders."""

    def __init__(self, hub: MemoryHub, kind: str) -> None:
        self.hub = hub
        self.kind = kind
        self.fixes: dict[str, list[GnssPosition]] = {"bow": [], "stern": []}
        self.headings: list[GnssHeading] = []
        self.gnss_digest = hashlib.sha256()
        self.feedback: list[ActuatorFeedback] = []
        self.board_decoder = Stm32Decoder()
        self.targets: list[tuple[float, float, float]] = []
        """(t, lat, lon) of each target position report."""
        self.reconnect_bow_at: float | None = None
        self.tasks: list[asyncio.Task[None]] = []

    def start(self) -> None:
        """Open every link (as the daemon's ReconnectingLinks would)."""
        self.tasks = [asyncio.ensure_future(c) for c in (
            self._gnss("bow"), self._gnss("stern"), self._board(), self._target())]

    async def stop(self) -> None:
        """Close everything."""
        for task in self.tasks:
            task.cancel()
        await asyncio.gather(*self.tasks, return_exceptions=True)

    async def _gnss(self, name: str) -> None:
        loop = asyncio.get_running_loop()
        while True:
            stream = await self.hub.connect(f"gnss_{name}")
            decoder = GnssDecoder(name)
            while data := await stream.read():
                self.gnss_digest.update(data)
                for m in decoder.feed(data, loop.time()):
                    if isinstance(m, GnssPosition):
                        self.fixes[name].append(m)
                    elif isinstance(m, GnssHeading):
                        self.headings.append(m)
                if (name == "bow" and self.reconnect_bow_at is not None
                        and loop.time() >= self.reconnect_bow_at):
                    self.reconnect_bow_at = None
                    break
            await stream.aclose()
            await asyncio.sleep(0.5)  # the daemon's back-off

    async def _board(self) -> None:
        stream = await self.hub.connect("stm32")
        loop = asyncio.get_running_loop()

        async def rx() -> None:
            while data := await stream.read():
                self.feedback += [m for m in self.board_decoder.feed(data, loop.time())
                                  if isinstance(m, ActuatorFeedback)]

        reader = asyncio.ensure_future(rx())
        encoder = Stm32Encoder()
        try:
            while True:
                await stream.write(encoder.setpoint(
                    ActuatorSetpoint(loop.time(), N_CMD_RPS, RUDDER_CMD_RAD, True)))
                await asyncio.sleep(0.1)
        finally:
            reader.cancel()

    async def _target(self) -> None:
        stream = await self.hub.connect("target")
        loop = asyncio.get_running_loop()
        parser = mavlink2.MAVLink(None)
        decoder = TargetDecoder()
        while data := await stream.read():
            t = loop.time()
            if self.kind == "mavlink":
                obs = [target_from_mavlink(m, t) for m in parser.parse_buffer(data) or []
                       if m.get_type() == "GLOBAL_POSITION_INT"]
            else:
                obs = decoder.feed(data, t)
            self.targets += [(t, o.lat_deg, o.lon_deg) for o in obs if o.lat_deg is not None
                             and o.lon_deg is not None]


def _run(scenario: Scenario, duration_s: float, *, reconnect_bow_at: float | None = None,
         **world_kw: object) -> tuple[World, FakeDaemon, float]:
    """A World and a FakeDaemon for ``duration_s`` of virtual time; also the wall time."""

    async def main() -> tuple[World, FakeDaemon]:
        hub = MemoryHub()
        world = World(scenario, hub=hub, duration_s=duration_s, **world_kw)  # type: ignore[arg-type]
        daemon = FakeDaemon(hub, scenario.target_source.kind)
        daemon.reconnect_bow_at = reconnect_bow_at
        daemon.start()
        await world.run(duration_s)
        await daemon.stop()
        return world, daemon

    wall0 = time.perf_counter()
    world, daemon = run_virtual(main())
    return world, daemon, time.perf_counter() - wall0


def test_a_minute_on_a_memory_hub_runs_fast_and_records_the_truth() -> None:
    """60 s of paper-sine in well under the wall time; every link flows; truth arrays full."""
    sc = load_scenario("paper-sine")
    world, daemon, wall = _run(sc, 60.0, reconnect_bow_at=20.0, gnss_protocol="auto",
                               heading_source="relposned")
    assert wall < 15.0
    series = world.series()
    assert set(series) == set(SERIES_KEYS)
    n_rows = round(60.0 / sc.dt_s) + 1
    assert world.rows == n_rows and all(len(v) == n_rows for v in series.values())
    for key in (*TRUTH_KEYS, "range_m", "d_opt_m", "beta_rad", "in_zone"):
        assert np.all(np.isfinite(series[key])), key
    assert np.allclose(np.diff(series["t_s"]), sc.dt_s)
    # The board follows the fake daemon's setpoint; the plant turns on it.
    assert series["n_cmd_rps"][-1] == pytest.approx(N_CMD_RPS)
    assert series["delta_rad"][-1] == pytest.approx(RUDDER_CMD_RAD, abs=1e-6)
    assert series["n_rps"][-1] == pytest.approx(N_CMD_RPS, abs=1e-6)
    assert abs(series["psi_rad"][-1] - series["psi_rad"][0]) > math.radians(30.0)
    # 10 Hz fixes from both antennas, the bow's with a gap for its reconnect.
    bow_t = np.array([f.t for f in daemon.fixes["bow"]])
    assert len(daemon.fixes["stern"]) == pytest.approx(600, abs=2)
    assert 580 <= len(bow_t) < 600 and bow_t[-1] > 59.0
    assert world.connections["gnss_bow"] == 2 and world.connections["stm32"] == 1
    assert all(f.quality == FixQuality.RTK_FIXED for f in daemon.fixes["bow"])
    assert len(daemon.headings) >= 580  # NAV-RELPOSNED from the rover (bow)
    # The plant's truth and the decoded bow fix agree (RTK σ 2 cm, 0.8 m lever arm).
    last = daemon.fixes["bow"][-1]
    n, e, _ = world.plant.from_geodetic(last.lat_deg, last.lon_deg, last.alt_m)
    x, y, _, _ = world.plant.antenna_ned((0.8, 0.0), last.t - world.gnss["bow"].latency_s)
    assert math.hypot(n - x, e - y) < 0.12
    assert len(daemon.feedback) == pytest.approx(600, abs=2)
    assert len(daemon.targets) == pytest.approx(300, abs=2)  # MAVLink at 5 Hz
    metrics = world.metrics()
    assert tuple(metrics) == METRIC_KEYS and metrics["sim_s"] == pytest.approx(60.0)
    assert world.result().series["t_s"][-1] == pytest.approx(60.0)


def _with_faults(tmp_path: Path, blocks: str) -> Scenario:
    """paper-sine with the given [[faults]] TOML appended, loaded from a file."""
    text = (resources.files("sitl") / "scenarios" / "paper-sine.toml").read_text()
    path = tmp_path / "faulty.toml"
    path.write_text(text + "\n" + blocks)
    return load_scenario(path)


SCENARIO_FAULTS = """
[[faults]]
time_s = 10.0
kind = "gnss_outage"
duration_s = 3.0
params = { antenna = "bow" }

[[faults]]
time_s = 20.0
kind = "target_outage"
duration_s = 5.0

[[faults]]
time_s = 30.0
kind = "actuator_link_loss"
duration_s = 2.0

[[faults]]
time_s = 40.0
kind = "rudder_stuck"
duration_s = 5.0
params = { angle_deg = 10.0 }

[[faults]]
time_s = 50.0
kind = "gnss_degraded"
duration_s = 4.0
params = { quality = "single" }

[[faults]]
time_s = 60.0
kind = "propeller_loss"
duration_s = 5.0

[[faults]]
time_s = 70.0
kind = "gcs_link_loss"
duration_s = 5.0
"""


def test_scenario_faults_fire_at_their_times(tmp_path: Path) -> None:
    """A scenario file's [[faults]] act on the devices at their virtual times, then end."""
    sc = _with_faults(tmp_path, SCENARIO_FAULTS)
    world, daemon, _ = _run(sc, 80.0)
    log = [(e.t_s, e.kind, e.devices) for e in world.fault_log]
    assert log == [
        (10.0, "gnss_antenna_lost", ("gnss_bow",)),
        (20.0, "target_silent", ("target",)),
        (30.0, "actuator_link_lost", ("stm32",)),
        (40.0, "rudder_stuck", ("stm32",)),
        (50.0, "gnss_degrade", ("gnss_bow", "gnss_stern")),
        (60.0, "prop_dead", ("stm32",)),
        (70.0, "gcs_silent", ()),
    ]
    bow = [(f.t, f.quality) for f in daemon.fixes["bow"]]
    stern_t = [f.t for f in daemon.fixes["stern"]]
    assert not [t for t, _ in bow if 10.1 < t < 13.0]
    assert [t for t in stern_t if 10.1 < t < 13.0]  # the stern antenna is unaffected
    after = [q for t, q in bow if 13.0 < t < 14.0]
    assert after and all(q == FixQuality.SINGLE for q in after)  # re-converging
    assert not [t for t, _, _ in daemon.targets if 20.1 < t < 25.0]
    assert [t for t, _, _ in daemon.targets if 25.0 <= t < 26.0]
    assert not [fb for fb in daemon.feedback if 30.1 < fb.t < 32.0]
    assert world.board.watchdog_trips >= 1
    assert [fb for fb in daemon.feedback if 32.0 < fb.t < 33.0 and fb.armed]
    s = world.series()
    stuck = (s["t_s"] > 40.1) & (s["t_s"] < 45.0)
    assert np.allclose(np.degrees(s["delta_rad"][stuck]), 10.0)
    assert s["delta_rad"][s["t_s"] > 46.0][0] == pytest.approx(RUDDER_CMD_RAD, abs=1e-6)
    degraded = [q for t, q in bow if 50.1 < t < 54.0]
    assert degraded and all(q == FixQuality.SINGLE for q in degraded)
    dead = (s["t_s"] > 61.0) & (s["t_s"] < 65.0)
    assert np.allclose(s["n_rps"][dead], 0.0)
    assert s["n_cmd_rps"][dead] == pytest.approx(N_CMD_RPS)  # the board still has the order
    assert s["n_rps"][-1] == pytest.approx(N_CMD_RPS)


def test_the_other_fault_kinds() -> None:
    """clock_jump, gnss_jump, actuator_corrupt, target_jump and recorded-only kinds."""
    sc = load_scenario("paper-sine")
    sc = dataclasses.replace(sc, faults=(
        FaultSpec(5.0, "clock_jump", 2.0, (("offset_s", 3.0), ("antenna", "stern"))),
        FaultSpec(10.0, "gnss_jump", 1.0, (("dx_m", 4.0), ("dy_m", -3.0))),
        FaultSpec(15.0, "actuator_corrupt", 5.0, (("p", 0.5),)),
        FaultSpec(25.0, "target_jump", 1.0, (("dx_m", 20.0),)),
        FaultSpec(27.0, "controller_fault", 1.0),
        FaultSpec(28.0, "gnss_both_lost", 1.0),
    ))
    world, daemon, _ = _run(sc, 30.0)
    assert [(e.t_s, e.kind) for e in world.fault_log] == [
        (5.0, "clock_jump"), (10.0, "gnss_jump"), (15.0, "actuator_corrupt"),
        (25.0, "target_jump"), (27.0, "controller_fault"), (28.0, "gnss_both_lost")]
    stern = {round(f.t - 0.05, 3): f.fix_time_s for f in daemon.fixes["stern"]}
    assert stern[5.5] == pytest.approx(43200.0 + 8.5)
    assert stern[7.5] == pytest.approx(43200.0 + 7.5)
    plant = world.plant
    offsets = []
    for f in daemon.fixes["bow"]:
        if 9.0 < f.t < 11.5:
            n, e, _ = plant.from_geodetic(f.lat_deg, f.lon_deg, f.alt_m)
            k = round((f.t - 0.05) / sc.dt_s)
            x = world.series()["x_m"][k] + 0.8 * math.cos(world.series()["psi_rad"][k])
            y = world.series()["y_m"][k] + 0.8 * math.sin(world.series()["psi_rad"][k])
            offsets.append((round(f.t, 3), n - x, e - y))
    jumped = [o for o in offsets if math.hypot(o[1], o[2]) > 1.0]
    assert len(jumped) == 1 and jumped[0][1:] == pytest.approx((4.0, -3.0), abs=0.1)
    assert world.board.frames_corrupted > 10
    assert daemon.board_decoder.bad_checksum + daemon.board_decoder.bad_frames > 10
    traj = world.trajectory
    target_off = [math.hypot(*_ne(plant, lat, lon, traj.state(t))) for t, lat, lon in
                  daemon.targets if 24.0 < t < 27.0]
    assert sum(d > 10.0 for d in target_off) == 1
    assert not [f for f in daemon.fixes["stern"] if 28.1 < f.t < 29.0]


def _ne(plant: object, lat: float, lon: float, truth: object) -> tuple[float, float]:
    n, e, _ = plant.from_geodetic(lat, lon)  # type: ignore[attr-defined]
    return n - truth.x_m, e - truth.y_m  # type: ignore[attr-defined]


def test_same_seed_same_bytes() -> None:
    """Two runs with the same seed send the same GNSS bytes; another seed sends other bytes."""
    sc = load_scenario("paper-sine")
    digests = [_run(sc, 5.0, seed=seed)[1].gnss_digest.hexdigest() for seed in (3, 3, 4)]
    assert digests[0] == digests[1] != digests[2]


def test_bad_faults_and_options_are_refused() -> None:
    """An unknown fault kind or parameter, or a bad option, is a ValueError naming it."""
    sc = load_scenario("paper-sine")
    for fault, match in ((FaultSpec(1.0, "meteor", 1.0), "meteor"),
                         (FaultSpec(1.0, "gnss_degrade", 1.0, (("quality", "great"),)),
                          "quality"),
                         (FaultSpec(1.0, "gnss_outage", 1.0, (("antenna", "mast"),)),
                          "antenna")):
        with pytest.raises(ValueError, match=match):
            World(dataclasses.replace(sc, faults=(fault,)))
    with pytest.raises(ValueError, match="heading_source"):
        World(sc, heading_source="compass")
    with pytest.raises(ValueError, match="protocol"):
        World(sc, gnss_protocol="rtcm")
    with pytest.raises(ValueError, match="NAV-RELPOSNED"):
        World(sc, gnss_protocol="nmea", heading_source="relposned")
