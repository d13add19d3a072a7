"""The world outside the daemon: plant, GNSS receivers, STM32 board, target, faults, truth.

`World(scenario, ...)` builds the truth `Plant` (the scenario's perturbed plant vessel, wind,
current, start state), two `GnssReceiverSim` (bow and stern antennas at the daemon's antenna
offsets), the `Stm32BoardSim` driving the plant's actuators, and the `TargetSim` on the
scenario's track and source. ``await world.run(duration_s)`` steps the plant at the
scenario's ``dt_s`` (the board's actuator dynamics first, then RK4), fires the scenario's
``[[faults]]`` at their sim times, serves every device in one TaskGroup, and records the
truth into preallocated arrays (``sitl.evaluate.SERIES_KEYS``), so `metrics()` gives the
same numbers `sitl run` would (sitl/metrics.py).

Devices are served through ``accept(name)``: with a `MemoryHub` that is ``hub.accept``, so
the daemon opens ``memory:gnss_bow``, ``memory:gnss_stern``, ``memory:stm32``,
``memory:target`` (names can be changed); each device is re-accepted whenever the daemon
closes and reopens its link. `sitl serve` passes an ``accept`` that hands out pty streams.

Every random draw comes from one ``numpy.random.SeedSequence(seed)``, spawned per device,
and all times are ``loop.time()`` based (`SimClock`), so in a virtual-time loop the same
seed (and the same daemon) gives the same run.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from drivers.messages import FixQuality
from drivers.transport import ByteStream, MemoryHub
from mpc.integrate import check_step
from sitl.devices.board import Stm32BoardSim
from sitl.devices.clock import SimClock
from sitl.devices.gnss import PROTOCOLS, GnssNoise, GnssReceiverSim
from sitl.devices.target import DEFAULT_MMSI, DEFAULT_SYSTEM_ID, TargetSim
from sitl.evaluate import SERIES_KEYS, RunResult, add_geometry
from sitl.metrics import compute_metrics
from sitl.plant import Plant
from sitl.scenario import GNSS_LATENCY_S, FaultSpec, Scenario
from sitl.target import TargetTrajectory

__all__ = [
    "DEVICE_NAMES",
    "FAULT_ALIASES",
    "FAULT_KINDS",
    "HELD_KEYS",
    "TRUTH_KEYS",
    "Acceptor",
    "FaultEvent",
    "World",
]

DEVICE_NAMES = ("gnss_bow", "gnss_stern", "stm32", "target")
"""The endpoints the devices accept on (``memory:NAME`` for the daemon, pty names in serve)."""

FAULT_KINDS = (
    "gnss_antenna_lost",
    "gnss_both_lost",
    "gnss_degrade",
    "gnss_jump",
    "gnss_offset",
    "heading_loss",
    "clock_jump",
    "target_silent",
    "target_jump",
    "actuator_link_lost",
    "actuator_corrupt",
    "rudder_stuck",
    "prop_dead",
    "gcs_silent",
    "controller_fault",
)
"""Fault kinds the World acts on (docs/sitl.md gives their parameters)."""

FAULT_ALIASES = {
    "gnss_outage": "gnss_antenna_lost",
    "gnss_degraded": "gnss_degrade",
    "target_outage": "target_silent",
    "propeller_loss": "prop_dead",
    "actuator_link_loss": "actuator_link_lost",
    "gcs_link_loss": "gcs_silent",
    "controller_overrun": "controller_fault",
}
"""The names sitl.scenario.FAULT_KINDS validates, mapped to the World's kinds."""

TRUTH_KEYS = ("t_s", "x_m", "y_m", "psi_rad", "u_mps", "v_mps", "r_rad_s", "n_rps",
              "delta_rad", "n_cmd_rps", "delta_cmd_rad", "tgt_x_m", "tgt_y_m",
              "tgt_course_rad", "tgt_speed_mps", "shaft_power_w")
"""Columns the World fills itself; geometry (range, d_opt, β, in_zone) is added after a run."""
HELD_KEYS = ("est_x_m", "est_y_m", "est_course_rad", "est_speed_mps", "psi_h_rad", "u_h_mps")
"""Columns the daemon side may fill with `World.hold` (held until changed; NaN otherwise)."""

_QUALITY_NAMES = {"none": FixQuality.NONE, "single": FixQuality.SINGLE,
                  "dgps": FixQuality.DGPS, "float": FixQuality.RTK_FLOAT,
                  "fixed": FixQuality.RTK_FIXED}
_ANTENNAS = ("bow", "stern", "both")
_HEADING_SOURCES = ("baseline", "hdt", "relposned")
TRAJECTORY_MARGIN_S = 60.0
"""The target's track is built this far past the run, so reports near the end stay on it."""

Acceptor = Callable[[str], Awaitable[ByteStream]]
"""``await accept(name)``: the next connection to the device endpoint ``name``."""


@dataclass(frozen=True, slots=True)
class FaultEvent:
    """A fault as the World applied it."""

    t_s: float
    kind: str
    """The World's kind (after aliasing)."""
    duration_s: float
    params: dict[str, Any] = field(default_factory=dict)
    devices: tuple[str, ...] = ()
    """Device names acted on; empty for recorded-only kinds (gcs_silent, controller_fault)."""
    scheduled_kind: str = ""
    """The kind as written in the scenario."""


class World:
    """Plant, devices and fault schedule of one scenario, served to a daemon."""

    def __init__(
        self, scenario: Scenario, *, seed: int | None = None, hub: MemoryHub | None = None,
        accept: Acceptor | None = None,
        antenna_bow_xy_m: tuple[float, float] = (0.8, 0.0),
        antenna_stern_xy_m: tuple[float, float] = (-0.8, 0.0),
        names: Mapping[str, str] | None = None,
        gnss_protocol: str | Mapping[str, str] = "nmea", heading_source: str = "baseline",
        heading_receiver: str = "bow", origin: tuple[float, float, float] | None = None,
        speed: float = 1.0, gnss_latency_s: float = GNSS_LATENCY_S, mmsi: int = DEFAULT_MMSI,
        target_name: str = "TARGET", target_system_id: int = DEFAULT_SYSTEM_ID,
        duration_s: float | None = None,
    ) -> None:
        """Build the plant and devices; ``hub`` or ``accept`` (not both) serves them."""
        if hub is not None and accept is not None:
            raise ValueError("World: give hub or accept, not both")
        if heading_source not in _HEADING_SOURCES:
            raise ValueError(f"World: heading_source must be one of {_HEADING_SOURCES}")
        if heading_receiver not in ("bow", "stern"):
            raise ValueError("World: heading_receiver must be 'bow' or 'stern'")
        self.scenario = scenario
        self.seed = scenario.seed if seed is None else int(seed)
        self.duration_s = float(scenario.duration_s if duration_s is None else duration_s)
        self.names = {k: k for k in DEVICE_NAMES}
        for key, value in (names or {}).items():
            if key not in self.names:
                raise ValueError(f"World: unknown device {key!r} (known: {DEVICE_NAMES})")
            self.names[key] = value
        self._accept: Acceptor | None = hub.accept if hub is not None else accept
        self.clock = SimClock(speed)
        self.heading_source = heading_source
        self.heading_receiver = heading_receiver

        self.trajectory = TargetTrajectory(scenario.target,
                                           self.duration_s + TRAJECTORY_MARGIN_S)
        self.plant = Plant.from_scenario(scenario, self.trajectory, origin=origin)
        check_step(self.plant.vessel, scenario.dt_s)
        rng_bow, rng_stern, rng_board, rng_target = (
            np.random.Generator(np.random.PCG64(s))
            for s in np.random.SeedSequence(self.seed).spawn(4))
        protocols = self._protocols(gnss_protocol)
        noise = GnssNoise.from_spec(scenario.gnss)
        offsets = {"bow": antenna_bow_xy_m, "stern": antenna_stern_xy_m}
        rngs = {"bow": rng_bow, "stern": rng_stern}
        base = "stern" if heading_receiver == "bow" else "bow"
        self.gnss: dict[str, GnssReceiverSim] = {}
        for rx in (base, heading_receiver):  # the moving base first: the rover refers to it
            is_heading = rx == heading_receiver and heading_source != "baseline"
            self.gnss[rx] = GnssReceiverSim(
                rx, self.plant, offsets[rx], protocols[rx], scenario.gnss.rate_hz, noise,
                rngs[rx], clock=self.clock, latency_s=gnss_latency_s,
                heading=heading_source if is_heading else None,
                moving_base=self.gnss.get(base) if is_heading else None)
        self.gnss = {rx: self.gnss[rx] for rx in ("bow", "stern")}
        self.board = Stm32BoardSim(self.plant, self.plant.vessel, rng_board, clock=self.clock)
        self.target = TargetSim(scenario.target_source, self.trajectory, self.plant,
                                rng_target, clock=self.clock, mmsi=mmsi, name=target_name,
                                system_id=target_system_id)
        self.devices: dict[str, Any] = {"gnss_bow": self.gnss["bow"],
                                        "gnss_stern": self.gnss["stern"],
                                        "stm32": self.board, "target": self.target}
        for i, fault in enumerate(scenario.faults):
            _check_fault(fault, f"scenario {scenario.source}: [[faults]][{i}]")
        self.fault_log: list[FaultEvent] = []
        """Faults applied so far, in order."""
        self.connections = dict.fromkeys(DEVICE_NAMES, 0)
        """Streams accepted per device (the daemon's reconnects included)."""
        self.rows = 0
        """Rows of the truth series recorded."""
        self.wall_s = 0.0
        """Wall time of the last run (perf_counter; measured, never used)."""
        self._cols: dict[str, NDArray[np.float64]] = {k: np.full(0, np.nan)
                                                      for k in SERIES_KEYS}
        self._held = dict.fromkeys(HELD_KEYS, math.nan)

    def _protocols(self, gnss_protocol: str | Mapping[str, str]) -> dict[str, str]:
        """The protocol of each receiver, checked."""
        if isinstance(gnss_protocol, str):
            out = {"bow": gnss_protocol, "stern": gnss_protocol}
        else:
            out = {"bow": gnss_protocol.get("bow", "nmea"),
                   "stern": gnss_protocol.get("stern", "nmea")}
        for rx, proto in out.items():
            if proto not in PROTOCOLS:
                raise ValueError(f"World: gnss protocol of {rx} must be one of {PROTOCOLS}")
        return out

    # ---- running -------------------------------------------------------------------------

    async def run(self, duration_s: float | None = None) -> None:
        """Run the world for ``duration_s`` of sim time (default: the scenario's)."""
        duration = self.duration_s if duration_s is None else float(duration_s)
        if not 0.0 < duration <= self.duration_s + 1e-9:
            raise ValueError(f"World.run: duration_s must be in (0, {self.duration_s:g}]")
        dt = self.scenario.dt_s
        n_steps = round(duration / dt)
        self._cols = {k: np.full(n_steps + 1, np.nan) for k in SERIES_KEYS}
        self.rows = 0
        wall0 = time.perf_counter()
        self.clock.start()
        try:
            async with asyncio.TaskGroup() as tg:
                helpers = [tg.create_task(self._fault_schedule(duration), name="sitl-faults")]
                if self._accept is not None:
                    helpers += [tg.create_task(self._serve(key), name=f"sitl-{key}")
                                for key in DEVICE_NAMES]
                await self._plant_loop(n_steps, dt)
                for task in helpers:
                    task.cancel()
        finally:
            self.wall_s = time.perf_counter() - wall0
            self._finish()

    async def _plant_loop(self, n_steps: int, dt: float) -> None:
        """Row k at t = k·dt: record, then actuators (board) and RK4 over the step."""
        for k in range(n_steps + 1):
            t = k * dt
            await self.clock.sleep_until(t)
            self._record(k, t)
            if k == n_steps:
                break
            self.board.step(dt, t)
            self.plant.step(dt)
            self.plant.t_s = (k + 1) * dt  # exact grid time, no summed rounding

    async def _serve(self, key: str) -> None:
        """Accept the daemon's connections to one device, one after another, forever."""
        assert self._accept is not None
        device = self.devices[key]
        while True:
            stream = await self._accept(self.names[key])
            self.connections[key] += 1
            try:
                await device.serve(stream)
            finally:
                await stream.aclose()

    async def _fault_schedule(self, duration_s: float) -> None:
        """Apply each of the scenario's faults at its time."""
        for fault in sorted(self.scenario.faults, key=lambda f: f.time_s):
            if fault.time_s > duration_s:
                return
            await self.clock.sleep_until(fault.time_s)
            self.apply_fault(fault, fault.time_s)

    # ---- faults --------------------------------------------------------------------------

    def _receivers(self, params: Mapping[str, Any], default: str) -> list[GnssReceiverSim]:
        """The receivers a fault's ``antenna`` parameter names (bow, stern or both)."""
        which = str(params.get("antenna", default))
        return list(self.gnss.values()) if which == "both" else [self.gnss[which]]

    def apply_fault(self, fault: FaultSpec, t_s: float | None = None) -> FaultEvent:
        """Act on one fault now (or as if at ``t_s``) and log it."""
        _check_fault(fault, f"fault {fault.kind!r}")
        t = self.clock.now() if t_s is None else t_s
        kind = FAULT_ALIASES.get(fault.kind, fault.kind)
        p = dict(fault.params)
        d = fault.duration_s
        devices: list[str] = []
        if kind in ("gnss_antenna_lost", "gnss_both_lost"):
            if kind == "gnss_both_lost":
                rxs = list(self.gnss.values())
            else:
                rxs = self._receivers(p, "both" if fault.kind == "gnss_outage" else "bow")
            for rx in rxs:
                rx.outage(d, at_s=t)
        elif kind == "gnss_degrade":
            rxs = self._receivers(p, "both")
            for rx in rxs:
                rx.set_quality(_QUALITY_NAMES[str(p.get("quality", "float"))], d, at_s=t)
        elif kind == "gnss_jump":
            rxs = self._receivers(p, "bow")
            for rx in rxs:
                rx.jump(float(p.get("dx_m", 5.0)), float(p.get("dy_m", 0.0)))
        elif kind == "gnss_offset":
            rxs = self._receivers(p, "bow")
            for rx in rxs:
                rx.offset(float(p.get("dx_m", 50.0)), float(p.get("dy_m", 0.0)), d, at_s=t)
        elif kind == "heading_loss":
            if self.heading_source == "baseline":  # no receiver heading: lose the baseline
                rxs = [self.gnss["stern" if self.heading_receiver == "bow" else "bow"]]
                rxs[0].outage(d, at_s=t)
            else:
                rxs = [self.gnss[self.heading_receiver]]
                rxs[0].heading_lost(d, at_s=t)
        elif kind == "clock_jump":
            rxs = self._receivers(p, "both")
            for rx in rxs:
                rx.clock_offset(float(p.get("offset_s", 1.0)), d, at_s=t)
        else:
            rxs = []
        devices += [f"gnss_{rx.name}" for rx in rxs]
        if kind == "target_silent":
            self.target.silent(d, at_s=t)
            devices.append("target")
        elif kind == "target_jump":
            self.target.jump(float(p.get("dx_m", 20.0)), float(p.get("dy_m", 0.0)))
            devices.append("target")
        elif kind == "actuator_link_lost":
            self.board.link_silent(d, at_s=t)
            devices.append("stm32")
        elif kind == "actuator_corrupt":
            self.board.corrupt_rate(float(p.get("p", 0.2)), d, at_s=t)
            devices.append("stm32")
        elif kind == "rudder_stuck":
            angle = p.get("angle_deg")
            self.board.rudder_stuck(None if angle is None else math.radians(float(angle)), d,
                                    at_s=t)
            devices.append("stm32")
        elif kind == "prop_dead":
            self.board.prop_dead(d, at_s=t)
            devices.append("stm32")
        event = FaultEvent(t, kind, d, p, tuple(devices), fault.kind)
        self.fault_log.append(event)
        return event

    # ---- truth ---------------------------------------------------------------------------

    def hold(self, **values: float) -> None:
        """Set held columns (HELD_KEYS: estimates, desired heading/speed) from now on."""
        for key, value in values.items():
            if key not in self._held:
                raise KeyError(f"World.hold: {key!r} is not one of {HELD_KEYS}")
            self._held[key] = float(value)

    def _record(self, k: int, t: float) -> None:
        """Write row k: own-ship truth, actual and commanded actuators, shaft power."""
        cols = self._cols
        u, v, r, x, y, psi = self.plant.state.tolist()
        cmd_n, cmd_d = self.board.command_at(t)
        cols["t_s"][k] = t
        cols["u_mps"][k], cols["v_mps"][k], cols["r_rad_s"][k] = u, v, r
        cols["x_m"][k], cols["y_m"][k], cols["psi_rad"][k] = x, y, psi
        cols["n_rps"][k], cols["delta_rad"][k] = self.plant.n_rps, self.plant.delta_rad
        cols["n_cmd_rps"][k], cols["delta_cmd_rad"][k] = cmd_n, cmd_d
        cols["shaft_power_w"][k] = self.plant.shaft_power_w()
        for key, value in self._held.items():
            cols[key][k] = value
        self.rows = k + 1

    def _finish(self) -> None:
        """Fill the target's truth and the geometry for the rows recorded."""
        series = self.series()
        if not self.rows:
            return
        x, y, c, s, _, _ = self.trajectory.states(series["t_s"])
        series["tgt_x_m"][:], series["tgt_y_m"][:] = x, y
        series["tgt_course_rad"][:], series["tgt_speed_mps"][:] = c, s
        add_geometry(series, self.scenario)

    def series(self) -> dict[str, NDArray[np.float64]]:
        """The recorded rows of every column (SERIES_KEYS), as views of the arrays."""
        return {k: v[: self.rows] for k, v in self._cols.items()}

    def metrics(self, *, step_ms: Any = (), held_steps: int = 0,
                wall_s: float | None = None) -> dict[str, Any]:
        """The evaluator's metrics of the recorded truth (sitl.metrics.compute_metrics)."""
        return compute_metrics(self.series(), self.scenario.zone, step_ms=step_ms,
                               wall_s=self.wall_s if wall_s is None else wall_s,
                               held_steps=held_steps)

    def result(self, controller: str = "daemon", *, step_ms: Any = (), held_steps: int = 0,
               notes: list[str] | None = None) -> RunResult:
        """A RunResult of the recorded run (for sitl.plots.write_run_folder)."""
        steps = np.asarray(step_ms, dtype=float)
        return RunResult(self.scenario, controller, self.seed, self.series(),
                         self.metrics(step_ms=steps, held_steps=held_steps), steps,
                         held_steps, list(notes or []))


def _check_fault(fault: FaultSpec, where: str) -> None:
    """Raise ValueError (naming ``where``) for a kind or parameter the World cannot act on."""
    kind = FAULT_ALIASES.get(fault.kind, fault.kind)
    if kind not in FAULT_KINDS:
        raise ValueError(f"{where}: unknown fault kind {fault.kind!r}")
    p = dict(fault.params)
    antenna = p.get("antenna")
    if antenna is not None and antenna not in _ANTENNAS:
        raise ValueError(f"{where}: params.antenna must be one of {_ANTENNAS}, got {antenna!r}")
    quality = p.get("quality")
    if quality is not None and quality not in _QUALITY_NAMES:
        raise ValueError(f"{where}: params.quality must be one of {tuple(_QUALITY_NAMES)}, "
                         f"got {quality!r}")
    for key in ("dx_m", "dy_m", "offset_s", "p", "angle_deg"):
        value = p.get(key)
        if value is not None and (isinstance(value, bool | str)
                                  or not math.isfinite(float(value))):
            raise ValueError(f"{where}: params.{key} must be a number, got {value!r}")
    if kind == "actuator_corrupt" and not 0.0 <= float(p.get("p", 0.2)) <= 1.0:
        raise ValueError(f"{where}: params.p must be in [0, 1]")
