"""The target vessel, reported over the scenario's source: AIS, radar (ARPA) or MAVLink.

`TargetSim` takes the target's truth from `sitl.target.TargetTrajectory` and its noisy
fixes from `sitl.target.TargetSensor.observe` (the evaluator's own noise model: cartesian
for AIS and MAVLink, polar about own ship for radar), and encodes them as the real source
does, at the scenario's ``rate_hz`` (AIS: on a Class A transponder's speed-dependent schedule,
sitl.target.ais_class_a_interval_s, unless the scenario says ``schedule = "fixed"``):

- ``ais``: ``!AIVDM`` type 1 position reports (MMSI, lat/lon, SOG, COG, heading, UTC
  second), and type 5 static data with the name at the first report and every
  ``static_period_s`` (6 min, as a Class A transponder);
- ``radar``: ``$RATTM`` (target number, range and true bearing from own ship, the target's
  true speed and course) and ``$RATLL`` (the fix as lat/lon);
- ``mavlink``: MAVLink 2 GLOBAL_POSITION_INT from the target's own system id (2 by
  default; pymavlink's ``dialects.v20.common.MAVLink``), and a HEARTBEAT at 1 Hz, for the
  daemon's ground-station link.

Fault hooks: `silent` (no reports for a while) and `jump` (the next fix off by dx, dy).
"""

from __future__ import annotations

import datetime as dt
import math
from typing import Any

import numpy as np

from drivers.radar import encode_tll, encode_ttm
from drivers.transport import ByteStream
from sitl.devices.clock import DEFAULT_UTC_START, SimClock, serve_until_closed
from sitl.plant import Plant
from sitl.scenario import TARGET_SOURCE_KINDS, TargetSourceSpec
from sitl.target import TargetFix, TargetSensor, TargetTrajectory

__all__ = ["DEFAULT_MMSI", "DEFAULT_SYSTEM_ID", "TargetSim"]

DEFAULT_MMSI = 235000001
"""MMSI of the target when the caller gives none (a UK-flag ship station number)."""
DEFAULT_SYSTEM_ID = 2
"""MAVLink system id of a cooperating target vehicle."""
STATIC_PERIOD_S = 360.0
"""AIS Class A static and voyage data (type 5) interval."""
MAVLINK_HEARTBEAT_PERIOD_S = 1.0


class TargetSim:
    """The target vessel as its AIS transponder, an ARPA radar, or its own MAVLink link."""

    def __init__(self, spec: TargetSourceSpec, trajectory: TargetTrajectory, plant: Plant,
                 rng: np.random.Generator | None = None, *, clock: SimClock | None = None,
                 mmsi: int = DEFAULT_MMSI, name: str = "TARGET",
                 system_id: int = DEFAULT_SYSTEM_ID, component_id: int = 1,
                 radar_number: int = 1, static_period_s: float = STATIC_PERIOD_S,
                 utc_start: dt.datetime = DEFAULT_UTC_START) -> None:
        """Report ``trajectory``'s target over ``spec.kind``; radar ranges are from ``plant``."""
        if spec.kind not in TARGET_SOURCE_KINDS:
            raise ValueError(f"TargetSim: kind must be one of {TARGET_SOURCE_KINDS}")
        self.spec = spec
        self.kind = spec.kind
        self.trajectory = trajectory
        self.plant = plant
        self.rng = rng or np.random.default_rng(0)
        self.sensor = TargetSensor(spec, trajectory, self.rng)
        self.clock = clock or SimClock()
        self.mmsi = mmsi
        self.name = name
        self.radar_number = radar_number
        self.static_period_s = static_period_s
        self.utc_start = utc_start
        self._mav_ids = (system_id, component_id)
        self._mav: Any = None
        self._silent_until = -math.inf
        self._pending_jump: tuple[float, float] | None = None
        self._next_static_t = -math.inf
        self.reports = 0
        self.bytes_sent = 0
        self.connections = 0

    @property
    def period_s(self) -> float:
        """Nominal time between reports (sitl.target.TargetSensor.period_s)."""
        return self.sensor.period_s

    # ---- fault hooks ---------------------------------------------------------------------

    def silent(self, duration_s: float, *, at_s: float | None = None) -> None:
        """Send nothing for ``duration_s``."""
        now = self.clock.now() if at_s is None else at_s
        self._silent_until = max(self._silent_until, now + duration_s)

    def jump(self, dx_m: float, dy_m: float) -> None:
        """The next fix is off by (dx, dy) m north/east (one bad fix)."""
        self._pending_jump = (float(dx_m), float(dy_m))

    def silent_at(self, t_s: float) -> bool:
        """Whether the target is silent at ``t_s``."""
        return t_s < self._silent_until

    # ---- reports -------------------------------------------------------------------------

    def fix(self, t_s: float) -> TargetFix:
        """The sensor's fix of the target at ``t_s`` (noise and any pending jump applied)."""
        own = self.plant.state_at(t_s)
        fix = self.sensor.observe(t_s, own[3], own[4])
        if self._pending_jump is not None:
            dx, dy = self._pending_jump
            self._pending_jump = None
            fix = TargetFix(fix.t_s, fix.x_m + dx, fix.y_m + dy, fix.vel_n_mps, fix.vel_e_mps)
        return fix

    def _motion(self, t_s: float, fix: TargetFix) -> tuple[float, float]:
        """Speed and course as reported: the fix's velocity if the source gives one, else truth."""
        if fix.vel_n_mps is not None and fix.vel_e_mps is not None:
            return math.hypot(fix.vel_n_mps, fix.vel_e_mps), math.atan2(fix.vel_e_mps,
                                                                        fix.vel_n_mps)
        truth = self.trajectory.state(t_s)
        return truth.speed_mps, truth.course_rad

    def report(self, t_s: float) -> bytes:
        """The bytes of one report at ``t_s`` in the source's protocol."""
        self.reports += 1
        fix = self.fix(t_s)
        sog, cog = self._motion(t_s, fix)
        truth = self.trajectory.state(t_s)
        lat, lon, _ = self.plant.to_geodetic(fix.x_m, fix.y_m)
        if self.kind == "ais":
            return self._ais(t_s, lat, lon, sog, cog, truth.course_rad)
        if self.kind == "radar":
            return self._radar(t_s, fix, lat, lon, sog, cog)
        return self._mavlink(t_s, lat, lon, fix, truth.course_rad)

    def _utc(self, t_s: float) -> dt.datetime:
        """UTC at sim time ``t_s``."""
        return self.utc_start + dt.timedelta(seconds=t_s)

    @property
    def mav(self) -> Any:
        """The pymavlink encoder (its sequence numbers), made on first use: pymavlink and
        pyais are imported only by a source that speaks them."""
        if self._mav is None:
            from pymavlink.dialects.v20 import common as mavlink2

            self._mav = mavlink2.MAVLink(None, srcSystem=self._mav_ids[0],
                                         srcComponent=self._mav_ids[1])
        return self._mav

    def _ais(self, t_s: float, lat: float, lon: float, sog: float, cog: float,
             heading: float) -> bytes:
        """Type 1 position report, preceded by type 5 static data when it is due."""
        from drivers.ais import encode_ais_position, encode_ais_static

        out = b""
        if t_s >= self._next_static_t:
            out += encode_ais_static(mmsi=self.mmsi, name=self.name,
                                     seq_id=int(t_s // self.static_period_s) % 10)
            self._next_static_t = t_s + self.static_period_s
        out += encode_ais_position(mmsi=self.mmsi, lat_deg=lat, lon_deg=lon, sog_mps=sog,
                                   cog_rad=cog, heading_rad=heading,
                                   second=self._utc(t_s).second)
        return out

    def _radar(self, t_s: float, fix: TargetFix, lat: float, lon: float, sog: float,
               cog: float) -> bytes:
        """TTM (range, true bearing from own ship's reference point) and TLL."""
        own = self.plant.state_at(t_s)
        dx, dy = fix.x_m - own[3], fix.y_m - own[4]
        utc = self._utc(t_s)
        tod = utc.hour * 3600.0 + utc.minute * 60.0 + utc.second + utc.microsecond * 1e-6
        return (encode_ttm(target_number=self.radar_number, range_m=math.hypot(dx, dy),
                           bearing_rad=math.atan2(dy, dx), sog_mps=sog, cog_rad=cog,
                           name=self.name, fix_time_s=tod)
                + encode_tll(target_number=self.radar_number, lat_deg=lat, lon_deg=lon,
                             name=self.name, fix_time_s=tod))

    def _mavlink(self, t_s: float, lat: float, lon: float, fix: TargetFix,
                 heading: float) -> bytes:
        """GLOBAL_POSITION_INT: degE7, cm/s north/east, heading in cdeg."""
        vn = fix.vel_n_mps if fix.vel_n_mps is not None else 0.0
        ve = fix.vel_e_mps if fix.vel_e_mps is not None else 0.0
        hdg = round(math.degrees(heading % (2.0 * math.pi)) * 100.0) % 36000
        msg = self.mav.global_position_int_encode(
            max(0, round(t_s * 1000.0)) & 0xFFFFFFFF, round(lat * 1e7), round(lon * 1e7),
            0, 0, round(vn * 100.0), round(ve * 100.0), 0, hdg)
        return bytes(msg.pack(self.mav))

    def mavlink_heartbeat(self) -> bytes:
        """The target vehicle's HEARTBEAT (a surface boat, no autopilot the daemon knows)."""
        from pymavlink.dialects.v20 import common as mavlink2

        msg = self.mav.heartbeat_encode(mavlink2.MAV_TYPE_SURFACE_BOAT,
                                        mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                                        mavlink2.MAV_STATE_ACTIVE)
        return bytes(msg.pack(self.mav))

    # ---- serving -------------------------------------------------------------------------

    async def serve(self, stream: ByteStream) -> None:
        """Send reports on ``stream`` until the peer closes it (input is read and dropped)."""
        self.connections += 1
        await serve_until_closed(stream, lambda: self._emit(stream))

    async def _emit(self, stream: ByteStream) -> None:
        """Report k at the sensor's report_time(k); MAVLink adds a HEARTBEAT every second."""
        k = self.sensor.first_index_at_or_after(self.clock.now())
        next_hb = self.clock.next_tick(MAVLINK_HEARTBEAT_PERIOD_S) * MAVLINK_HEARTBEAT_PERIOD_S
        while True:
            t = self.sensor.report_time(k)
            await self.clock.sleep_until(t)
            data = b""
            if not self.silent_at(t):
                if self.kind == "mavlink" and t >= next_hb - 1e-9:
                    data += self.mavlink_heartbeat()
                    hb = MAVLINK_HEARTBEAT_PERIOD_S
                    next_hb = (math.floor(t / hb + 1e-9) + 1) * hb
                data += self.report(t)
            if data:
                await stream.write(data)
                self.bytes_sent += len(data)
            k += 1
