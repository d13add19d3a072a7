"""A GNSS receiver on own ship: the counterpart of drivers.gnss, speaking NMEA and/or UBX.

`GnssReceiverSim` samples one antenna of the `Plant` at ``rate_hz`` (epochs on exact
multiples of the period, sim time), adds the noise of its fix quality, and writes the
epoch's bytes ``latency_s`` later:

- ``nmea``: GGA (quality digit per fix state), RMC, VTG, GST (+ HDT with ``heading="hdt"``);
- ``ubx``: NAV-PVT (+ NAV-RELPOSNED with ``heading="relposned"``: this receiver is the
  moving-base *rover*, ``moving_base`` the base receiver; the vector is base → rover);
- ``auto``: the NMEA set plus NAV-RELPOSNED, as a u-blox F9P in a moving-base pair sends.

Noise: position error per fix quality (1σ; RTK fixed ~1.5 cm, float 0.2 m, DGPS 0.5 m,
single 1.5 m) as a first-order Gauss-Markov process with a per-quality correlation time
(white for RTK fixed), the vertical 1.5× the horizontal; white velocity and heading noise.
GST and NAV-PVT hAcc report the σ in use. Every epoch draws the same number of normals from
``rng``, whatever the quality, so a seed gives the same noise whatever faults happen.

Faults, all on demand: `set_quality` (for a while or for good), `outage` (no-fix reports,
then an RTK re-convergence: single, then float, then the set quality), `jump` (the next fix
off by dx, dy: a multipath spike), `offset` (every fix off for a while: a false fix),
`heading_lost`, `clock_offset` (fix times and iTOW shifted).
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass, replace

import numpy as np

from drivers.messages import FixQuality
from drivers.nmea import encode_gga, encode_gst, encode_hdt, encode_rmc, encode_vtg
from drivers.transport import ByteStream
from drivers.ubx import encode_nav_pvt, encode_nav_relposned
from sitl.devices.clock import DEFAULT_UTC_START, SimClock, serve_until_closed
from sitl.plant import Plant
from sitl.scenario import GNSS_LATENCY_S, GnssSpec

__all__ = ["PROTOCOLS", "GnssNoise", "GnssReceiverSim"]

PROTOCOLS = ("nmea", "ubx", "auto")
HEADINGS = ("hdt", "relposned")
GPS_EPOCH = dt.datetime(1980, 1, 6, tzinfo=dt.UTC)
GPS_LEAP_S = 18
"""GPS − UTC in seconds (since 2017)."""
_WEEK_MS = 604_800_000
_SATS = {FixQuality.NONE: 3, FixQuality.SINGLE: 12, FixQuality.DGPS: 16,
         FixQuality.RTK_FLOAT: 20, FixQuality.RTK_FIXED: 22}
_HDOP = {FixQuality.NONE: 25.0, FixQuality.SINGLE: 1.1, FixQuality.DGPS: 0.9,
         FixQuality.RTK_FLOAT: 0.7, FixQuality.RTK_FIXED: 0.6}
_COG_MIN_SPEED_MPS = 0.05
"""Below this the receiver reports no course over ground."""


@dataclass(frozen=True, slots=True)
class GnssNoise:
    """Error model of a receiver: position 1σ and correlation time per fix quality."""

    fixed_sigma_m: float = 0.015
    float_sigma_m: float = 0.2
    dgps_sigma_m: float = 0.5
    single_sigma_m: float = 1.5
    fixed_tau_s: float = 0.0
    """0: white noise epoch to epoch."""
    float_tau_s: float = 10.0
    dgps_tau_s: float = 30.0
    single_tau_s: float = 60.0
    vertical_factor: float = 1.5
    velocity_sigma_mps: float = 0.02
    heading_sigma_rad: float = math.radians(0.2)
    """HDT / NAV-RELPOSNED heading 1σ."""

    @classmethod
    def from_spec(cls, spec: GnssSpec) -> GnssNoise:
        """The scenario's RTK noise for fixed solutions, the defaults for the rest."""
        return replace(cls(), fixed_sigma_m=spec.position_sigma_m,
                       velocity_sigma_mps=spec.velocity_sigma_mps,
                       heading_sigma_rad=spec.heading_sigma_rad)

    def sigma_m(self, quality: FixQuality) -> float:
        """Horizontal 1σ per axis for a fix of ``quality`` (0 for no fix)."""
        return {FixQuality.RTK_FIXED: self.fixed_sigma_m, FixQuality.RTK_FLOAT: self.float_sigma_m,
                FixQuality.DGPS: self.dgps_sigma_m, FixQuality.SINGLE: self.single_sigma_m,
                }.get(quality, 0.0)

    def tau_s(self, quality: FixQuality) -> float:
        """Correlation time of the position error for ``quality`` (0: white)."""
        return {FixQuality.RTK_FIXED: self.fixed_tau_s, FixQuality.RTK_FLOAT: self.float_tau_s,
                FixQuality.DGPS: self.dgps_tau_s, FixQuality.SINGLE: self.single_tau_s,
                }.get(quality, 0.0)


class GnssReceiverSim:
    """One GNSS receiver on one antenna of the plant, emitting a real receiver's bytes."""

    def __init__(self, name: str, plant: Plant, antenna_xy_m: tuple[float, float],
                 protocol: str = "nmea", rate_hz: float = 10.0, noise: GnssNoise | None = None,
                 rng: np.random.Generator | None = None, *, clock: SimClock | None = None,
                 latency_s: float = GNSS_LATENCY_S, quality: FixQuality = FixQuality.RTK_FIXED,
                 heading: str | None = None, moving_base: GnssReceiverSim | None = None,
                 utc_start: dt.datetime = DEFAULT_UTC_START, talker: str = "GN",
                 reacquire_single_s: float = 1.0, reacquire_float_s: float = 3.0) -> None:
        """A receiver named ``name`` (e.g. "bow") at ``antenna_xy_m`` (x fwd, y stbd of ref)."""
        if protocol not in PROTOCOLS:
            raise ValueError(f"GnssReceiverSim {name}: protocol must be one of {PROTOCOLS}")
        if not (math.isfinite(rate_hz) and 0.0 < rate_hz <= 50.0):
            raise ValueError(f"GnssReceiverSim {name}: rate_hz must be in (0, 50]")
        if not 0.0 <= latency_s < 1.0 / rate_hz:
            raise ValueError(f"GnssReceiverSim {name}: latency_s must be in [0, 1/rate_hz)")
        if heading is not None and heading not in HEADINGS:
            raise ValueError(f"GnssReceiverSim {name}: heading must be None, 'hdt' or "
                             "'relposned'")
        if heading == "hdt" and protocol == "ubx":
            raise ValueError(f"GnssReceiverSim {name}: HDT needs protocol nmea or auto")
        if heading == "relposned" and (protocol == "nmea" or moving_base is None):
            raise ValueError(f"GnssReceiverSim {name}: NAV-RELPOSNED needs protocol ubx or "
                             "auto and a moving_base receiver")
        self.name = name
        self.plant = plant
        self.antenna_xy_m = (float(antenna_xy_m[0]), float(antenna_xy_m[1]))
        self.protocol = protocol
        self.rate_hz = float(rate_hz)
        self.noise = noise or GnssNoise()
        self.rng = rng or np.random.default_rng(0)
        self.clock = clock or SimClock()
        self.latency_s = float(latency_s)
        self.heading = heading
        self.moving_base = moving_base
        self.utc_start = utc_start
        self.talker = talker
        self.reacquire_single_s = reacquire_single_s
        self.reacquire_float_s = reacquire_float_s
        self._quality = FixQuality(quality)
        self._override: FixQuality | None = None
        self._override_window = (math.inf, -math.inf)
        self._outage_window = (math.inf, -math.inf)
        self._heading_lost_window = (math.inf, -math.inf)
        self._clock_offset_s = 0.0
        self._clock_offset_window = (math.inf, -math.inf)
        self._pending_jump: tuple[float, float] | None = None
        self._offset_ne_m = (0.0, 0.0)
        self._offset_window = (math.inf, -math.inf)
        self._z = (0.0, 0.0, 0.0)
        self._z_t = -math.inf
        self.epochs = 0
        """Epochs built."""
        self.bytes_sent = 0
        self.connections = 0
        """Streams served (reconnects included)."""

    # ---- fault hooks ---------------------------------------------------------------------

    def _now(self, at_s: float | None) -> float:
        """``at_s`` if given, else sim time now."""
        return self.clock.now() if at_s is None else at_s

    def set_quality(self, quality: FixQuality, duration_s: float | None = None, *,
                    at_s: float | None = None) -> None:
        """Report ``quality`` from now on, or only for ``duration_s`` (then the old one)."""
        quality = FixQuality(quality)
        if duration_s is None:
            self._quality, self._override = quality, None
        else:
            self._override = quality
            t = self._now(at_s)
            self._override_window = (t, t + duration_s)

    def outage(self, duration_s: float, *, at_s: float | None = None) -> None:
        """No fix for ``duration_s`` (the antenna sees no sky), then RTK re-convergence."""
        self._outage_window = _extend(self._outage_window, self._now(at_s), duration_s)

    def jump(self, dx_m: float, dy_m: float) -> None:
        """The next fix is off by (dx, dy) m north/east: one multipath spike."""
        self._pending_jump = (float(dx_m), float(dy_m))

    def offset(self, dx_m: float, dy_m: float, duration_s: float, *,
               at_s: float | None = None) -> None:
        """Every fix off by (dx, dy) m north/east for ``duration_s``: a false fix (spoofing, a
        wrong RTK integer fix) with its quality and checksum intact."""
        t = self._now(at_s)
        self._offset_ne_m = (float(dx_m), float(dy_m))
        self._offset_window = (t, t + duration_s)

    def heading_lost(self, duration_s: float, *, at_s: float | None = None) -> None:
        """HDT / NAV-RELPOSNED report no heading for ``duration_s``."""
        self._heading_lost_window = _extend(self._heading_lost_window, self._now(at_s),
                                            duration_s)

    def clock_offset(self, offset_s: float, duration_s: float | None = None, *,
                     at_s: float | None = None) -> None:
        """Shift the fix times and iTOW by ``offset_s`` (for ``duration_s``, or for good)."""
        self._clock_offset_s = float(offset_s)
        t = self._now(at_s)
        self._clock_offset_window = (t, math.inf if duration_s is None else t + duration_s)

    # ---- state ---------------------------------------------------------------------------

    def quality_at(self, t_s: float) -> FixQuality:
        """The fix quality reported at ``t_s`` (faults and re-convergence included)."""
        start, end = self._outage_window
        if start <= t_s < end:
            return FixQuality.NONE
        lo, hi = self._override_window
        q = self._override if (self._override is not None and lo <= t_s < hi) else self._quality
        since = t_s - end
        if 0.0 <= since < self.reacquire_single_s:
            q = min(q, FixQuality.SINGLE)
        elif 0.0 <= since < self.reacquire_single_s + self.reacquire_float_s:
            q = min(q, FixQuality.RTK_FLOAT)
        return FixQuality(q)

    def heading_lost_at(self, t_s: float) -> bool:
        """Whether the receiver's heading output is lost at ``t_s``."""
        return self._heading_lost_window[0] <= t_s < self._heading_lost_window[1]

    def _utc_offset_s(self, t_s: float) -> float:
        """Seconds after ``utc_start`` that the receiver stamps an epoch at ``t_s`` with."""
        lo, hi = self._clock_offset_window
        offset = self._clock_offset_s if lo <= t_s < hi else 0.0
        return t_s + offset

    def fix_time_s(self, t_s: float) -> float:
        """UTC time of day (s since midnight) the receiver reports for an epoch at ``t_s``."""
        start = self.utc_start
        tod = start.hour * 3600.0 + start.minute * 60.0 + start.second + start.microsecond * 1e-6
        return (tod + self._utc_offset_s(t_s)) % 86400.0

    def _date(self, t_s: float) -> dt.date:
        """UTC date the receiver reports for an epoch at ``t_s`` (RMC)."""
        return (self.utc_start + dt.timedelta(seconds=self._utc_offset_s(t_s))).date()

    def _itow_ms(self, t_s: float) -> int:
        """GPS time of week, ms, of an epoch at ``t_s`` (UBX iTOW)."""
        gps_s = (self.utc_start - GPS_EPOCH).total_seconds() + GPS_LEAP_S
        return round((gps_s + self._utc_offset_s(t_s)) * 1000.0) % _WEEK_MS

    def _position_error(self, t_s: float, q: FixQuality, w: list[float]) -> tuple[float, ...]:
        """Gauss-Markov position error (north, east, down) for an epoch at ``t_s``."""
        tau = self.noise.tau_s(q)
        gap = t_s - self._z_t
        a = math.exp(-gap / tau) if tau > 0.0 and math.isfinite(gap) else 0.0
        b = math.sqrt(1.0 - a * a)
        w0, w1, w2 = w
        z0, z1, z2 = self._z
        self._z = z = (a * z0 + b * w0, a * z1 + b * w1, a * z2 + b * w2)  # floats: no numpy
        self._z_t = t_s
        s = self.noise.sigma_m(q)
        return s * z[0], s * z[1], s * self.noise.vertical_factor * z[2]

    # ---- bytes ---------------------------------------------------------------------------

    def epoch(self, t_s: float) -> bytes:
        """Everything the receiver sends for its epoch at ``t_s``."""
        self.epochs += 1
        # position (3), velocity (2), heading (1); as floats: numpy scalars cost per use
        w = self.rng.standard_normal(6).tolist()
        q = self.quality_at(t_s)
        dn, de, dd = self._position_error(t_s, q, w[:3])
        if q != FixQuality.NONE and self._pending_jump is not None:
            dn, de = dn + self._pending_jump[0], de + self._pending_jump[1]
            self._pending_jump = None
        if q != FixQuality.NONE and self._offset_window[0] <= t_s < self._offset_window[1]:
            dn, de = dn + self._offset_ne_m[0], de + self._offset_ne_m[1]
        truth = self.plant.antenna(self.antenna_xy_m, t_s, offset_ned_m=(dn, de, dd))
        sv = self.noise.velocity_sigma_mps
        vn = truth.vel_n_mps + sv * w[3]
        ve = truth.vel_e_mps + sv * w[4]
        sog = math.hypot(vn, ve)
        cog = math.atan2(ve, vn) if sog >= _COG_MIN_SPEED_MPS else None
        fix_time = self.fix_time_s(t_s)
        sigma = self.noise.sigma_m(q)
        out = []
        if self.protocol in ("nmea", "auto"):
            out.append(encode_gga(lat_deg=truth.lat_deg, lon_deg=truth.lon_deg,
                                  alt_m=truth.alt_m, quality=q, num_sats=_SATS[q],
                                  hdop=_HDOP[q], fix_time_s=fix_time, talker=self.talker))
            out.append(encode_rmc(lat_deg=truth.lat_deg, lon_deg=truth.lon_deg, sog_mps=sog,
                                  cog_rad=cog, fix_time_s=fix_time, date=self._date(t_s),
                                  quality=q, talker=self.talker))
            out.append(encode_vtg(sog_mps=sog, cog_rad=cog, quality=q, talker=self.talker))
            if q != FixQuality.NONE:
                out.append(encode_gst(std_north_m=sigma, std_east_m=sigma,
                                      std_alt_m=sigma * self.noise.vertical_factor,
                                      fix_time_s=fix_time, talker=self.talker))
            if self.heading == "hdt":
                out.append(encode_hdt(heading_rad=self._heading(t_s, q, w[5]),
                                      talker=self.talker))
        if self.protocol == "ubx":
            out.append(encode_nav_pvt(lat_deg=truth.lat_deg, lon_deg=truth.lon_deg,
                                      alt_m=truth.alt_m, quality=q, num_sats=_SATS[q],
                                      vel_n_mps=vn, vel_e_mps=ve, fix_time_s=fix_time,
                                      itow_ms=self._itow_ms(t_s), h_acc_m=sigma,
                                      v_acc_m=sigma * self.noise.vertical_factor,
                                      s_acc_mps=sv))
        if self.heading == "relposned":
            out.append(self._relposned(t_s, q, w[5]))
        return b"".join(out)

    def _heading(self, t_s: float, q: FixQuality, w: float) -> float | None:
        """The receiver's true-heading output (HDT), None without a solution."""
        if q == FixQuality.NONE or self.heading_lost_at(t_s):
            return None
        psi = self.plant.state_at(t_s)[5]
        return (psi + self.noise.heading_sigma_rad * w) % (2.0 * math.pi)

    def _relposned(self, t_s: float, q: FixQuality, w: float) -> bytes:
        """NAV-RELPOSNED of the vector moving base → this antenna."""
        assert self.moving_base is not None
        q_rel = FixQuality(min(q, self.moving_base.quality_at(t_s)))
        bx = self.antenna_xy_m[0] - self.moving_base.antenna_xy_m[0]
        by = self.antenna_xy_m[1] - self.moving_base.antenna_xy_m[1]
        heading = None
        if q_rel != FixQuality.NONE and not self.heading_lost_at(t_s):
            psi = self.plant.state_at(t_s)[5]
            heading = (psi + math.atan2(by, bx) + self.noise.heading_sigma_rad * w) % (
                2.0 * math.pi)
        return encode_nav_relposned(heading_rad=heading, baseline_m=math.hypot(bx, by),
                                    quality=q_rel, itow_ms=self._itow_ms(t_s),
                                    acc_heading_rad=self.noise.heading_sigma_rad)

    # ---- serving -------------------------------------------------------------------------

    async def serve(self, stream: ByteStream) -> None:
        """Send epochs on ``stream`` until the peer closes it (input is read and dropped)."""
        self.connections += 1
        await serve_until_closed(stream, lambda: self._emit(stream))

    async def _emit(self, stream: ByteStream) -> None:
        """Epoch k at k/rate_hz, written latency_s later."""
        period = 1.0 / self.rate_hz
        k = self.clock.next_tick(period)
        while True:
            t_e = k * period
            await self.clock.sleep_until(t_e)
            data = self.epoch(t_e)
            if self.latency_s > 0.0:
                await self.clock.sleep_until(t_e + self.latency_s)
            await stream.write(data)
            self.bytes_sent += len(data)
            k += 1


def _extend(window: tuple[float, float], t_s: float, duration_s: float) -> tuple[float, float]:
    """A fault window [start, end) with [t_s, t_s + duration_s) added (merged if they meet)."""
    start, end = window
    if start <= t_s <= end:
        return start, max(end, t_s + duration_s)
    return t_s, t_s + duration_s
