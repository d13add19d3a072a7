"""u-blox UBX NAV-PVT and NAV-RELPOSNED ⇄ GNSS messages, through pyubx2.

Decoding: `decode_ubx_frame` turns one checksum-verified frame into messages (framing and
the checksum check live in `drivers.framing`; the mixed NMEA + UBX stream decoder is
`drivers.gnss.GnssDecoder`). Encoding builds real frames with ``pyubx2.UBXMessage``.

NAV-PVT gives a position and a velocity when ``gnssFixOk`` is set, ``fixType`` is 2-D,
3-D or GNSS+DR and ``invalidLlh`` is clear. An absurd field (a latitude beyond ±90°, a
speed that disagrees with its own N/E components) refuses the whole epoch: position and
velocity together. Quality: ``carrSoln`` 2 → RTK_FIXED,
1 → RTK_FLOAT, else ``diffSoln`` → DGPS, else SINGLE. NAV-PVT has no HDOP (hdop=None).

NAV-RELPOSNED (version 1, F9 moving base) gives a heading when ``gnssFixOK``,
``relPosValid`` and ``relPosHeadingValid`` are set and ``carrSoln`` is float or fixed.
Version 0 (M8P) carries no heading and decodes to nothing.
"""

from __future__ import annotations

import math

from pyubx2 import GET, UBXMessage, UBXReader

from drivers.errors import DecodeError, InvalidValueError, UnsupportedMessageError
from drivers.messages import (
    FixQuality,
    GnssHeading,
    GnssMessage,
    GnssPosition,
    GnssVelocity,
    angle_from_deg,
    deg_0_360,
)

NAV_PVT = (0x01, 0x07)
NAV_RELPOSNED = (0x01, 0x3C)
_FIX_TYPES_WITH_POSITION = (2, 3, 4)  # 2-D, 3-D, GNSS + dead reckoning
_SPEED_AGREE_MPS = 0.05
"""How far NAV-PVT's gSpeed may be from |(velN, velE)| (both mm/s, rounded) plus 5 %."""


def _quality(carr_soln: int, diff_soln: int) -> FixQuality:
    """FixQuality from UBX carrSoln / diffSoln flags."""
    if carr_soln == 2:
        return FixQuality.RTK_FIXED
    if carr_soln == 1:
        return FixQuality.RTK_FLOAT
    return FixQuality.DGPS if diff_soln else FixQuality.SINGLE


def _decode_nav_pvt(msg: UBXMessage, t: float, receiver: str) -> list[GnssMessage]:
    """NAV-PVT → GnssPosition + GnssVelocity when the receiver has a valid fix."""
    if not msg.gnssFixOk or msg.fixType not in _FIX_TYPES_WITH_POSITION or msg.invalidLlh:
        return []
    fix_time = None
    if msg.validTime:
        fix_time = (msg.hour * 3600 + msg.min * 60 + msg.second + msg.nano * 1e-9) % 86400.0
    position = GnssPosition(
        t=t,
        receiver=receiver,
        lat_deg=float(msg.lat),
        lon_deg=float(msg.lon),
        alt_m=msg.hMSL / 1000.0,
        quality=_quality(msg.carrSoln, msg.diffSoln),
        num_sats=int(msg.numSV),
        hdop=None,
        fix_time_s=fix_time,
        h_acc_m=msg.hAcc / 1000.0,
        v_acc_m=msg.vAcc / 1000.0,
    )
    sog = msg.gSpeed / 1000.0
    vel_ne = math.hypot(msg.velN, msg.velE) / 1000.0
    if abs(vel_ne - sog) > _SPEED_AGREE_MPS + 0.05 * sog:  # one epoch, two speeds: neither
        raise InvalidValueError(f"NAV-PVT gSpeed {sog:g} m/s but velN/velE give {vel_ne:g} m/s")
    velocity = GnssVelocity(
        t=t,
        receiver=receiver,
        sog_mps=sog,
        cog_rad=angle_from_deg(float(msg.headMot), "headMot"),
        vel_n_mps=msg.velN / 1000.0,
        vel_e_mps=msg.velE / 1000.0,
        speed_acc_mps=msg.sAcc / 1000.0,
    )
    return [position, velocity]


def _decode_nav_relposned(msg: UBXMessage, t: float, receiver: str) -> list[GnssMessage]:
    """NAV-RELPOSNED (v1) → GnssHeading when the moving-base heading is valid."""
    if msg.version < 1:
        return []  # version 0 has no heading field
    if not (msg.gnssFixOK and msg.relPosValid and msg.relPosHeadingValid):
        return []
    if msg.carrSoln not in (1, 2):
        return []
    acc_heading = float(msg.accHeading)
    return [
        GnssHeading(
            t=t,
            receiver=receiver,
            heading_rad=angle_from_deg(float(msg.relPosHeading), "relPosHeading"),
            source="ubx-relposned",
            baseline_m=float(msg.relPosLength) / 100.0,  # cm, pyubx2 adds the 0.1 mm part
            quality=_quality(msg.carrSoln, 1),
            std_rad=math.radians(acc_heading) if acc_heading > 0 else None,
        )
    ]


def decode_ubx_frame(frame: bytes, t: float, receiver: str) -> list[GnssMessage]:
    """Decode one complete UBX frame; raise a `DecodeError` subclass if it is unusable."""
    ident = (frame[2], frame[3])
    if ident not in (NAV_PVT, NAV_RELPOSNED):
        raise UnsupportedMessageError(f"UBX class/id {ident[0]:#04x}/{ident[1]:#04x} not used")
    try:
        msg = UBXReader.parse(frame)
    except Exception as exc:  # pyubx2 raises several types on malformed payloads
        raise DecodeError(f"UBX frame rejected by pyubx2: {exc}") from exc
    if ident == NAV_PVT:
        return _decode_nav_pvt(msg, t, receiver)
    return _decode_nav_relposned(msg, t, receiver)


# ---------------------------------------------------------------------------- encoding


def _split_cm(value_m: float) -> tuple[int, float]:
    """Split metres into UBX whole centimetres and the 0.1 mm high-precision remainder (cm)."""
    total_cm = value_m * 100.0
    whole = int(total_cm)  # truncates toward zero, so the remainder keeps the sign
    return whole, round(total_cm - whole, 2)


def encode_nav_pvt(
    *,
    lat_deg: float,
    lon_deg: float,
    alt_m: float,
    quality: FixQuality,
    num_sats: int,
    vel_n_mps: float,
    vel_e_mps: float,
    vel_d_mps: float = 0.0,
    fix_time_s: float | None = None,
    itow_ms: int = 0,
    h_acc_m: float = 0.02,
    v_acc_m: float = 0.03,
    s_acc_mps: float = 0.05,
    pdop: float = 1.0,
) -> bytes:
    """Build a NAV-PVT frame with pyubx2; quality NONE gives a no-fix report."""
    has_fix = quality != FixQuality.NONE
    g_speed = math.hypot(vel_n_mps, vel_e_mps)
    head_mot = deg_0_360(math.atan2(vel_e_mps, vel_n_mps), 5) if g_speed > 0 else 0.0
    time_fields: dict[str, int] = {}
    if fix_time_s is not None:
        whole = math.floor(fix_time_s)
        time_fields = {
            "validTime": 1,
            "hour": (whole // 3600) % 24,
            "min": (whole // 60) % 60,
            "second": whole % 60,
            "nano": round((fix_time_s - whole) * 1e9),
        }
    msg = UBXMessage(
        "NAV",
        "NAV-PVT",
        GET,
        iTOW=itow_ms,
        fixType=3 if has_fix else 0,
        gnssFixOk=int(has_fix),
        diffSoln=int(quality in (FixQuality.DGPS, FixQuality.RTK_FLOAT, FixQuality.RTK_FIXED)),
        carrSoln={FixQuality.RTK_FLOAT: 1, FixQuality.RTK_FIXED: 2}.get(quality, 0),
        numSV=num_sats,
        lat=lat_deg if has_fix else 0.0,
        lon=lon_deg if has_fix else 0.0,
        height=round(alt_m * 1000.0),
        hMSL=round(alt_m * 1000.0),
        hAcc=round(h_acc_m * 1000.0),
        vAcc=round(v_acc_m * 1000.0),
        sAcc=round(s_acc_mps * 1000.0),
        velN=round(vel_n_mps * 1000.0),
        velE=round(vel_e_mps * 1000.0),
        velD=round(vel_d_mps * 1000.0),
        gSpeed=round(g_speed * 1000.0),
        headMot=head_mot,
        pDOP=pdop,
        **time_fields,
    )
    return msg.serialize()


def encode_nav_relposned(
    *,
    heading_rad: float | None,
    baseline_m: float,
    quality: FixQuality = FixQuality.RTK_FIXED,
    rel_down_m: float = 0.0,
    itow_ms: int = 0,
    acc_heading_rad: float = math.radians(0.2),
) -> bytes:
    """Build a version-1 NAV-RELPOSNED frame; heading None clears relPosHeadingValid."""
    heading = 0.0 if heading_rad is None else heading_rad
    north_cm, north_hp = _split_cm(baseline_m * math.cos(heading))
    east_cm, east_hp = _split_cm(baseline_m * math.sin(heading))
    down_cm, down_hp = _split_cm(rel_down_m)
    length_cm, length_hp = _split_cm(math.sqrt(baseline_m**2 + rel_down_m**2))
    has_fix = quality != FixQuality.NONE
    msg = UBXMessage(
        "NAV",
        "NAV-RELPOSNED",
        GET,
        version=1,
        iTOW=itow_ms,
        relPosN=north_cm,
        relPosE=east_cm,
        relPosD=down_cm,
        relPosLength=length_cm,
        relPosHeading=0.0 if heading_rad is None else deg_0_360(heading, 5),
        _HPrelPosN=north_hp,
        _HPrelPosE=east_hp,
        _HPrelPosD=down_hp,
        _HPrelPosLength=length_hp,
        accHeading=math.degrees(acc_heading_rad),
        gnssFixOK=int(has_fix),
        diffSoln=int(has_fix),
        relPosValid=int(has_fix),
        carrSoln={FixQuality.RTK_FLOAT: 1, FixQuality.RTK_FIXED: 2}.get(quality, 0),
        isMoving=1,
        relPosHeadingValid=int(heading_rad is not None and has_fix),
    )
    return msg.serialize()
