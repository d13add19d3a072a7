"""NMEA 0183 GNSS sentences (GGA, RMC, VTG, HDT, GST) ⇄ GNSS messages, through pynmea2.

Decoding: `decode_gnss_sentence` turns one checksummed sentence into messages; `NmeaDecoder`
does it for a byte stream. Any talker is accepted (GP, GN, GL, GA, HE, ...). A sentence
that reports no fix (GGA quality 0, RMC status V, VTG/RMC mode N, empty HDT/GST fields)
decodes to no message: the position simply goes stale, which navigation already watches.

GGA quality → `FixQuality`: 1 GPS and 3 PPS → SINGLE, 2 → DGPS, 4 → RTK_FIXED,
5 → RTK_FLOAT; 6 (dead reckoning), 7 (manual) and 8 (simulator) are not GNSS fixes.

Encoding (the simulator's side): ``encode_*`` build the sentence with pynmea2 and return
checksummed ``$...*hh\\r\\n`` bytes, so the simulator speaks exactly what a receiver does.
"""

from __future__ import annotations

import datetime as dt
import functools
import math
import re
from collections.abc import Callable

import pynmea2

from drivers.errors import DecodeError, InvalidValueError, UnsupportedMessageError
from drivers.framing import StreamDecoder, as_float, as_int, parse_nmea, render_talker_sentence
from drivers.messages import (
    KNOT_MPS,
    FixQuality,
    GnssAccuracy,
    GnssHeading,
    GnssMessage,
    GnssPosition,
    GnssVelocity,
    angle_from_deg,
    deg_0_360,
)

GGA_QUALITY = {
    1: FixQuality.SINGLE,
    2: FixQuality.DGPS,
    3: FixQuality.SINGLE,
    4: FixQuality.RTK_FIXED,
    5: FixQuality.RTK_FLOAT,
}
"""GGA fix-quality digit → FixQuality (digits not listed are not fixes)."""
_QUALITY_TO_GGA = {
    FixQuality.NONE: 0,
    FixQuality.SINGLE: 1,
    FixQuality.DGPS: 2,
    FixQuality.RTK_FIXED: 4,
    FixQuality.RTK_FLOAT: 5,
}
_QUALITY_TO_MODE = {  # NMEA 2.3+ FAA mode indicator
    FixQuality.NONE: "N",
    FixQuality.SINGLE: "A",
    FixQuality.DGPS: "D",
    FixQuality.RTK_FIXED: "R",
    FixQuality.RTK_FLOAT: "F",
}
_DM = re.compile(r"^(\d{1,3})([0-5]\d\.\d+)$")  # (d)ddmm.mmm with minutes < 60


def fix_time_of_day(value: object) -> float | None:
    """Seconds since UTC midnight of a pynmea2 timestamp field, or None if absent."""
    if value is None:
        return None
    if not isinstance(value, dt.time):
        raise DecodeError(f"timestamp {value!r} is not hhmmss.ss")
    return value.hour * 3600.0 + value.minute * 60.0 + value.second + value.microsecond * 1e-6


def lat_lon_deg(sentence: pynmea2.NMEASentence) -> tuple[float, float]:
    """Signed latitude and longitude of a pynmea2 LatLonFix sentence, checking their format."""
    return _lat_lon(sentence.lat, sentence.lat_dir, sentence.lon, sentence.lon_dir)


def _lat_lon(lat_dm: str, lat_dir: str, lon_dm: str, lon_dir: str) -> tuple[float, float]:
    """`lat_lon_deg` of the four fields, each read once (pynmea2's field access is not free).

    Degrees + minutes / 60, signed by the hemisphere: pynmea2's LatLonFix.latitude and
    longitude (nmea_utils.dm_to_sd), on the digits the format check has already split.
    """
    if lat_dir not in ("N", "S") or lon_dir not in ("E", "W"):
        raise DecodeError(f"hemisphere {lat_dir!r}/{lon_dir!r} is not N/S E/W")
    m_lat, m_lon = _DM.match(lat_dm), _DM.match(lon_dm)
    if not (m_lat and m_lon):
        raise DecodeError(f"position {lat_dm!r},{lon_dm!r} is not ddmm.mmm")
    lat = float(m_lat[1]) + float(m_lat[2]) / 60
    lon = float(m_lon[1]) + float(m_lon[2]) / 60
    if lat_dir == "S":
        lat = -lat
    if lon_dir == "W":
        lon = -lon
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise InvalidValueError(f"position {lat:g}°, {lon:g}° outside ±90°, ±180°")
    return lat, lon


class _FieldReader:
    """Named fields of one pynmea2 sentence class, read as its attribute access reads them.

    ``NMEASentence.__getattr__`` looks the name up in the class's field table on every
    access (after Python's own lookup has failed); this does the lookup once, then for each
    field does what it does: the raw text, or for a typed field None when empty, the type
    applied to the text, and the text itself where the type refuses it.
    """

    __slots__ = ("_spec",)

    def __init__(self, cls: type[pynmea2.NMEASentence], *names: str) -> None:
        spec = []
        for name in names:
            i = cls.name_to_idx[name]
            field = cls.fields[i]
            spec.append((i, field[2] if len(field) >= 3 else None))
        self._spec = tuple(spec)

    def __call__(self, sentence: pynmea2.NMEASentence) -> list[object]:
        """The fields' values, in the order named."""
        data = sentence.data
        size = len(data)
        out: list[object] = []
        for i, kind in self._spec:
            v: object = data[i] if i < size else ""
            if kind is not None:
                if v == "":
                    v = None
                else:
                    try:  # noqa: SIM105 (contextlib.suppress costs a context per field)
                        v = kind(v)
                    except Exception:  # pynmea2 hands back the text (a bare except there)
                        pass
            out.append(v)
        return out


_GGA_FIELDS = _FieldReader(pynmea2.GGA, "gps_qual", "lat", "lat_dir", "lon", "lon_dir",
                           "horizontal_dil", "num_sats", "altitude", "timestamp")
_RMC_FIELDS = _FieldReader(pynmea2.RMC, "status", "mode_indicator", "lat", "lat_dir", "lon",
                           "lon_dir", "spd_over_grnd", "true_course")
_VTG_FIELDS = _FieldReader(pynmea2.VTG, "faa_mode", "spd_over_grnd_kmph", "spd_over_grnd_kts",
                           "true_track")
_HDT_FIELDS = _FieldReader(pynmea2.HDT, "heading", "hdg_true")
_GST_FIELDS = _FieldReader(pynmea2.GST, "std_dev_latitude", "std_dev_longitude",
                           "std_dev_altitude")


def _decode_gga(s: pynmea2.GGA, t: float, receiver: str) -> list[GnssMessage]:
    """GGA → GnssPosition when the receiver has a fix."""
    qual, lat_dm, lat_dir, lon_dm, lon_dir, hdil, sats, altitude, stamp = _GGA_FIELDS(s)
    quality = GGA_QUALITY.get(as_int(qual, "gps_qual"))
    if quality is None:
        return []
    lat, lon = _lat_lon(lat_dm, lat_dir, lon_dm, lon_dir)  # type: ignore[arg-type]
    hdop = as_float(hdil, "hdop") if hdil else None
    return [
        GnssPosition(
            t=t,
            receiver=receiver,
            lat_deg=lat,
            lon_deg=lon,
            alt_m=as_float(altitude, "altitude"),
            quality=quality,
            num_sats=as_int(sats, "num_sats") if sats else 0,
            hdop=hdop,
            fix_time_s=fix_time_of_day(stamp),
        )
    ]


def _velocity(
    t: float, receiver: str, speed: float | None, course: object
) -> list[GnssMessage]:
    """Build a GnssVelocity from a speed in m/s and a course in degrees (or None)."""
    if speed is None:
        return []
    cog = None if course is None else angle_from_deg(as_float(course, "course"), "course")
    return [GnssVelocity(t, receiver, speed, cog, None, None)]


def _decode_rmc(s: pynmea2.RMC, t: float, receiver: str) -> list[GnssMessage]:
    """RMC → GnssVelocity when the fix is valid (RMC's position is left to GGA).

    The position is still checked: an absurd field (latitude 400°) means the receiver's
    output cannot be trusted, so the whole sentence is refused, its velocity with it.
    """
    status, mode, lat, lat_dir, lon, lon_dir, sog, course = _RMC_FIELDS(s)
    if status != "A" or mode == "N":
        return []
    if lat or lon or lat_dir or lon_dir:
        _lat_lon(lat, lat_dir, lon, lon_dir)  # type: ignore[arg-type]
    if sog is None:
        return []
    speed = as_float(sog, "spd_over_grnd") * KNOT_MPS
    return _velocity(t, receiver, speed, course)


def _decode_vtg(s: pynmea2.VTG, t: float, receiver: str) -> list[GnssMessage]:
    """VTG → GnssVelocity unless the mode says the data are not valid."""
    mode, kmph, kts, track = _VTG_FIELDS(s)
    if mode == "N":
        return []
    if kmph is not None:
        speed: float | None = as_float(kmph, "speed_kmph") / 3.6
    elif kts is not None:
        speed = as_float(kts, "speed_kts") * KNOT_MPS
    else:
        speed = None
    return _velocity(t, receiver, speed, track)


def _decode_hdt(s: pynmea2.HDT, t: float, receiver: str) -> list[GnssMessage]:
    """HDT → GnssHeading when a heading is present."""
    heading_deg, ref = _HDT_FIELDS(s)
    if heading_deg is None:
        return []
    if ref not in ("T", ""):
        raise DecodeError(f"HDT reference {ref!r} is not T")
    heading = angle_from_deg(as_float(heading_deg, "heading"), "heading")
    return [GnssHeading(t, receiver, heading, "hdt", None)]


def _decode_gst(s: pynmea2.GST, t: float, receiver: str) -> list[GnssMessage]:
    """GST → GnssAccuracy when all three standard deviations are present."""
    values = _GST_FIELDS(s)
    if any(v is None for v in values):
        return []
    north, east, alt = (as_float(v, "std_dev") for v in values)
    return [GnssAccuracy(t, receiver, north, east, alt)]


_HANDLERS: dict[type, Callable[..., list[GnssMessage]]] = {
    pynmea2.GGA: _decode_gga,
    pynmea2.RMC: _decode_rmc,
    pynmea2.VTG: _decode_vtg,
    pynmea2.HDT: _decode_hdt,
    pynmea2.GST: _decode_gst,
}


def decode_gnss_sentence(line: str, t: float, receiver: str) -> list[GnssMessage]:
    """Decode one NMEA GNSS sentence; raise a `DecodeError` subclass if it is unusable."""
    sentence = parse_nmea(line)
    handler = _HANDLERS.get(type(sentence))
    if handler is None:
        raise UnsupportedMessageError(f"not a GNSS sentence this decoder uses: {line[:6]!r}")
    return handler(sentence, t, receiver)


class NmeaDecoder(StreamDecoder[GnssMessage]):
    """Stateful decoder of one receiver's NMEA byte stream into GNSS messages."""

    def __init__(self, receiver: str) -> None:
        """Decode sentences from the receiver named ``receiver`` (e.g. ``"bow"``)."""
        self.receiver = receiver
        super().__init__(lambda line, t: decode_gnss_sentence(line, t, receiver))


# ---------------------------------------------------------------------------- encoding


def format_dm(value_deg: float, deg_digits: int, decimals: int = 7) -> tuple[str, bool]:
    """Format |value| as NMEA (d)ddmm.mmmmmmm; also return whether it was negative."""
    scale = 10**decimals
    total = round(abs(value_deg) * 60.0 * scale)  # integer units of minutes/scale
    degrees, minutes = divmod(total, 60 * scale)
    text = f"{degrees:0{deg_digits}d}{minutes // scale:02d}.{minutes % scale:0{decimals}d}"
    return text, value_deg < 0


@functools.lru_cache(maxsize=4)  # a receiver stamps GGA, RMC and GST of one epoch alike
def format_time(fix_time_s: float | None) -> str:
    """Format seconds since UTC midnight as NMEA hhmmss.ss ('' for None)."""
    if fix_time_s is None:
        return ""
    cs = round(fix_time_s * 100.0) % 8_640_000
    hours, rem = divmod(cs, 360_000)
    minutes, rem = divmod(rem, 6000)
    return f"{hours:02d}{minutes:02d}{rem // 100:02d}.{rem % 100:02d}"


@functools.lru_cache(maxsize=4)  # GGA and RMC of one epoch carry the same position
def _lat_lon_fields(lat_deg: float, lon_deg: float) -> tuple[str, str, str, str]:
    """NMEA lat, N/S, lon, E/W fields."""
    lat, south = format_dm(lat_deg, 2)
    lon, west = format_dm(lon_deg, 3)
    return lat, "S" if south else "N", lon, "W" if west else "E"


def encode_gga(
    *,
    lat_deg: float,
    lon_deg: float,
    alt_m: float,
    quality: FixQuality,
    num_sats: int,
    hdop: float | None,
    fix_time_s: float | None,
    geoid_sep_m: float = 0.0,
    talker: str = "GN",
) -> bytes:
    """Encode a GGA sentence; quality NONE gives the empty-position no-fix form."""
    if quality == FixQuality.NONE:
        position: tuple[str, ...] = ("", "", "", "")
        alt, sep = "", ""
    else:
        position = _lat_lon_fields(lat_deg, lon_deg)
        alt, sep = f"{alt_m:.3f}", f"{geoid_sep_m:.3f}"
    fields = [
        format_time(fix_time_s),
        *position,
        str(_QUALITY_TO_GGA[quality]),
        f"{num_sats:02d}",
        "" if hdop is None else f"{hdop:.2f}",
        alt,
        "M",
        sep,
        "M",
        "",
        "",
    ]
    return render_talker_sentence(talker, "GGA", fields)


def encode_rmc(
    *,
    lat_deg: float,
    lon_deg: float,
    sog_mps: float,
    cog_rad: float | None,
    fix_time_s: float | None,
    date: dt.date | None = None,
    quality: FixQuality = FixQuality.SINGLE,
    talker: str = "GN",
) -> bytes:
    """Encode an RMC sentence (NMEA 2.3 form with mode indicator); NONE → status V."""
    valid = quality != FixQuality.NONE
    fields = [
        format_time(fix_time_s),
        "A" if valid else "V",
        *(_lat_lon_fields(lat_deg, lon_deg) if valid else ["", "", "", ""]),
        f"{sog_mps / KNOT_MPS:.3f}",
        "" if cog_rad is None else f"{deg_0_360(cog_rad, 2):.2f}",
        "" if date is None else f"{date.day:02d}{date.month:02d}{date.year % 100:02d}",  # %d%m%y
        "",
        "",
        _QUALITY_TO_MODE[quality],
    ]
    return render_talker_sentence(talker, "RMC", fields)


def encode_vtg(
    *,
    sog_mps: float,
    cog_rad: float | None,
    quality: FixQuality = FixQuality.SINGLE,
    talker: str = "GN",
) -> bytes:
    """Encode a VTG sentence with knots and km/h."""
    fields = [
        "" if cog_rad is None else f"{deg_0_360(cog_rad, 2):.2f}",
        "T",
        "",
        "M",
        f"{sog_mps / KNOT_MPS:.3f}",
        "N",
        f"{sog_mps * 3.6:.3f}",
        "K",
        _QUALITY_TO_MODE[quality],
    ]
    return render_talker_sentence(talker, "VTG", fields)


def encode_hdt(*, heading_rad: float | None, talker: str = "GN") -> bytes:
    """Encode an HDT sentence (None → empty heading, as receivers send without a solution)."""
    heading = "" if heading_rad is None else f"{deg_0_360(heading_rad, 3):.3f}"
    return render_talker_sentence(talker, "HDT", [heading, "T"])


def encode_gst(
    *,
    std_north_m: float,
    std_east_m: float,
    std_alt_m: float,
    fix_time_s: float | None,
    rms_m: float | None = None,
    talker: str = "GN",
) -> bytes:
    """Encode a GST sentence; the error ellipse is reported as north/east axes."""
    major, minor = max(std_north_m, std_east_m), min(std_north_m, std_east_m)
    orientation = 0.0 if std_north_m >= std_east_m else 90.0
    rms = math.hypot(std_north_m, std_east_m) if rms_m is None else rms_m
    fields = [
        format_time(fix_time_s),
        f"{rms:.3f}",
        f"{major:.3f}",
        f"{minor:.3f}",
        f"{orientation:.1f}",
        f"{std_north_m:.3f}",
        f"{std_east_m:.3f}",
        f"{std_alt_m:.3f}",
    ]
    return render_talker_sentence(talker, "GST", fields)
