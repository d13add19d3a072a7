"""UBX codec and the mixed NMEA + UBX GNSS decoder.

Literal frames are real receiver output published in the osgar tests
(github.com/robotika/osgar, osgar/drivers/test_gps.py): a NAV-PVT with an RTK float fix
near Prague (2018-04-26 15:59:29 UTC) and a version-0 NAV-RELPOSNED from the same epoch,
plus that file's mixed UBX + NMEA buffer. Their Fletcher checksums are verified here by
hand, independently of pyubx2.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pyubx2 import GET, UBXMessage

from drivers.gnss import GnssDecoder
from drivers.messages import FixQuality, GnssHeading, GnssPosition, GnssVelocity
from drivers.nmea import encode_gga, encode_hdt
from drivers.ubx import decode_ubx_frame, encode_nav_pvt, encode_nav_relposned

NAV_PVT_OSGAR = bytes.fromhex(
    "b56201075c0000260818e207041a0f3b1df7e9030000f51ae60b0343ea0e4060910894fae01dd2f104"
    "00ad4404002700000031000000eeffffff04000000e2ffffff12000000d56592012000000053cc2c00"
    "a20000001219263b00000000000000005703"
)
RELPOSNED_V0_OSGAR = bytes.fromhex(
    "b562013c28000000000000260818d90a00004eebffff5dffffff56d0d000f600000029010000ea01"
    "00000f0000002fc6"
)
GGA_OSGAR = b"$GNGGA,194535.40,5007.71276,N,01422.49206,E,1,12,0.80,284.6,M,44.3,M,,*42\r\n"


def fletcher(frame: bytes) -> bytes:
    """UBX 8-bit Fletcher checksum over class, id, length and payload (u-blox spec §3.4)."""
    ck_a = ck_b = 0
    for byte in frame[2:-2]:
        ck_a = (ck_a + byte) & 0xFF
        ck_b = (ck_b + ck_a) & 0xFF
    return bytes([ck_a, ck_b])


def test_literal_frames_have_valid_checksums() -> None:
    """The published frames' checksums verify with an independent Fletcher implementation."""
    for frame in (NAV_PVT_OSGAR, RELPOSNED_V0_OSGAR):
        assert frame[:2] == b"\xb5\x62"
        assert int.from_bytes(frame[4:6], "little") == len(frame) - 8
        assert fletcher(frame) == frame[-2:]


def test_nav_pvt_literal_frame() -> None:
    """The real NAV-PVT decodes to its RTK-float position, altitude, satellites and velocity."""
    pos, vel = decode_ubx_frame(NAV_PVT_OSGAR, 7.0, "bow")
    assert isinstance(pos, GnssPosition) and isinstance(vel, GnssVelocity)
    assert pos.lat_deg == pytest.approx(50.1283476)
    assert pos.lon_deg == pytest.approx(14.3745088)
    assert pos.alt_m == pytest.approx(279.725)
    assert pos.quality == FixQuality.RTK_FLOAT
    assert pos.num_sats == 14
    assert pos.hdop is None
    assert pos.fix_time_s == pytest.approx(15 * 3600 + 59 * 60 + 29 + 0.199629557)
    assert (vel.vel_n_mps, vel.vel_e_mps, vel.sog_mps) == (-0.018, 0.004, 0.018)
    assert vel.cog_rad == pytest.approx(math.radians(263.71541))
    assert pos.t == vel.t == 7.0


def test_relposned_v0_has_no_heading() -> None:
    """A version-0 NAV-RELPOSNED (no heading field) decodes cleanly to nothing."""
    decoder = GnssDecoder("bow")
    assert decoder.feed(RELPOSNED_V0_OSGAR, 1.0) == []
    assert decoder.frames_ok == 1


def test_osgar_mixed_buffer() -> None:
    """UBX frames followed by a GGA in one buffer: both protocols are found."""
    decoder = GnssDecoder("bow")
    messages = decoder.feed(NAV_PVT_OSGAR + RELPOSNED_V0_OSGAR + GGA_OSGAR, 1.0)
    assert [type(m) for m in messages] == [GnssPosition, GnssVelocity, GnssPosition]
    assert messages[2].lat_deg == pytest.approx(50 + 7.71276 / 60)  # type: ignore[union-attr]


def test_pyubx2_built_nav_pvt_quality_mapping() -> None:
    """NAV-PVT frames built directly with pyubx2 map fixType/carrSoln/diffSoln to FixQuality."""
    cases = [
        ({"carrSoln": 2, "diffSoln": 1}, FixQuality.RTK_FIXED),
        ({"carrSoln": 1, "diffSoln": 1}, FixQuality.RTK_FLOAT),
        ({"carrSoln": 0, "diffSoln": 1}, FixQuality.DGPS),
        ({"carrSoln": 0, "diffSoln": 0}, FixQuality.SINGLE),
    ]
    for flags, quality in cases:
        frame = UBXMessage("NAV", "NAV-PVT", GET, fixType=3, gnssFixOk=1, lat=10.0, lon=20.0,
                           numSV=9, **flags).serialize()
        pos, _ = decode_ubx_frame(frame, 0.0, "stern")
        assert isinstance(pos, GnssPosition)
        assert pos.quality == quality


@pytest.mark.parametrize(
    "fields",
    [
        {"fixType": 0, "gnssFixOk": 0},
        {"fixType": 3, "gnssFixOk": 0},
        {"fixType": 5, "gnssFixOk": 1},  # time only
        {"fixType": 3, "gnssFixOk": 1, "invalidLlh": 1},
    ],
)
def test_nav_pvt_without_valid_fix_gives_nothing(fields: dict[str, int]) -> None:
    """NAV-PVT without a usable position decodes to no message."""
    frame = UBXMessage("NAV", "NAV-PVT", GET, lat=10.0, lon=20.0, **fields).serialize()
    assert decode_ubx_frame(frame, 0.0, "bow") == []


def test_nav_pvt_absurd_latitude_is_counted() -> None:
    """A checksummed NAV-PVT claiming latitude 120° is a bad value, not a message."""
    frame = UBXMessage("NAV", "NAV-PVT", GET, fixType=3, gnssFixOk=1, lat=120.0).serialize()
    decoder = GnssDecoder("bow")
    assert decoder.feed(frame, 0.0) == []
    assert decoder.bad_values == 1


def test_relposned_heading_rules() -> None:
    """RELPOSNED v1 gives a heading only when valid and carrier-phase float or fixed."""
    fixed = decode_ubx_frame(
        encode_nav_relposned(heading_rad=math.radians(123.45678), baseline_m=1.5037), 0.0, "bow"
    )
    assert len(fixed) == 1 and isinstance(fixed[0], GnssHeading)
    heading = fixed[0]
    assert heading.heading_rad == pytest.approx(math.radians(123.45678), abs=1e-6)
    assert heading.baseline_m == pytest.approx(1.5037, abs=1e-4)
    assert heading.quality == FixQuality.RTK_FIXED and heading.source == "ubx-relposned"
    floating = decode_ubx_frame(encode_nav_relposned(
        heading_rad=1.0, baseline_m=1.0, quality=FixQuality.RTK_FLOAT), 0.0, "bow")
    assert floating[0].quality == FixQuality.RTK_FLOAT  # type: ignore[union-attr]
    for frame in (
        encode_nav_relposned(heading_rad=None, baseline_m=1.0),
        encode_nav_relposned(heading_rad=1.0, baseline_m=1.0, quality=FixQuality.DGPS),
    ):
        assert decode_ubx_frame(frame, 0.0, "bow") == []


def test_bad_checksum_and_false_sync_resync() -> None:
    """A corrupted frame is counted; a false sync inside noise does not hide the next frame."""
    good = encode_nav_relposned(heading_rad=1.0, baseline_m=1.0)
    corrupt = bytearray(good)
    corrupt[20] ^= 0xFF
    decoder = GnssDecoder("bow")
    noise = b"\xb5\x62\x01\x07\x10\x00abc"  # a header claiming 16 bytes, then real frames
    messages = decoder.feed(bytes(corrupt) + noise + good + GGA_OSGAR, 1.0)
    assert [type(m) for m in messages] == [GnssHeading, GnssPosition]
    assert decoder.bad_checksum == 2


def test_unsupported_ubx_messages_are_counted() -> None:
    """A valid UBX frame of a type we do not use (NAV-DOP) is unsupported, not an error."""
    decoder = GnssDecoder("bow")
    frame = UBXMessage("NAV", "NAV-DOP", GET, hDOP=0.8).serialize()
    assert decoder.feed(frame, 0.0) == []
    assert decoder.unsupported == 1 and decoder.bad_frames == 0


def test_interleaved_stream_fed_byte_by_byte() -> None:
    """NMEA and UBX interleaved and fed one byte at a time all decode, in order."""
    data = (
        encode_nav_pvt(lat_deg=1, lon_deg=2, alt_m=3, quality=FixQuality.RTK_FIXED, num_sats=20,
                       vel_n_mps=1.0, vel_e_mps=0.0)
        + encode_gga(lat_deg=1, lon_deg=2, alt_m=3, quality=FixQuality.RTK_FIXED, num_sats=20,
                     hdop=0.5, fix_time_s=1.0)
        + encode_nav_relposned(heading_rad=0.5, baseline_m=2.0)
        + encode_hdt(heading_rad=0.5)
    )
    decoder = GnssDecoder("bow")
    out = [m for i in range(len(data)) for m in decoder.feed(data[i : i + 1], 1.0)]
    assert [type(m) for m in out] == [GnssPosition, GnssVelocity, GnssPosition, GnssHeading,
                                      GnssHeading]
    assert decoder.counters() == {**decoder.counters(), "bad_frames": 0, "bad_checksum": 0,
                                  "garbage_bytes": 0}


@given(
    lat=st.floats(-89.9, 89.9),
    lon=st.floats(-179.9, 179.9),
    alt=st.floats(-100, 3000),
    quality=st.sampled_from([q for q in FixQuality if q != FixQuality.NONE]),
    vel_n=st.floats(-30, 30),
    vel_e=st.floats(-30, 30),
    fix_time=st.none() | st.floats(0, 86399.9),
)
def test_property_nav_pvt_round_trip(
    lat: float, lon: float, alt: float, quality: FixQuality, vel_n: float, vel_e: float,
    fix_time: float | None,
) -> None:
    """encode_nav_pvt → GnssDecoder gives back position, quality and velocity."""
    frame = encode_nav_pvt(lat_deg=lat, lon_deg=lon, alt_m=alt, quality=quality, num_sats=12,
                           vel_n_mps=vel_n, vel_e_mps=vel_e, fix_time_s=fix_time)
    pos, vel = GnssDecoder("bow").feed(frame, 3.0)
    assert isinstance(pos, GnssPosition) and isinstance(vel, GnssVelocity)
    assert pos.lat_deg == pytest.approx(lat, abs=2e-7)
    assert pos.lon_deg == pytest.approx(lon, abs=2e-7)
    assert pos.alt_m == pytest.approx(alt, abs=1e-3)
    assert pos.quality == quality
    assert vel.vel_n_mps == pytest.approx(vel_n, abs=1e-3)
    assert vel.vel_e_mps == pytest.approx(vel_e, abs=1e-3)
    assert vel.sog_mps == pytest.approx(math.hypot(vel_n, vel_e), abs=2e-3)
    if fix_time is None:
        assert pos.fix_time_s is None
    else:
        assert pos.fix_time_s == pytest.approx(fix_time, abs=1e-6)


@given(heading=st.floats(0, 2 * math.pi, exclude_max=True), baseline=st.floats(0.2, 50))
def test_property_relposned_round_trip(heading: float, baseline: float) -> None:
    """encode_nav_relposned → decode gives back heading and baseline length."""
    (msg,) = GnssDecoder("bow").feed(encode_nav_relposned(heading_rad=heading,
                                                          baseline_m=baseline), 1.0)
    assert isinstance(msg, GnssHeading)
    diff = (msg.heading_rad - heading + math.pi) % (2 * math.pi) - math.pi
    assert abs(diff) < 1e-6
    assert msg.baseline_m == pytest.approx(baseline, abs=2e-4)


@given(st.binary(max_size=800), st.integers(1, 100))
def test_property_fuzz_random_bytes_never_raise(data: bytes, chunk: int) -> None:
    """Random bytes through the mixed decoder never raise and never yield absurd values."""
    decoder = GnssDecoder("bow")
    for i in range(0, len(data), chunk):
        for m in decoder.feed(data[i : i + chunk], 1.0):
            if isinstance(m, GnssPosition):
                assert abs(m.lat_deg) <= 90 and abs(m.lon_deg) <= 180
            if isinstance(m, GnssVelocity):
                assert 0 <= m.sog_mps <= 100


@given(st.binary(min_size=1, max_size=30), st.integers(0, 200))
def test_property_fuzz_corrupted_frames(noise: bytes, at: int) -> None:
    """UBX frames with bytes overwritten never raise and never yield absurd values."""
    frame = bytearray(NAV_PVT_OSGAR + encode_nav_relposned(heading_rad=1.0, baseline_m=1.0))
    at = min(at, len(frame) - 1)
    frame[at : at + len(noise)] = noise
    for m in GnssDecoder("bow").feed(bytes(frame), 1.0):
        if isinstance(m, GnssPosition):
            assert abs(m.lat_deg) <= 90
