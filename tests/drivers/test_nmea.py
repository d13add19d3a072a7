"""NMEA 0183 GNSS codec against published sentences, bad input, and its own encoders.

Sources of the known-good sentences (checksums as published):
- pynmea2's own tests (github.com/Knio/pynmea2, test/test_types.py): GGA, RMC, GST.
- The classic VTG example of the NMEA 0183 references (gpsd "NMEA Revealed"):
  ``$GPVTG,054.7,T,034.4,M,005.5,N,010.2,K*48``.
- InvernessPark.Utilities.NMEA unit tests (github.com/elstepherino/InvernessPark.Utilities.NMEA):
  HDT, GST (GN talker), VTG with mode indicator.
- millipede-caster tests (github.com/pbeyssac/millipede-caster, caster/tests.c): real RTK
  fixed (quality 4) and float (quality 5) GGA.
- osgar tests (github.com/robotika/osgar, osgar/drivers/test_gps.py): a DGPS GGA.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import pynmea2
import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.framing import render_nmea, render_talker_sentence
from drivers.messages import (
    KNOT_MPS,
    FixQuality,
    GnssAccuracy,
    GnssHeading,
    GnssPosition,
    GnssVelocity,
)
from drivers.nmea import (
    NmeaDecoder,
    encode_gga,
    encode_gst,
    encode_hdt,
    encode_rmc,
    encode_vtg,
    format_time,
)

GGA_PYNMEA2 = b"$GPGGA,184353.07,1929.045,S,02410.506,E,1,04,2.6,100.00,M,-33.9,M,,0000*6D\r\n"
GGA_RTK_FIXED = (
    b"$GNGGA,205655.60,4849.4770477,N,00220.6693234,E,4,12,0.63,60.806,M,46.188,M,14.6,0000*6E\r\n"
)
GGA_RTK_FLOAT = (
    b"$GNGGA,104710.00,4832.5844943,N,00229.8320136,E,5,12,0.84,80.418,M,46.332,M,1.0,0000*5A\r\n"
)
GGA_DGPS = (
    b"$GNGGA,190615.40,5007.70786799,N,01422.49430110,E,2,09,1.9,290.1985,M,45.0552,M,01,0533*73"
    b"\r\n"
)
GGA_NO_FIX = b"$GNGGA,,,,,,0,00,99.99,,,,,,*56\r\n"
RMC_PYNMEA2 = b"$GPRMC,225446,A,4916.45,N,12311.12,W,000.5,054.7,191194,020.3,E*68\r\n"
VTG_CLASSIC = b"$GPVTG,054.7,T,034.4,M,005.5,N,010.2,K*48\r\n"
VTG_MODE = b"$GNVTG,134.395,T,134.395,M,0.019,N,0.035,K,A*33\r\n"
HDT_INVERNESS = b"$GPHDT,75.5664,T*36\r\n"
GST_PYNMEA2 = b"$GPGST,172814.0,0.006,0.023,0.020,273.6,0.023,0.020,0.031*6A\r\n"
GST_GN = b"$GNGST,143333.00,7.38,1.49,1.30,68.1409,1.47,1.33,2.07*4A\r\n"

ALL_GOOD = (
    GGA_PYNMEA2 + GGA_RTK_FIXED + GGA_RTK_FLOAT + GGA_DGPS + RMC_PYNMEA2 + VTG_CLASSIC
    + VTG_MODE + HDT_INVERNESS + GST_PYNMEA2 + GST_GN
)


def _one(data: bytes, t: float = 5.0) -> object:
    """Decode ``data`` with a fresh decoder and return its only message."""
    messages = NmeaDecoder("bow").feed(data, t)
    assert len(messages) == 1, messages
    return messages[0]


def test_gga_from_pynmea2_tests() -> None:
    """pynmea2's GGA example decodes to the published position, quality and time."""
    msg = _one(GGA_PYNMEA2)
    assert isinstance(msg, GnssPosition)
    assert msg.t == 5.0 and msg.receiver == "bow"
    assert msg.lat_deg == pytest.approx(-(19 + 29.045 / 60))
    assert msg.lon_deg == pytest.approx(24 + 10.506 / 60)
    assert msg.alt_m == 100.0
    assert msg.quality == FixQuality.SINGLE
    assert msg.num_sats == 4
    assert msg.hdop == 2.6
    assert msg.fix_time_s == pytest.approx(18 * 3600 + 43 * 60 + 53.07)


@pytest.mark.parametrize(
    ("sentence", "quality", "lat"),
    [
        (GGA_RTK_FIXED, FixQuality.RTK_FIXED, 48 + 49.4770477 / 60),
        (GGA_RTK_FLOAT, FixQuality.RTK_FLOAT, 48 + 32.5844943 / 60),
        (GGA_DGPS, FixQuality.DGPS, 50 + 7.70786799 / 60),
    ],
)
def test_gga_quality_digits(sentence: bytes, quality: FixQuality, lat: float) -> None:
    """Real receiver GGA with quality 4, 5 and 2 map to RTK_FIXED, RTK_FLOAT and DGPS."""
    msg = _one(sentence)
    assert isinstance(msg, GnssPosition)
    assert msg.quality == quality
    assert msg.lat_deg == pytest.approx(lat, abs=1e-9)


def test_gga_without_fix_gives_no_position() -> None:
    """A quality-0 GGA is a valid sentence but yields no position."""
    decoder = NmeaDecoder("bow")
    assert decoder.feed(GGA_NO_FIX, 1.0) == []
    assert decoder.frames_ok == 1 and decoder.bad_frames == 0


def test_rmc_vtg_velocity() -> None:
    """RMC and VTG give speed over ground in m/s and course in radians."""
    rmc = _one(RMC_PYNMEA2)
    assert isinstance(rmc, GnssVelocity)
    assert rmc.sog_mps == pytest.approx(0.5 * KNOT_MPS)
    assert rmc.cog_rad == pytest.approx(math.radians(54.7))
    assert rmc.vel_n_mps is None
    vtg = _one(VTG_CLASSIC)
    assert isinstance(vtg, GnssVelocity)
    assert vtg.sog_mps == pytest.approx(10.2 / 3.6)
    assert vtg.cog_rad == pytest.approx(math.radians(54.7))


def test_hdt_and_gst() -> None:
    """HDT gives a true heading; GST gives north/east/altitude standard deviations."""
    hdt = _one(HDT_INVERNESS)
    assert isinstance(hdt, GnssHeading)
    assert hdt.heading_rad == pytest.approx(math.radians(75.5664))
    assert hdt.source == "hdt" and hdt.baseline_m is None
    gst = _one(GST_PYNMEA2)
    assert isinstance(gst, GnssAccuracy)
    assert (gst.std_north_m, gst.std_east_m, gst.std_alt_m) == (0.023, 0.020, 0.031)


def test_stream_in_random_chunks_gives_every_message() -> None:
    """All published sentences decode the same whether fed whole or one byte at a time."""
    whole = NmeaDecoder("bow").feed(ALL_GOOD, 1.0)
    decoder = NmeaDecoder("bow")
    trickled = [m for i in range(len(ALL_GOOD)) for m in decoder.feed(ALL_GOOD[i : i + 1], 1.0)]
    assert len(whole) == 10
    assert trickled == whole
    assert decoder.counters()["bad_frames"] == 0 and decoder.garbage_bytes == 0


def test_bad_checksum_is_counted_and_dropped() -> None:
    """A sentence with a wrong checksum yields nothing and counts as bad_checksum."""
    decoder = NmeaDecoder("bow")
    corrupted = GGA_PYNMEA2.replace(b"1929.045", b"1929.046")
    assert decoder.feed(corrupted + RMC_PYNMEA2, 1.0) != []
    assert decoder.bad_checksum == 1
    assert decoder.frames_ok == 1


def test_missing_checksum_is_rejected() -> None:
    """A sentence without ``*hh`` is never trusted."""
    decoder = NmeaDecoder("bow")
    assert decoder.feed(b"$GPHDT,75.5664,T\r\n", 1.0) == []
    assert decoder.bad_frames == 1


def test_garbage_and_truncation_resync() -> None:
    """Line noise and a sentence cut short are dropped, and the next sentence still decodes."""
    decoder = NmeaDecoder("bow")
    data = b"\x00\xff\x13noise" + GGA_PYNMEA2[:30] + b"\xfe" + HDT_INVERNESS
    data += GGA_PYNMEA2[:40] + GST_PYNMEA2  # a '$' inside a sentence: the first was cut
    messages = decoder.feed(data, 1.0)
    assert [type(m) for m in messages] == [GnssHeading, GnssAccuracy]
    assert decoder.bad_frames == 2
    assert decoder.garbage_bytes > 0


def test_overlong_line_is_dropped() -> None:
    """A 'sentence' longer than any receiver sends is dropped without buffering forever."""
    decoder = NmeaDecoder("bow")
    assert decoder.feed(b"$GPGGA," + b"1" * 1000, 1.0) == []
    assert decoder.bad_frames == 1
    assert len(decoder.feed(HDT_INVERNESS, 2.0)) == 1


def test_absurd_values_are_counted_not_emitted() -> None:
    """A checksummed sentence with an impossible value (heading 400°) yields no message."""
    decoder = NmeaDecoder("bow")
    line = "GPHDT,400.0,T"
    checksum = 0
    for ch in line:
        checksum ^= ord(ch)
    assert decoder.feed(f"${line}*{checksum:02X}\r\n".encode(), 1.0) == []
    assert decoder.bad_values == 1


def test_unsupported_sentences_are_counted() -> None:
    """Valid sentences we do not use (GSV) are counted as unsupported, not as errors."""
    decoder = NmeaDecoder("bow")
    gsv = b"$GPGSV,3,3,11,29,09,301,24,16,09,020,,36,,,*76\r\n"
    assert decoder.feed(gsv, 1.0) == []
    assert decoder.unsupported == 1 and decoder.bad_frames == 0


def test_encoders_produce_checksummed_crlf_sentences() -> None:
    """Every encoder emits ``$...*hh\\r\\n`` with the talker asked for."""
    sentences = [
        encode_gga(lat_deg=1, lon_deg=2, alt_m=3, quality=FixQuality.SINGLE, num_sats=5,
                   hdop=1.0, fix_time_s=0.0, talker="GP"),
        encode_rmc(lat_deg=1, lon_deg=2, sog_mps=1.0, cog_rad=0.5, fix_time_s=0.0, talker="GP"),
        encode_vtg(sog_mps=1.0, cog_rad=0.5, talker="GP"),
        encode_hdt(heading_rad=0.5, talker="GP"),
        encode_gst(std_north_m=0.1, std_east_m=0.2, std_alt_m=0.3, fix_time_s=0.0, talker="GP"),
    ]
    for s in sentences:
        assert s.startswith(b"$GP") and s.endswith(b"\r\n")
        body, checksum = s[1:-2].split(b"*")
        value = 0
        for byte in body:
            value ^= byte
        assert int(checksum, 16) == value


@pytest.mark.parametrize("talker", ["GP", "GN", "GL", "GA", "GB", "HE"])
def test_any_talker_is_accepted(talker: str) -> None:
    """Sentences from any talker (GPS, multi-GNSS, GLONASS, Galileo, BeiDou, gyro) decode."""
    msg = _one(encode_hdt(heading_rad=1.0, talker=talker))
    assert isinstance(msg, GnssHeading) and msg.heading_rad == pytest.approx(1.0, abs=1e-4)


def test_encode_gga_no_fix_decodes_to_nothing() -> None:
    """The simulator's no-fix GGA is accepted and yields no position, like a real receiver's."""
    data = encode_gga(lat_deg=0, lon_deg=0, alt_m=0, quality=FixQuality.NONE, num_sats=0,
                      hdop=None, fix_time_s=10.0)
    decoder = NmeaDecoder("bow")
    assert decoder.feed(data, 1.0) == [] and decoder.frames_ok == 1


def test_format_time_rounds_with_carry() -> None:
    """Times that round up to a new second, minute or day carry correctly."""
    assert format_time(59.999) == "000100.00"
    assert format_time(86399.999) == "000000.00"
    assert format_time(45296.25) == "123456.25"


lat_st = st.floats(-89.999, 89.999)
lon_st = st.floats(-179.999, 179.999)


@given(
    lat=lat_st,
    lon=lon_st,
    alt=st.floats(-100, 5000),
    quality=st.sampled_from([q for q in FixQuality if q != FixQuality.NONE]),
    sats=st.integers(0, 60),
    hdop=st.none() | st.floats(0, 99),
    fix_time=st.none() | st.floats(0, 86399.99),
)
def test_property_gga_round_trip(
    lat: float, lon: float, alt: float, quality: FixQuality, sats: int,
    hdop: float | None, fix_time: float | None,
) -> None:
    """encode_gga → decode gives the same fix (to the sentence's resolution)."""
    msg = _one(encode_gga(lat_deg=lat, lon_deg=lon, alt_m=alt, quality=quality, num_sats=sats,
                          hdop=hdop, fix_time_s=fix_time))
    assert isinstance(msg, GnssPosition)
    assert msg.lat_deg == pytest.approx(lat, abs=1e-8)
    assert msg.lon_deg == pytest.approx(lon, abs=1e-8)
    assert msg.alt_m == pytest.approx(alt, abs=1e-3)
    assert msg.quality == quality and msg.num_sats == sats
    assert (msg.hdop is None) == (hdop is None)
    if fix_time is not None:
        assert msg.fix_time_s is not None
        assert math.isclose(msg.fix_time_s, fix_time, abs_tol=0.006) or msg.fix_time_s < 0.01


angle_st = st.floats(0, 2 * math.pi, exclude_max=True)


@given(sog=st.floats(0, 60), cog=st.none() | angle_st, heading=angle_st)
def test_property_velocity_and_heading_round_trip(
    sog: float, cog: float | None, heading: float
) -> None:
    """RMC, VTG and HDT encode → decode preserve speed, course and heading."""
    for data in (encode_rmc(lat_deg=1, lon_deg=1, sog_mps=sog, cog_rad=cog, fix_time_s=1.0),
                 encode_vtg(sog_mps=sog, cog_rad=cog)):
        vel = _one(data)
        assert isinstance(vel, GnssVelocity)
        assert vel.sog_mps == pytest.approx(sog, abs=1e-3)
        if cog is None:
            assert vel.cog_rad is None
        else:
            assert vel.cog_rad is not None
            diff = (vel.cog_rad - cog + math.pi) % (2 * math.pi) - math.pi
            assert abs(diff) < 1e-3
    hdt = _one(encode_hdt(heading_rad=heading))
    assert isinstance(hdt, GnssHeading)
    diff = (hdt.heading_rad - heading + math.pi) % (2 * math.pi) - math.pi
    assert abs(diff) < 1e-4


def _assert_sane(messages: Sequence[object]) -> None:
    """Every decoded GNSS message holds finite, physically possible values."""
    for m in messages:
        for name in ("lat_deg", "lon_deg", "sog_mps", "cog_rad", "heading_rad"):
            value = getattr(m, name, None)
            if value is not None:
                assert math.isfinite(value)
        if isinstance(m, GnssPosition):
            assert abs(m.lat_deg) <= 90 and abs(m.lon_deg) <= 180
        if isinstance(m, GnssVelocity):
            assert 0 <= m.sog_mps <= 100


@given(st.binary(max_size=600), st.integers(1, 64))
def test_property_fuzz_random_bytes_never_raise(data: bytes, chunk: int) -> None:
    """Random bytes, in any chunking, never raise and never yield an absurd message."""
    decoder = NmeaDecoder("bow")
    out: list[object] = []
    for i in range(0, len(data), chunk):
        out.extend(decoder.feed(data[i : i + chunk], 1.0))
    _assert_sane(out)


@given(st.lists(st.sampled_from([GGA_PYNMEA2, RMC_PYNMEA2, HDT_INVERNESS, GST_GN]), max_size=6),
       st.binary(max_size=40), st.integers(0, 400))
def test_property_fuzz_mutated_sentences(parts: list[bytes], noise: bytes, at: int) -> None:
    """Good sentences with noise spliced in never raise and never yield an absurd message."""
    data = b"".join(parts)
    at = min(at, len(data))
    _assert_sane(NmeaDecoder("bow").feed(data[:at] + noise + data[at:], 1.0))


_READER_CASES = [
    "$GNGGA,120000.20,5046.8740736,N,00118.0740736,W,4,22,0.60,0.012,M,0.000,M,,*66",
    "$GPGGA,12x000,5046.87,N,00118.07,W,four,,abc,,M,,M,,*00",  # typed fields that refuse
    "$GPGGA,,,,,,0,,,,,,,,*00",  # empty typed fields
    "$GNRMC,120000.20,A,5046.8740736,N,00118.0740736,W,13.607,5.73,,,,R*45",
    "$GPRMC,120000,A,5046.87,N,00118.07,W,1e400,nan*00",  # short: no mode indicator
    "$GNVTG,5.73,T,,M,13.607,N,25.200,K,R*37",
    "$GPVTG,x,T,,M,1.5e,N,,K*00",
    "$GNGST,120000.20,0.021,0.015,0.015,0.0,0.015,0.015,0.022*4B",
    "$GNGST,120000.20,,,,,inf,-1,*00",
    "$GNHDT,123.456,T*00",
    "$GNHDT,,*00",
]


@pytest.mark.parametrize("line", _READER_CASES)
def test_field_reader_reads_what_pynmea2_attribute_access_reads(line: str) -> None:
    """Every field of the class, read at once, equals pynmea2's own attribute access."""
    import pynmea2

    from drivers.nmea import _FieldReader

    sentence = pynmea2.parse(line.split("*")[0], check=False)  # the odd ones carry no sum
    names = [f[1] for f in type(sentence).fields]
    got = _FieldReader(type(sentence), *names)(sentence)
    want = [getattr(sentence, n) for n in names]
    assert [type(v) for v in got] == [type(v) for v in want]
    assert [repr(v) for v in got] == [repr(v) for v in want]


# ---- the checksum checked before pynmea2 parses (drivers.framing.parse_nmea) ------------


def _xor(body: str) -> int:
    """NMEA 0183's checksum of a sentence body, written out."""
    out = 0
    for ch in body:
        out ^= ord(ch)
    return out


def _pynmea2_alone(line: str) -> tuple[str, object]:
    """What pynmea2 itself makes of a line with check=True: the sentence's class and data,
    or which of our error classes its error maps to (parse_nmea's mapping)."""
    import pynmea2

    from drivers.errors import ChecksumError, DecodeError, UnsupportedMessageError

    try:
        s = pynmea2.parse(line, check=True)
    except pynmea2.ChecksumError:
        return "error", ChecksumError
    except pynmea2.SentenceTypeError:
        return "error", UnsupportedMessageError
    except pynmea2.ParseError:
        return "error", DecodeError
    return type(s).__name__, list(s.data)


def _ours(line: str) -> tuple[str, object]:
    from drivers.errors import DecodeError
    from drivers.framing import parse_nmea

    try:
        s = parse_nmea(line)
    except DecodeError as exc:  # ChecksumError and UnsupportedMessageError are DecodeErrors
        return "error", type(exc)
    return type(s).__name__, list(s.data)


_GGA = "GNGGA,120000.00,5000.1234567,N,00100.7654321,E,4,12,0.70,1.234,M,0.000,M,,"


@pytest.mark.parametrize("line", [
    f"${_GGA}*{_xor(_GGA):02X}",                 # the usual form
    f"${_GGA}*{_xor(_GGA):02x}",                 # lower-case hex
    f"${_GGA}*{_xor(_GGA) ^ 1:02X}",             # a wrong checksum
    f"{_GGA}*{_xor(_GGA):02X}",                  # no '$'
    f"${_GGA}*{_xor(_GGA):02X} ",                # trailing blank
    f"${_GGA}**{_xor(_GGA):02X}",                # two '*'
    f"${_GGA}*G1",                               # not hex
    f"$GNXYZ,1,2*{_xor('GNXYZ,1,2'):02X}",       # a type pynmea2 does not know
])
def test_checksum_first_parse_is_pynmea2s(line: str) -> None:
    """The fast path gives pynmea2's own result, sentence or error, on every form."""
    assert _ours(line) == _pynmea2_alone(line)


@given(st.text(alphabet="$*,.0123456789ABCDEFGNPRMCVTSHabcdef ", min_size=1, max_size=60)
       .filter(lambda s: "*" in s))
def test_property_checksum_first_parse_is_pynmea2s(line: str) -> None:
    """Random lines with a '*': the same sentence or the same error as pynmea2 alone."""
    assert _ours(line) == _pynmea2_alone(line)


@given(st.sampled_from(["GNGGA,", "GPRMC,", "GNVTG,", "GNGST,", "GNHDT,", "GNXYZ,", "G"]),
       st.text(alphabet=",.0123456789NSEWAVMKT-", max_size=60), st.booleans(),
       st.sampled_from(["{:02X}", "{:02x}"]))
def test_property_checksummed_sentences_parse_as_pynmea2s(head: str, rest: str, right: bool,
                                                          fmt: str) -> None:
    """``$...*hh`` sentences, right or wrong checksum: the same as pynmea2 alone."""
    body = head + rest
    line = f"${body}*{fmt.format(_xor(body) if right else _xor(body) ^ 0x5A)}"
    assert _ours(line) == _pynmea2_alone(line)


@given(st.sampled_from(["GN", "GP", "RA", "II"]),
       st.sampled_from(["GGA", "RMC", "VTG", "HDT", "GST", "TTM", "TLL"]),
       st.lists(st.text(alphabet=" .-0123456789ABCNSEWTVMKQ", max_size=12), max_size=20))
def test_property_talker_sentences_render_as_pynmea2s(talker: str, kind: str,
                                                      fields: list[str]) -> None:
    """What the simulated devices send is pynmea2's own rendering of the same sentence:
    ``render_talker_sentence`` against the sentence object's ``render`` (checksum, '$',
    CR LF) and against `render_nmea` of it."""
    sentence = pynmea2.TalkerSentence.sentence_types[kind](talker, kind, fields)
    ours = render_talker_sentence(talker, kind, fields)
    assert ours == sentence.render(checksum=True, dollar=True, newline=True).encode("ascii")
    assert ours == render_nmea(sentence)


@given(st.binary(max_size=300))
def test_the_checksum_is_the_xor_of_every_byte(body: bytes) -> None:
    """nmea_checksum folds the bytes as one integer; it must be the plain byte-wise XOR,
    and pynmea2's own checksum over the same characters."""
    import functools
    import operator

    from drivers.framing import nmea_checksum

    assert nmea_checksum(body) == functools.reduce(operator.xor, body, 0)
    text = body.decode("latin-1")
    assert nmea_checksum(body) == pynmea2.NMEASentence.checksum(text)
