"""The target to follow: chosen from the observations of one source and filtered into a track.

Pure and synchronous: the daemon calls `TargetTracker.update` with every `TargetObservation`
(plus own ship's NED position for radar range/bearing, and the navigator's geodetic → NED
function), and `TargetTracker.track` at the control step. Selection follows the config's
source: AIS by MMSI, radar by TTM target number, MAVLink by system id; an id of 0 means the
first one seen, forgotten after ``lose_after_s`` of silence (as ArduPilot's FOLL_SYSID). Other
ids are ignored for control but kept in a small table of contacts for telemetry. The chosen
target's reports go to `mpc.tracker.TargetFeed` (one measurement per fix, the source's
measurement model, the tracker of `[target] tracker`): the same feed `sitl run` uses, so
the evaluator and the daemon track the same way.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from autopilot.config import TargetConfig
from drivers.messages import TargetObservation
from mpc.tracker import SOURCE_PERIOD_S, SourceNoise, TargetFeed, TrackerParams
from mpc.types import TargetTrack

ToNed = Callable[[float, float], tuple[float, float] | None]
"""Geodetic (lat°, lon°) → NED (x, y) in m, None when it cannot (no origin yet)."""
ToGeodetic = Callable[[float, float], tuple[float, float, float] | None]
"""NED (x, y) in m → geodetic (lat°, lon°, alt m), None when it cannot."""

CONTACTS_MAX = 32


def source_period_s(target_cfg: TargetConfig) -> float:
    """The interval the configured source is expected to report at (s)."""
    if target_cfg.rate_hz > 0.0:
        return 1.0 / target_cfg.rate_hz
    return SOURCE_PERIOD_S.get(target_cfg.source, 1.0)


def source_noise(target_cfg: TargetConfig) -> SourceNoise:
    """The configured source's measurement noise (its defaults where the config gives 0)."""
    return SourceNoise.for_source(
        target_cfg.source, position_std_m=target_cfg.position_sigma_m,
        range_std_m=target_cfg.range_sigma_m,
        bearing_std_rad=math.radians(target_cfg.bearing_sigma_deg),
        velocity_std_mps=target_cfg.velocity_sigma_mps)


@dataclass(frozen=True, slots=True)
class Contact:
    """One vessel heard from, for telemetry: its id, when it was last heard, what it said."""

    target_id: str
    source: str
    last_t: float
    count: int
    name: str | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    range_m: float | None = None
    bearing_rad: float | None = None


def normalise_id(target_id: object) -> str | None:
    """An id as compared: stripped text, numbers without leading zeros; None for 0/empty."""
    text = str(target_id).strip() if target_id is not None else ""
    if text.isdigit():
        text = str(int(text))
    return None if text in ("", "0") else text


def _finite(*values: object) -> bool:
    """True if every value is a real, finite number."""
    return all(not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v)
               for v in values)


class TargetTracker:
    """Select the target among the observations and keep its filtered track."""

    def __init__(
        self,
        target_cfg: TargetConfig,
        filter_params: TrackerParams | None = None,
        lose_after_s: float = 10.0,
        *,
        to_ned: ToNed | None = None,
        to_geodetic: ToGeodetic | None = None,
    ) -> None:
        """Track the configured source with its noise; ``filter_params`` tunes the IMM (when
        ``[target] tracker`` is "imm")."""
        self.cfg = target_cfg
        self.source = target_cfg.source
        self.lose_after_s = lose_after_s
        self._to_ned = to_ned
        self._to_geodetic = to_geodetic
        self._params = filter_params
        self._noise = source_noise(target_cfg)
        self.period_s = source_period_s(target_cfg)
        """The source's expected report interval (config ``rate_hz``, else its default)."""
        configured = {"ais": target_cfg.mmsi, "radar": target_cfg.radar_target,
                      "mavlink": target_cfg.follow_sysid}.get(self.source, 0)
        self._follow = normalise_id(configured)
        self._selected: str | None = self._follow
        self._filter = self._new_feed()
        self._contacts: dict[str, Contact] = {}
        self.accepted = 0
        """Observations of the target taken by the filter."""
        self._rejected = 0
        self._resets = 0
        self._filter_rejected = 0
        self.ignored = 0
        """Observations of other ids or other sources."""
        self.switches = 0
        """Times the followed id changed (first seen, forgotten, DO_FOLLOW)."""

    def _new_feed(self) -> TargetFeed:
        return TargetFeed(self.source, self._noise, self._params, period_s=self.period_s,
                          tracker=self.cfg.tracker, weave=self.cfg.weave)

    # ---- selection -----------------------------------------------------------------------

    @property
    def target_id(self) -> str | None:
        """The id being followed now (None while waiting for the first one seen)."""
        return self._selected

    @property
    def follow_id(self) -> str | None:
        """The id asked for (config or DO_FOLLOW); None means the first one seen."""
        return self._follow

    def set_follow_id(self, target_id: int | str | None) -> None:
        """Follow this id from now on (DO_FOLLOW); 0/None goes back to the first one seen."""
        wanted = normalise_id(target_id)
        self._follow = wanted
        if wanted is not None and wanted != self._selected:
            self._select(wanted)

    def _select(self, target_id: str | None) -> None:
        """Start over on another id: a fresh filter, the old one's counts kept."""
        self._resets += self._filter.tracker.counts.restarts
        self._filter_rejected += self._filter.tracker.counts.rejected
        self._filter = self._new_feed()
        self._selected = target_id
        self.switches += 1

    @property
    def contacts(self) -> list[Contact]:
        """Everyone heard from on this source, most recent first (at most CONTACTS_MAX)."""
        return sorted(self._contacts.values(), key=lambda c: c.last_t, reverse=True)

    def _remember(self, obs: TargetObservation, target_id: str) -> None:
        """Record a contact in the table, dropping the longest-silent when it is full."""
        old = self._contacts.get(target_id)
        lat, lon = (obs.lat_deg, obs.lon_deg) if _finite(obs.lat_deg, obs.lon_deg) else (
            (old.lat_deg, old.lon_deg) if old else (None, None))
        self._contacts[target_id] = Contact(
            target_id, obs.source, obs.t, (old.count if old else 0) + 1,
            obs.name if isinstance(obs.name, str) and obs.name else (old.name if old else None),
            lat, lon,
            obs.range_m if _finite(obs.range_m) else None,
            obs.bearing_rad if _finite(obs.bearing_rad) else None,
        )
        if len(self._contacts) > CONTACTS_MAX:
            # Never the followed one: its last time is what "forgotten after silence" reads.
            others = [c for c in self._contacts.values() if c.target_id != self._selected]
            del self._contacts[min(others, key=lambda c: c.last_t).target_id]

    def _heard_s(self, target_id: str | None) -> float:
        """When an id was last heard from (-inf if never)."""
        contact = self._contacts.get(target_id) if target_id is not None else None
        return contact.last_t if contact is not None else -math.inf

    # ---- input ---------------------------------------------------------------------------

    def update(
        self,
        obs: TargetObservation,
        own_xy: tuple[float, float] | None = None,
        to_ned: ToNed | None = None,
    ) -> bool:
        """Take one observation; return True if it updated the target's track."""
        if (not isinstance(obs, TargetObservation) or not _finite(obs.t)
                or obs.source != self.source):
            self.ignored += 1
            return False
        target_id = normalise_id(obs.target_id)
        if target_id is None:
            self._rejected += 1
            return False
        if self._follow is None and (
            self._selected is None
            # The first-seen target went silent for lose_after_s: forget it, take this one.
            or (target_id != self._selected
                and obs.t - self._heard_s(self._selected) > self.lose_after_s)
        ):
            self._select(target_id)
        self._remember(obs, target_id)
        if target_id != self._selected:
            self.ignored += 1
            return False
        if not self._usable(obs, own_xy, to_ned or self._to_ned):
            self._rejected += 1
            return False
        ok = self._filter.update(obs, own_xy, to_ned or self._to_ned)
        if ok:
            self.accepted += 1
        return ok

    def needs_own_position(self, obs: TargetObservation) -> bool:
        """True if `update` uses own ship's position for ``obs``: a radar's range and
        bearing are from own ship, and a radar's TLL takes its polar error from the range
        (mpc.tracker.TargetFeed.measurement); an AIS or MAVLink position needs none."""
        return obs.range_m is not None or obs.bearing_rad is not None or self.source == "radar"

    @staticmethod
    def _usable(obs: TargetObservation, own_xy: tuple[float, float] | None,
                to_ned: ToNed | None) -> bool:
        """False for a report whose position cannot be used (absurd, or nothing to place it)."""
        if obs.lat_deg is not None or obs.lon_deg is not None:
            lat, lon = obs.lat_deg, obs.lon_deg
            return (to_ned is not None and lat is not None and lon is not None
                    and _finite(lat, lon) and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0)
        if obs.range_m is not None or obs.bearing_rad is not None:
            rng, brg = obs.range_m, obs.bearing_rad
            return (own_xy is not None and rng is not None and brg is not None
                    and _finite(rng, brg, *own_xy) and 0.0 <= rng <= 1.0e6)
        return True  # a static report (a name): heard, nothing to track

    # ---- output --------------------------------------------------------------------------

    @property
    def rejected(self) -> int:
        """Observations of the target refused: unusable, out of order, or outside the gate."""
        return (self._rejected + self._filter_rejected + self._filter.tracker.counts.rejected
                + self._filter.unusable)

    @property
    def resets(self) -> int:
        """Times the track restarted on a target the gate kept refusing (mpc.tracker)."""
        return self._resets + self._filter.tracker.counts.restarts

    @property
    def duplicates(self) -> int:
        """Reports dropped as a second sentence of one fix (a sweep's TLL after its TTM)."""
        return self._filter.duplicates

    def age_s(self, t: float) -> float:
        """Seconds since the target's last accepted observation (inf if none)."""
        if not self._filter.tracker.started or not _finite(t):
            return math.inf
        return max(0.0, t - self._filter.tracker.last_update_s)

    def valid(self, t: float) -> bool:
        """True while the target has been seen within ``lose_after_s``."""
        return self.age_s(t) <= self.lose_after_s

    def track(self, t: float, *, with_forecast: bool = True) -> TargetTrack | None:
        """The filtered target at t, None before the first fix or once lost; without its
        forecast where the caller reads only the state (telemetry: the forecast is the
        tracker's costliest step, docs/evaluation.md, and the streams tick at 20 Hz)."""
        if not self.valid(t):
            return None
        tr = self._filter.track(t, with_forecast=with_forecast)
        if tr is None:
            return None
        values = (tr.t_s, tr.x_m, tr.y_m, tr.course_rad, tr.speed_mps, tr.speed_rate_mps2,
                  tr.turn_rate_rad_s)
        fc = tr.forecast
        finite = (_finite(*values) and all(_finite(*row) for row in tr.covariance or ())
                  and (fc is None or bool(np.isfinite(fc.x_m).all() and np.isfinite(fc.y_m).all()
                                          and np.isfinite(fc.pos_cov).all())))
        return tr if finite else None

    def lat_lon(
        self, t: float, to_geodetic: ToGeodetic | None = None
    ) -> tuple[float, float] | None:
        """The filtered target's latitude and longitude at t, for telemetry."""
        convert = to_geodetic or self._to_geodetic
        tr = self.track(t, with_forecast=False)
        if tr is None or convert is None:
            return None
        geo = convert(tr.x_m, tr.y_m)
        return (geo[0], geo[1]) if geo is not None and _finite(geo[0], geo[1]) else None
