"""Own-ship navigation from the bow and stern GNSS receivers: position, heading, velocity, rate.

Pure and synchronous: the daemon calls `Navigator.update` with every decoded GNSS message and
`Navigator.solution` when it needs the own-ship state. Positions go to a local NED tangent
plane fixed at the first good fix (drivers.geodesy). The state is given at the *reference point* of
the hull (the origin of the antenna offsets in `GnssConfig`): each antenna's position is
moved by its lever arm rotated by the heading, and its velocity by the lever arm × r.

Heading, best first (docs/navigation.md has the whole ladder and the thresholds):
``relposned``/``hdt`` (the receiver's own heading, when ``heading_source`` says so),
``dual`` (the bow − stern baseline less the antennas' own baseline angle in the body),
``single-bow``/``single-stern`` (course over ground, only above ``cog_min_speed_mps``),
``no-heading`` (a position but no heading: no OwnShip), ``no-fix``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace
from typing import NamedTuple

from autopilot.config import GnssConfig
from drivers.geodesy import TangentPlane
from drivers.messages import (
    FixQuality,
    GnssAccuracy,
    GnssHeading,
    GnssPosition,
    GnssVelocity,
    wrap_2pi,
)
from mpc.types import OwnShip

RECEIVERS = ("bow", "stern")
QUALITY_BY_NAME = {
    "single": FixQuality.SINGLE,
    "dgps": FixQuality.DGPS,
    "float": FixQuality.RTK_FLOAT,
    "fixed": FixQuality.RTK_FIXED,
}
"""`GnssConfig.min_quality` as a `FixQuality`."""
STATUSES = ("dual", "relposned", "hdt", "single-bow", "single-stern", "no-heading", "no-fix")

_SPEED_MAX_MPS = 100.0
_ALT_RANGE_M = (-1.0e4, 1.0e5)
_ANGLE_MAX_RAD = 4.0 * math.pi
MIN_BASELINE_M = 0.2
"""Antennas closer than this in the body give no usable baseline heading."""
_SIGMA_BY_QUALITY_M = {FixQuality.RTK_FIXED: 0.03, FixQuality.RTK_FLOAT: 0.3,
                       FixQuality.DGPS: 0.7, FixQuality.SINGLE: 1.5}
"""Horizontal 1σ assumed for a fix of this quality when the receiver reports no GST."""


@dataclass(frozen=True, slots=True)
class NavSolution:
    """The own-ship state at ``t_s`` and how it was made, for control, failsafes and telemetry."""

    t_s: float
    own: OwnShip | None
    """State at the reference point (None unless position, heading and velocity are known)."""
    valid: bool
    """True when ``own`` is usable for control (fresh, good enough, finite)."""
    age_s: float
    """Age of the oldest input behind ``own`` (fix or heading); inf without one."""
    status: str
    """One of `STATUSES`."""
    quality: FixQuality
    """The worse fix quality of the antennas in use (NONE when none is)."""
    fix_age_s: float
    """Age of the newest fix good enough for control (inf if none)."""
    heading_age_s: float
    """Age of the heading behind ``own`` (inf if none)."""
    position_lat_lon_alt: tuple[float, float, float] | None
    """Reference point (or, without heading, the antennas' mean) in degrees and metres."""
    bow_fix: GnssPosition | None
    """Last sane fix of the bow receiver, whatever its quality (GPS_RAW_INT)."""
    stern_fix: GnssPosition | None
    """Last sane fix of the stern receiver, whatever its quality (GPS2_RAW)."""
    h_acc_m: float | None = None
    """Horizontal 1σ position error from GST of the antennas in use, if reported."""

    antennas: int = 0
    """How many antennas' fixes the solution uses (0, 1 or 2)."""
    conflict: str = ""
    """Why the two antennas' fixes disagree with the known baseline or the heading (empty
    when they agree); the suspect antenna is left out of the solution while it lasts."""

    @property
    def degraded(self) -> bool:
        """True when a fix is there but the solution is invalid or rests on one antenna."""
        return self.status != "no-fix" and (not self.valid or self.antennas < 2)

    def with_actuators(self, n_rps: float, delta_rad: float) -> NavSolution:
        """The same solution with the propeller speed and rudder angle filled into ``own``."""
        if self.own is None or not (math.isfinite(n_rps) and math.isfinite(delta_rad)):
            return self
        return replace(self, own=replace(self.own, n_rps=n_rps, delta_rad=delta_rad))

    def fix(self, receiver: str) -> GnssPosition | None:
        """Last sane fix of ``receiver`` ("bow" or "stern")."""
        return {"bow": self.bow_fix, "stern": self.stern_fix}.get(receiver)


@dataclass(frozen=True, slots=True)
class ReceiverMotion:
    """One receiver's speed, course and accuracies, as GPS_RAW_INT reports them; NaN unknown."""

    sog_mps: float = math.nan
    cog_rad: float = math.nan
    h_acc_m: float = math.nan
    v_acc_m: float = math.nan
    speed_acc_mps: float = math.nan
    heading_std_rad: float = math.nan
    """1σ of the heading this receiver reported (NAV-RELPOSNED accHeading), if fresh."""


@dataclass(slots=True)
class _Receiver:
    """What the navigator keeps of one receiver."""

    name: str
    ant_x_m: float
    ant_y_m: float
    last_fix: GnssPosition | None = None
    good_t: float = -math.inf
    good_n: float = 0.0
    good_e: float = 0.0
    good_alt: float = 0.0
    good_quality: FixQuality = FixQuality.NONE
    misses: int = 0
    vel_t: float = -math.inf
    vel_ne: tuple[float, float] | None = None
    sog_mps: float = 0.0
    head_t: float = -math.inf
    head_rad: float = 0.0
    head_std_rad: float | None = None
    acc_t: float = -math.inf
    acc_h_m: float = math.nan
    acc_v_m: float = math.nan
    speed_acc_mps: float = math.nan
    suspect: str = ""
    """Why this antenna's fixes are held to be false (cross-check); empty when trusted."""
    track: deque[tuple[float, float, float]] = field(default_factory=deque)
    """Recent good fixes (t, x, y) for a velocity when the receiver sends none."""


class _Heading(NamedTuple):
    """One heading candidate: where it came from, the value, when, and the antennas used.

    A named tuple, not a frozen dataclass: one is made for every fix and velocity, and a
    tuple is built in one step where a frozen dataclass sets its fields one by one.
    """

    label: str
    psi: float | None
    t_s: float
    users: tuple[_Receiver, ...]


_REAL = (int, float)


def _finite(*values: object) -> bool:
    """True if every value is a real, finite number."""
    for v in values:
        if type(v) is float:  # the usual case, one test short of the general one below
            if not math.isfinite(v):
                return False
        elif isinstance(v, bool) or not isinstance(v, _REAL) or not math.isfinite(v):
            return False
    return True


def _sane_geodetic(lat: float, lon: float, alt: float) -> bool:
    """True for a finite lat/lon/alt inside the ranges a fix can have."""
    return (_finite(lat, lon, alt) and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0
            and _ALT_RANGE_M[0] <= alt <= _ALT_RANGE_M[1])


def _angle_diff(a: float, b: float) -> float:
    """a − b wrapped to (−π, π]."""
    d = math.remainder(a - b, 2.0 * math.pi)
    return math.pi if d == -math.pi else d


def _ls_fit(times: list[float], values: list[float]) -> tuple[float, float, float] | None:
    """(slope, mean of t − t_last, mean value) of a least-squares line through the samples;
    None if the times do not spread (or the slope is not finite)."""
    n = len(times)
    if n < 2:
        return None
    t0 = times[-1]
    ts = [t - t0 for t in times]
    tm = sum(ts) / n
    vm = sum(values) / n
    dts = [t - tm for t in ts]
    stt = sum([d ** 2 for d in dts])
    if not stt > 1e-9:
        return None
    slope = sum([d * (v - vm) for d, v in zip(dts, values, strict=True)]) / stt
    return (slope, tm, vm) if math.isfinite(slope) else None


class Navigator:
    """Own-ship state from the two GNSS receivers' decoded messages."""

    def __init__(
        self,
        gnss_cfg: GnssConfig,
        timeout_s: float = 1.5,
        heading_timeout_s: float | None = None,
        *,
        origin: tuple[float, float, float] | None = None,
        rate_window_s: float = 2.0,
        jump_gate_m: float = 2.0,
        jump_slack_mps: float = 1.0,
        jump_speed_max_mps: float = 15.0,
        jump_misses_before_reset: int = 5,
        baseline_tol_m: float = 0.3,
        bearing_tol_deg: float = 20.0,
    ) -> None:
        """Set up from the GNSS config; a fix counts for ``timeout_s`` (the failsafe timeout).

        ``origin`` (lat°, lon°, alt m) fixes the tangent plane instead of the first good fix.
        A fix is a multipath jump when it lies more than ``jump_gate_m`` + ``jump_slack_mps``·dt
        (+ 3σ from GST) from where the last good fix and the receiver's velocity put it, or,
        with no fresh velocity, more than ``jump_gate_m`` + ``jump_speed_max_mps``·dt from
        the last good fix; the ``jump_misses_before_reset``-th such fix in a row is taken
        (a real relocation, not a spike). ``baseline_tol_m`` is how far the measured bow−stern
        distance may be from the configured one for a baseline heading. ``rate_window_s`` is
        the span of the least-squares heading fit that gives r (and smooths ψ).

        Cross-check: whenever a fix is taken while the partner antenna's is fresh, the pair
        must be ``baseline_tol_m`` from the configured baseline length and its bearing within
        ``bearing_tol_deg`` of the heading solution (the receiver's heading, or the dual
        heading's fit carried forward by r). The fix that first breaks a consistent pair marks
        its antenna suspect (both, if no pair has been consistent yet); a suspect antenna is
        left out of the solution, and `NavSolution.conflict` says why, until a pair agrees.
        """
        self.cfg = gnss_cfg
        self.timeout_s = timeout_s
        self.heading_timeout_s = timeout_s if heading_timeout_s is None else heading_timeout_s
        self.min_quality = QUALITY_BY_NAME.get(gnss_cfg.min_quality, FixQuality.RTK_FLOAT)
        self.rate_window_s = rate_window_s
        self.jump_gate_m = jump_gate_m
        self.jump_slack_mps = jump_slack_mps
        self.jump_speed_max_mps = jump_speed_max_mps
        self.jump_misses_before_reset = max(1, jump_misses_before_reset)
        self.baseline_tol_m = baseline_tol_m
        self.bearing_tol_rad = math.radians(bearing_tol_deg)
        self._pair_agreed = False
        self.conflicts = 0
        """Times a fix broke an agreeing antenna pair (a false fix flagged)."""
        self._rx = {
            "bow": _Receiver("bow", gnss_cfg.bow.antenna_x_m, gnss_cfg.bow.antenna_y_m),
            "stern": _Receiver("stern", gnss_cfg.stern.antenna_x_m, gnss_cfg.stern.antenna_y_m),
        }
        bow, stern = self._rx["bow"], self._rx["stern"]
        self._partner = {"bow": stern, "stern": bow}
        # The configured bow − stern baseline (body frame), its length and bearing: fixed by
        # the (frozen) config, so worked out here rather than at every fix and velocity.
        base_x_m, base_y_m = bow.ant_x_m - stern.ant_x_m, bow.ant_y_m - stern.ant_y_m
        self._base_len_m = math.hypot(base_x_m, base_y_m)
        self._base_bearing_rad = math.atan2(base_y_m, base_x_m)
        # _epoch_complete's bounds: half the faster receiver's period, and each partner's.
        self._heading_source = gnss_cfg.heading_source
        self._cog_min_speed_mps = gnss_cfg.cog_min_speed_mps
        self._pair_skew_s = 0.5 / max(gnss_cfg.bow.rate_hz, gnss_cfg.stern.rate_hz)
        self._partner_period_s = {"bow": 1.0 / gnss_cfg.stern.rate_hz,
                                  "stern": 1.0 / gnss_cfg.bow.rate_hz}
        self._origin: tuple[float, float, float] | None = None
        self._plane: TangentPlane | None = None
        if origin is not None and _sane_geodetic(*origin):
            self._origin = (float(origin[0]), float(origin[1]), float(origin[2]))
        self._hist_label = ""
        self._hist: deque[tuple[float, float]] = deque()
        self._hist_version = 0
        """Bumped on every change of the history: `_fit` keeps its last line until then."""
        self._fit_memo: tuple[tuple[str, int, float], tuple[float, float, float] | None] = (
            ("", -1, math.nan), None)
        self.accepted = 0
        """Fixes taken for control."""
        self.rejected_absurd = 0
        """Messages refused: non-finite or out-of-range values, unknown receiver, out of order."""
        self.rejected_jump = 0
        """Fixes refused as position jumps inconsistent with the velocity (multipath)."""
        self.jump_resets = 0
        """Times a jumped position was finally taken after repeated rejections."""
        self.below_quality = 0
        """Fixes (and receiver headings) below ``min_quality``: kept for telemetry only."""
        self.rejected_heading = 0
        """Receiver headings refused: baseline length off, or from another heading source."""

    # ---- geodesy -------------------------------------------------------------------------

    @property
    def origin(self) -> tuple[float, float, float] | None:
        """The tangent plane's origin (lat°, lon°, alt m), None before the first good fix."""
        return self._origin

    def _tangent_plane(self) -> TangentPlane:
        """The tangent plane at the origin (made again whenever the origin changes)."""
        assert self._origin is not None
        plane = self._plane
        if plane is None or plane.origin != self._origin:
            plane = self._plane = TangentPlane(*self._origin)
        return plane

    def geodetic_to_ned(
        self, lat_deg: float, lon_deg: float, alt_m: float | None = None
    ) -> tuple[float, float] | None:
        """NED (x north, y east) of a geodetic point, None before the origin or if absurd."""
        if self._origin is None:
            return None
        alt = self._origin[2] if alt_m is None else alt_m
        if not _sane_geodetic(lat_deg, lon_deg, alt):
            return None
        return self._sane_to_ned(lat_deg, lon_deg, alt)

    def _sane_to_ned(self, lat_deg: float, lon_deg: float, alt_m: float
                     ) -> tuple[float, float] | None:
        """`geodetic_to_ned` of a point `_sane_geodetic` has passed, once there is an origin."""
        n, e, _ = self._tangent_plane().to_ned(float(lat_deg), float(lon_deg), float(alt_m))
        return (n, e) if math.isfinite(n) and math.isfinite(e) else None

    def ned_to_geodetic(
        self, x_m: float, y_m: float, z_m: float = 0.0
    ) -> tuple[float, float, float] | None:
        """Geodetic (lat°, lon°, alt m) of a NED point, None before the origin or if absurd."""
        if self._origin is None or not _finite(x_m, y_m, z_m):
            return None
        if max(abs(x_m), abs(y_m), abs(z_m)) > 1.0e6:
            return None
        out = self._tangent_plane().to_geodetic(float(x_m), float(y_m), float(z_m))
        return out if all(math.isfinite(v) for v in out) else None

    # ---- input ---------------------------------------------------------------------------

    def update(self, msg: object) -> bool:
        """Take one decoded GNSS message; return False if it was refused or not used."""
        if isinstance(msg, GnssPosition):
            return self._on_position(msg)
        if isinstance(msg, GnssVelocity):
            return self._on_velocity(msg)
        if isinstance(msg, GnssHeading):
            return self._on_heading(msg)
        if isinstance(msg, GnssAccuracy):
            return self._on_accuracy(msg)
        self.rejected_absurd += 1
        return False

    def _receiver(self, name: object, t: object) -> _Receiver | None:
        """The receiver a message is from, if the name is known and the time is finite."""
        rx = self._rx.get(name) if isinstance(name, str) else None
        if rx is None or not _finite(t):
            self.rejected_absurd += 1
            return None
        return rx

    def _on_position(self, msg: GnssPosition) -> bool:
        """A position fix: sanity, quality, origin, jump gate, then the heading sample."""
        rx = self._receiver(msg.receiver, msg.t)
        if rx is None:
            return False
        quality: FixQuality | None = msg.quality
        if type(quality) is not FixQuality:  # FixQuality(q) is q itself for a FixQuality
            try:
                quality = FixQuality(msg.quality)
            except (ValueError, TypeError):
                quality = None
        if quality is None or not _sane_geodetic(msg.lat_deg, msg.lon_deg, msg.alt_m):
            self.rejected_absurd += 1
            return False
        if rx.last_fix is not None and msg.t < rx.last_fix.t:
            self.rejected_absurd += 1
            return False
        rx.last_fix = msg
        if quality < self.min_quality:
            self.below_quality += 1
            return False
        if self._origin is None:
            self._origin = (float(msg.lat_deg), float(msg.lon_deg), float(msg.alt_m))
        ned = self._sane_to_ned(msg.lat_deg, msg.lon_deg, msg.alt_m)  # sane: checked above
        if ned is None:
            self.rejected_absurd += 1
            return False
        if self._is_jump(rx, msg.t, ned):
            rx.misses += 1
            if rx.misses < self.jump_misses_before_reset:
                self.rejected_jump += 1
                return False
            self.jump_resets += 1  # held that long: the antenna really is there now
            rx.track.clear()
        rx.misses = 0
        rx.good_t, (rx.good_n, rx.good_e) = msg.t, ned
        rx.good_alt, rx.good_quality = float(msg.alt_m), quality
        rx.track.append((msg.t, ned[0], ned[1]))
        while rx.track and rx.track[0][0] < msg.t - self.rate_window_s:
            rx.track.popleft()
        self.accepted += 1
        self._cross_check(rx, msg.t)
        if self._epoch_complete(rx):
            self._sample_heading(msg.t, "dual")
        return True

    def _cross_check(self, rx: _Receiver, t: float) -> None:
        """Check a new fix against the partner's: baseline length and bearing (see __init__)."""
        other = self._partner[rx.name]
        bow, stern = self._rx["bow"], self._rx["stern"]
        expected = self._base_len_m
        if expected < MIN_BASELINE_M or not self._fresh(other, t):
            return
        pb, ps = self._antenna_ne(bow, t), self._antenna_ne(stern, t)
        dn, de = pb[0] - ps[0], pb[1] - ps[1]
        measured = math.hypot(dn, de)
        sigma = math.hypot(self._sigma(bow, t), self._sigma(stern, t))
        why = ""
        if abs(measured - expected) > self.baseline_tol_m + 3.0 * sigma:
            why = f"baseline {measured:.1f} m, not {expected:.2f} m"
        else:
            ref = self._reference_heading(t)
            psi = math.atan2(de, dn) - self._base_bearing_rad
            tol = self.bearing_tol_rad + math.atan2(3.0 * sigma, expected)
            if ref is not None and abs(_angle_diff(psi, ref)) > tol:
                why = (f"baseline bearing {math.degrees(abs(_angle_diff(psi, ref))):.0f} deg "
                       "off the heading")
        if not why:
            bow.suspect = stern.suspect = ""
            self._pair_agreed = True
            return
        if bow.suspect or stern.suspect:
            for r in (bow, stern):
                if r.suspect:
                    r.suspect = why
            return
        self.conflicts += 1
        if self._pair_agreed:
            rx.suspect = why  # this fix broke a pair that agreed: it is the false one
        else:
            bow.suspect = stern.suspect = why  # never agreed: no way to tell which

    def _sigma(self, rx: _Receiver, t: float) -> float:
        """The antenna's horizontal 1σ: its GST if fresh, else what its quality implies."""
        if t - rx.acc_t <= self.timeout_s and math.isfinite(rx.acc_h_m):
            return rx.acc_h_m
        return _SIGMA_BY_QUALITY_M.get(rx.good_quality, 1.5)

    def _reference_heading(self, t: float) -> float | None:
        """The heading a new baseline must agree with: the receiver's, the dual fit's, or
        (one antenna suspect) the other antenna's course over ground."""
        if self.cfg.heading_source != "baseline":
            heads = [r for r in self._rx.values() if t - r.head_t <= self.heading_timeout_s]
            return max(heads, key=lambda r: r.head_t).head_rad if heads else None
        fit = self._fit("dual")
        if fit is not None and 0.0 <= t - fit[0] <= self.heading_timeout_s:
            return fit[1] + fit[2] * (t - fit[0])
        # While one antenna is suspect: the other's course over ground, if it has one.
        h = self._heading_at(t)
        return h.psi if h.label.startswith("single") else None

    def conflict(self, t: float) -> str:
        """Why the antennas disagree now ("" when they agree or only one is there)."""
        parts = [f"{r.name} {r.suspect}" for r in self._rx.values()
                 if r.suspect and self._fresh(r, t)]
        parts += [f"{r.name} fix jumped {r.misses}x" for r in self._rx.values()
                  if r.misses >= 2 and t - r.good_t <= self.timeout_s]
        return "; ".join(parts)

    def _epoch_complete(self, rx: _Receiver) -> bool:
        """False while the partner antenna's fix of this epoch is still to come.

        The two receivers' fixes of one epoch arrive a few ms apart; a baseline made with the
        partner's previous fix (carried forward by its velocity) is a noisier sample, so the
        heading is sampled when the pair is complete, or when the partner has missed a period.
        """
        age = rx.good_t - self._partner[rx.name].good_t
        return age <= self._pair_skew_s or age > self._partner_period_s[rx.name]

    def _is_jump(self, rx: _Receiver, t: float, ned: tuple[float, float]) -> bool:
        """True if a fix is further from the last good one than its velocity allows."""
        dt = t - rx.good_t
        if not (0.0 <= dt <= self.timeout_s):
            return False  # no recent good fix to compare with: take it
        sigma = rx.acc_h_m if t - rx.acc_t <= self.timeout_s and math.isfinite(rx.acc_h_m) else 0.0
        vel = self._velocity_of(rx, t)
        if vel is not None:
            err = math.hypot(ned[0] - rx.good_n - vel[0] * dt, ned[1] - rx.good_e - vel[1] * dt)
            allowed = self.jump_gate_m + self.jump_slack_mps * dt + 3.0 * sigma
        else:
            err = math.hypot(ned[0] - rx.good_n, ned[1] - rx.good_e)
            allowed = self.jump_gate_m + self.jump_speed_max_mps * dt + 3.0 * sigma
        return err > allowed

    def _on_velocity(self, msg: GnssVelocity) -> bool:
        """A velocity over ground: kept as N/E components (from COG when not given)."""
        rx = self._receiver(msg.receiver, msg.t)
        if rx is None:
            return False
        sog, cog, vn, ve = msg.sog_mps, msg.cog_rad, msg.vel_n_mps, msg.vel_e_mps
        ok = _finite(sog) and 0.0 <= sog <= _SPEED_MAX_MPS
        ok = ok and (cog is None or (_finite(cog) and abs(cog) <= _ANGLE_MAX_RAD))
        ok = ok and (vn is None or (_finite(vn) and abs(vn) <= _SPEED_MAX_MPS))
        ok = ok and (ve is None or (_finite(ve) and abs(ve) <= _SPEED_MAX_MPS))
        if not ok or msg.t < rx.vel_t:
            self.rejected_absurd += 1
            return False
        if vn is not None and ve is not None:
            rx.vel_ne = (float(vn), float(ve))
        elif cog is not None:
            rx.vel_ne = (sog * math.cos(cog), sog * math.sin(cog))
        else:
            rx.vel_ne = None  # a speed without a direction: no use for the state
        rx.vel_t, rx.sog_mps = msg.t, float(sog)
        acc = msg.speed_acc_mps
        rx.speed_acc_mps = float(acc) if acc is not None and _finite(acc) else math.nan
        self._sample_heading(msg.t, "single")
        return True

    def _on_heading(self, msg: GnssHeading) -> bool:
        """A receiver heading (RELPOSNED baseline or HDT), if it is the configured source."""
        rx = self._receiver(msg.receiver, msg.t)
        if rx is None:
            return False
        head, base, std = msg.heading_rad, msg.baseline_m, msg.std_rad
        ok = _finite(head) and abs(head) <= _ANGLE_MAX_RAD and isinstance(msg.source, str)
        ok = ok and (base is None or (_finite(base) and base >= 0.0))
        ok = ok and (std is None or (_finite(std) and std >= 0.0))
        if not ok or msg.t < rx.head_t:
            self.rejected_absurd += 1
            return False
        wanted = self.cfg.heading_source
        kind = "relposned" if "relposned" in msg.source.lower() else msg.source.lower()
        if wanted == "baseline" or kind != wanted:
            self.rejected_heading += 1
            return False
        try:
            quality = None if msg.quality is None else FixQuality(msg.quality)
        except (ValueError, TypeError):
            self.rejected_absurd += 1
            return False
        if quality is not None and quality < self.min_quality:
            self.below_quality += 1
            return False
        psi = float(head)
        if kind == "relposned":
            # RELPOSNED is the vector base → rover; the rover is the receiver that reports it.
            other = self._rx["stern" if rx.name == "bow" else "bow"]
            bx, by = rx.ant_x_m - other.ant_x_m, rx.ant_y_m - other.ant_y_m
            expected = math.hypot(bx, by)
            if expected < MIN_BASELINE_M:
                self.rejected_heading += 1
                return False
            if base is not None and abs(base - expected) > self.baseline_tol_m:
                self.rejected_heading += 1
                return False
            psi -= math.atan2(by, bx)
        # HDT is by definition the vessel's true heading: the receiver applies its mounting.
        rx.head_t, rx.head_rad, rx.head_std_rad = msg.t, wrap_2pi(psi), std
        self._sample_heading(msg.t, kind)
        return True

    def _on_accuracy(self, msg: GnssAccuracy) -> bool:
        """A GST error estimate: widens the jump gate and is reported as h_acc."""
        rx = self._receiver(msg.receiver, msg.t)
        if rx is None:
            return False
        sn, se = msg.std_north_m, msg.std_east_m
        if not (_finite(sn, se) and sn >= 0.0 and se >= 0.0 and sn < 1e5 and se < 1e5):
            self.rejected_absurd += 1
            return False
        rx.acc_t, rx.acc_h_m = msg.t, math.hypot(sn, se)
        sa = msg.std_alt_m
        rx.acc_v_m = float(sa) if _finite(sa) and sa >= 0.0 else math.nan
        return True

    # ---- the state -----------------------------------------------------------------------

    def _fresh(self, rx: _Receiver, t: float) -> bool:
        """True if the receiver's last good fix is young enough for control at t."""
        return t - rx.good_t <= self.timeout_s

    def _velocity_of(self, rx: _Receiver, t: float) -> tuple[float, float] | None:
        """The receiver's fresh N/E velocity, or its position slope when it sends none."""
        timeout = self.timeout_s
        if rx.vel_ne is not None and t - rx.vel_t <= timeout:
            return rx.vel_ne
        if not t - rx.good_t <= timeout:  # not _fresh
            return None
        t_min = rx.good_t - self.rate_window_s
        pts = [p for p in rx.track if p[0] >= t_min]
        times = [p[0] for p in pts]
        fit_n, fit_e = _ls_fit(times, [p[1] for p in pts]), _ls_fit(times, [p[2] for p in pts])
        vn = None if fit_n is None else fit_n[0]
        ve = None if fit_e is None else fit_e[0]
        if vn is None or ve is None or math.hypot(vn, ve) > _SPEED_MAX_MPS:
            return None
        return vn, ve

    def _antenna_ne(self, rx: _Receiver, t: float) -> tuple[float, float]:
        """The antenna's position at t, carried from its last good fix by its velocity."""
        vel = self._velocity_of(rx, t)
        if vel is None:
            return rx.good_n, rx.good_e
        # min(max(t − good_t, −timeout), timeout), spelt out as the comparisons the builtins
        # make (this runs several times per message)
        timeout = self.timeout_s
        dt = t - rx.good_t
        if -timeout > dt:
            dt = -timeout
        if timeout < dt:
            dt = timeout
        return rx.good_n + vel[0] * dt, rx.good_e + vel[1] * dt

    def _heading_at(self, t: float) -> _Heading:
        """The best heading available at t, walking the degradation ladder."""
        timeout = self.timeout_s  # _fresh, inline: this runs for every fix and velocity
        users = tuple([rx for rx in self._rx.values()
                       if t - rx.good_t <= timeout and not rx.suspect])
        if not users:
            return _Heading("no-fix", None, -math.inf, ())
        wanted = self._heading_source
        if wanted != "baseline":
            heads = [rx for rx in self._rx.values() if t - rx.head_t <= self.heading_timeout_s]
            if heads:
                src = max(heads, key=lambda rx: rx.head_t)
                return _Heading(wanted, src.head_rad, src.head_t, users)
        if len(users) == 2:
            bow, stern = self._rx["bow"], self._rx["stern"]
            t_pair = max(bow.good_t, stern.good_t)
            pb, ps = self._antenna_ne(bow, t_pair), self._antenna_ne(stern, t_pair)
            dn, de = pb[0] - ps[0], pb[1] - ps[1]
            expected = self._base_len_m
            if (expected >= MIN_BASELINE_M
                    and abs(math.hypot(dn, de) - expected) <= self.baseline_tol_m):
                psi = math.atan2(de, dn) - self._base_bearing_rad
                return _Heading("dual", wrap_2pi(psi), t_pair, users)
            # No trustworthy baseline: carry on with the better antenna alone.
            users = (max(users, key=lambda rx: (rx.good_quality, rx.name == "bow")),)
        rx = users[0]
        vel = rx.vel_ne if t - rx.vel_t <= self.heading_timeout_s else None
        if vel is not None and rx.sog_mps >= self._cog_min_speed_mps and math.hypot(*vel) > 0:
            return _Heading(f"single-{rx.name}", wrap_2pi(math.atan2(vel[1], vel[0])),
                            rx.vel_t, users)
        return _Heading("no-heading", None, -math.inf, users)

    def _sample_heading(self, t: float, trigger: str) -> None:
        """Add the current heading to the rate history (restarted when its source changes).

        Only the message kind that makes the heading in use adds a sample (a fix for "dual",
        a velocity for "single-*", a receiver heading for "relposned"/"hdt").
        """
        h = self._heading_at(t)
        if h.psi is None or not h.label.startswith(trigger):
            return
        if h.label != self._hist_label:
            self._hist_label = h.label
            self._hist.clear()
        if self._hist and h.t_s <= self._hist[-1][0]:
            if h.t_s < self._hist[-1][0]:
                return
            self._hist.pop()  # same epoch, newer data (the partner antenna arrived)
        psi = h.psi
        if self._hist:
            psi = self._hist[-1][1] + _angle_diff(h.psi, self._hist[-1][1])
        self._hist.append((h.t_s, psi))
        while self._hist and self._hist[0][0] < h.t_s - self.rate_window_s:
            self._hist.popleft()
        self._hist_version += 1

    def _fit(self, label: str) -> tuple[float, float, float] | None:
        """Least-squares line through the heading history: (t of newest, ψ there, slope r).

        None until the history of this source spans a quarter of the rate window with three
        samples. For constant r the line is unbiased; under an angular acceleration a the
        heading lags by a·W²/12 and r is the rate at the window's middle (W/2 late).
        """
        if label != self._hist_label or len(self._hist) < 3:
            return None
        key = (label, self._hist_version, self.rate_window_s)
        if self._fit_memo[0] == key:
            return self._fit_memo[1]
        line = self._fit_line()
        self._fit_memo = (key, line)
        return line

    def _fit_line(self) -> tuple[float, float, float] | None:
        """`_fit` of the history as it is (at least three samples of the label in use)."""
        t_end = self._hist[-1][0]
        if t_end - self._hist[0][0] < 0.25 * self.rate_window_s:
            return None
        fit = _ls_fit([s[0] for s in self._hist], [s[1] for s in self._hist])
        if fit is None:
            return None
        slope, tm, vm = fit
        psi_end = vm + slope * (0.0 - tm)
        return (t_end, psi_end, slope) if math.isfinite(psi_end) else None

    def receiver_motion(self, name: str, t: float) -> ReceiverMotion:
        """What GPS_RAW_INT / GPS2_RAW report of receiver `name` at t besides its fix.

        Speed and course from its fresh velocity (or its position slope); accuracies from
        its fix (NAV-PVT hAcc / vAcc) or, failing those, its fresh GST; NaN where unknown.
        """
        rx = self._rx.get(name)
        if rx is None or not _finite(t):
            return ReceiverMotion()
        vel = self._velocity_of(rx, t)
        fresh_vel = t - rx.vel_t <= self.timeout_s
        sog = rx.sog_mps if fresh_vel else (math.hypot(*vel) if vel is not None else math.nan)
        cog = math.nan
        if vel is not None and math.hypot(*vel) > 0.0:
            cog = wrap_2pi(math.atan2(vel[1], vel[0]))
        fix = rx.last_fix
        fresh_fix = fix is not None and t - fix.t <= self.timeout_s
        fresh_acc = t - rx.acc_t <= self.timeout_s
        h_acc = v_acc = math.nan
        if fresh_fix and fix is not None and fix.h_acc_m is not None:
            h_acc = fix.h_acc_m
        elif fresh_acc:
            h_acc = rx.acc_h_m
        if fresh_fix and fix is not None and fix.v_acc_m is not None:
            v_acc = fix.v_acc_m
        elif fresh_acc:
            v_acc = rx.acc_v_m
        head_std = rx.head_std_rad if rx.head_std_rad is not None and \
            t - rx.head_t <= self.heading_timeout_s else math.nan
        return ReceiverMotion(sog_mps=sog, cog_rad=cog, h_acc_m=h_acc, v_acc_m=v_acc,
                              speed_acc_mps=rx.speed_acc_mps if fresh_vel else math.nan,
                              heading_std_rad=head_std)

    def solution(self, t: float, n_rps: float = 0.0, delta_rad: float = 0.0) -> NavSolution:
        """The own-ship state at loop time t (extrapolated from the inputs' times)."""
        bow_fix, stern_fix = self._rx["bow"].last_fix, self._rx["stern"].last_fix
        if not _finite(t):
            return NavSolution(math.nan, None, False, math.inf, "no-fix", FixQuality.NONE,
                               math.inf, math.inf, None, bow_fix, stern_fix)
        h = self._heading_at(t)
        conflict = self.conflict(t)
        if not h.users:
            return NavSolution(t, None, False, math.inf, "no-fix", FixQuality.NONE,
                               math.inf, math.inf, None, bow_fix, stern_fix, conflict=conflict)
        quality = min(rx.good_quality for rx in h.users)
        fix_age = max(0.0, t - max(rx.good_t for rx in h.users))
        accs = [rx.acc_h_m for rx in h.users
                if t - rx.acc_t <= self.timeout_s and math.isfinite(rx.acc_h_m)]
        h_acc = max(accs) if accs else None
        if h.psi is None:
            ants = [self._antenna_ne(rx, t) for rx in h.users]
            n, e = (sum(a[i] for a in ants) / len(ants) for i in (0, 1))
            return NavSolution(t, None, False, fix_age, h.label, quality, fix_age, math.inf,
                               self.ned_to_geodetic(n, e), bow_fix, stern_fix, h_acc,
                               len(h.users), conflict)
        own = self._own(t, h, n_rps, delta_rad)
        heading_age = max(0.0, t - h.t_s)
        age = max(fix_age, heading_age)
        pos = self.ned_to_geodetic(own.x_m, own.y_m) if own is not None else None
        valid = own is not None and age <= self.timeout_s and quality >= self.min_quality
        return NavSolution(t, own, valid, age, h.label, quality, fix_age, heading_age, pos,
                           bow_fix, stern_fix, h_acc, len(h.users), conflict)

    def _own(self, t: float, h: _Heading, n_rps: float, delta_rad: float) -> OwnShip | None:
        """OwnShip at the reference point from a heading and the antennas in use."""
        assert h.psi is not None
        fit = self._fit(h.label)
        t_h, psi_h, r = (h.t_s, h.psi, 0.0) if fit is None else fit
        dt_h = min(max(t - t_h, 0.0), self.heading_timeout_s)
        psi = psi_h + r * dt_h
        c, s = math.cos(psi), math.sin(psi)
        xs, ys, us, vs = [], [], [], []
        for rx in h.users:
            an, ae = self._antenna_ne(rx, t)
            # p_ref = p_antenna − R(ψ)·a, with a the antenna's body offset.
            xs.append(an - (c * rx.ant_x_m - s * rx.ant_y_m))
            ys.append(ae - (s * rx.ant_x_m + c * rx.ant_y_m))
            vel = self._velocity_of(rx, t)
            if vel is not None:
                u_a = c * vel[0] + s * vel[1]
                v_a = -s * vel[0] + c * vel[1]
                # v_antenna = v_ref + ω × a  ⇒  u = u_a + r·a_y,  v = v_a − r·a_x.
                us.append(u_a + r * rx.ant_y_m)
                vs.append(v_a - r * rx.ant_x_m)
        if not us:
            return None
        values = (sum(xs) / len(xs), sum(ys) / len(ys), wrap_2pi(psi) if math.isfinite(psi)
                  else math.nan, sum(us) / len(us), sum(vs) / len(vs), r)
        if not (all(math.isfinite(v) for v in values) and _finite(n_rps, delta_rad)):
            return None
        x, y, psi_w, u, v, r = values
        return OwnShip(t, x, y, psi_w, u, v, r, float(n_rps), float(delta_rad))
