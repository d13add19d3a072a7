"""Radar / ARPA target sentences TTM and TLL ⇄ `TargetObservation`, through pynmea2.

pynmea2 has both sentence types (``pynmea2.TTM``, ``pynmea2.TLL``), so they are parsed
and rendered by it like the GNSS sentences.

TTM (tracked target message): target number, distance, bearing (T true / R relative),
speed, course (T true / R relative), CPA, units (N nautical miles & knots, K kilometres &
km/h, S statute miles & mph), name, status, reference, time, acquisition type.
A relative bearing is turned into a true one with own heading when the decoder has a
source for it (``own_heading_rad``); without one the sentence is unsupported. A relative
course/speed (relative motion vector) is not a target's own motion, so sog/cog are left
None. TLL (target latitude/longitude): target number, position, name, time, status.

Only targets being tracked are reported: status ``T`` (or empty, as some radars send).
``L`` (lost) and ``Q`` (acquiring) decode to nothing.
"""

from __future__ import annotations

from collections.abc import Callable

import pynmea2

from drivers.errors import DecodeError, UnsupportedMessageError
from drivers.framing import StreamDecoder, as_float, as_int, parse_nmea, render_talker_sentence
from drivers.messages import TargetObservation, angle_from_deg, deg_0_360, wrap_2pi
from drivers.nmea import format_dm, format_time, lat_lon_deg

UNIT_M = {"N": 1852.0, "K": 1000.0, "S": 1609.344}
"""TTM distance unit letter → metres (speed is the same unit per hour)."""
_TRACKING = ("T", "")

HeadingSource = Callable[[], float | None]


def _tracked(status: str) -> bool:
    """Whether a TTM/TLL status means the target is being tracked now."""
    return status in _TRACKING


class RadarSentenceDecoder:
    """Decodes TTM and TLL sentences one at a time."""

    def __init__(self, own_heading_rad: HeadingSource | None = None) -> None:
        """Use ``own_heading_rad()`` (true heading, or None) to resolve relative bearings."""
        self.own_heading_rad = own_heading_rad

    def decode(self, line: str, t: float) -> list[TargetObservation]:
        """Decode one TTM or TLL sentence; raise a `DecodeError` subclass if unusable."""
        sentence = parse_nmea(line)
        if isinstance(sentence, pynmea2.TTM):
            return self._ttm(sentence, t)
        if isinstance(sentence, pynmea2.TLL):
            return self._tll(sentence, t)
        raise UnsupportedMessageError(f"not a radar target sentence: {line[:6]!r}")

    def _ttm(self, s: pynmea2.TTM, t: float) -> list[TargetObservation]:
        """TTM → range/bearing (and true motion) observation of a tracked target."""
        if not _tracked(s.status):
            return []
        number = as_int(s.target_number, "target_number")
        unit_m = UNIT_M.get(s.dist_unit)
        if unit_m is None:
            raise DecodeError(f"TTM unit {s.dist_unit!r} is not N/K/S")
        if s.distance is None or s.bearing is None:
            return []
        bearing = angle_from_deg(as_float(s.bearing, "bearing"), "bearing")
        if s.brg_ref == "R":
            heading = self.own_heading_rad() if self.own_heading_rad is not None else None
            if heading is None:
                raise UnsupportedMessageError("relative TTM bearing and no own heading")
            bearing = wrap_2pi(bearing + heading)
        elif s.brg_ref != "T":
            raise DecodeError(f"TTM bearing reference {s.brg_ref!r} is not T/R")
        sog = cog = None
        if s.cog_unit == "T" and s.speed is not None and s.cog is not None:
            sog = as_float(s.speed, "speed") * unit_m / 3600.0
            cog = angle_from_deg(as_float(s.cog, "course"), "course")
        return [
            TargetObservation(
                t=t,
                source="radar",
                target_id=str(number),
                range_m=as_float(s.distance, "distance") * unit_m,
                bearing_rad=bearing,
                sog_mps=sog,
                cog_rad=cog,
                name=s.name.strip() or None,
            )
        ]

    def _tll(self, s: pynmea2.TLL, t: float) -> list[TargetObservation]:
        """TLL → lat/lon observation of a tracked target."""
        if not _tracked(s.target_status):
            return []
        number = as_int(s.target_number, "target_number")
        lat, lon = lat_lon_deg(s)
        return [
            TargetObservation(
                t=t,
                source="radar",
                target_id=str(number),
                lat_deg=lat,
                lon_deg=lon,
                name=s.target_name.strip() or None,
            )
        ]


class RadarDecoder(StreamDecoder[TargetObservation]):
    """Stateful decoder of a radar/ARPA NMEA byte stream into target observations."""

    def __init__(self, own_heading_rad: HeadingSource | None = None) -> None:
        """Resolve relative bearings with ``own_heading_rad()`` when given."""
        self.sentences = RadarSentenceDecoder(own_heading_rad)
        super().__init__(self.sentences.decode)


# ---------------------------------------------------------------------------- encoding


def encode_ttm(
    *,
    target_number: int,
    range_m: float,
    bearing_rad: float,
    sog_mps: float | None = None,
    cog_rad: float | None = None,
    units: str = "N",
    status: str = "T",
    name: str = "",
    fix_time_s: float | None = None,
    acquisition: str = "A",
    talker: str = "RA",
) -> bytes:
    """Encode a TTM sentence with true bearing and true course (CPA fields left empty)."""
    unit_m = UNIT_M[units]
    fields = [
        f"{target_number:02d}",
        f"{range_m / unit_m:.4f}",
        f"{deg_0_360(bearing_rad, 1):.1f}",
        "T",
        "" if sog_mps is None else f"{sog_mps * 3600.0 / unit_m:.2f}",
        "" if cog_rad is None else f"{deg_0_360(cog_rad, 1):.1f}",
        "T",
        "",
        "",
        units,
        name,
        status,
        "",
        format_time(fix_time_s),
        acquisition,
    ]
    return render_talker_sentence(talker, "TTM", fields)


def encode_tll(
    *,
    target_number: int,
    lat_deg: float,
    lon_deg: float,
    name: str = "",
    fix_time_s: float | None = None,
    status: str = "T",
    talker: str = "RA",
) -> bytes:
    """Encode a TLL sentence."""
    lat, south = format_dm(lat_deg, 2, 5)
    lon, west = format_dm(lon_deg, 3, 5)
    fields = [
        f"{target_number:02d}",
        lat,
        "S" if south else "N",
        lon,
        "W" if west else "E",
        name,
        format_time(fix_time_s),
        status,
        "",
    ]
    return render_talker_sentence(talker, "TLL", fields)
