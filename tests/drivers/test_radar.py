"""Radar TTM/TLL codec and the mixed AIS + radar target decoder.

Published sentences (checksums as published):
- go-nmea (github.com/adrianmo/go-nmea, ttm.go): ``$RATTM,02,1.43,170.5,T,0.16,264.4,T,1.42,
  36.9,N,,T,,,M*2A``.
- The Rust nmea crate (github.com/AeroRust/nmea, tests/all_supported_messages.rs), a TTM
  with name, time and acquisition type:
  ``$RATTM,01,0.2,190.8,T,12.1,109.7,T,0.1,0.5,N,TGT01,T,,100021.00,A*79``.
- Java Marine API (github.com/ktuukkan/marine-api, TLLSentence.java):
  ``$RATLL,01,3731.51052,N,02436.00000,E,TEST1,161617.88,T,*0C``.
- OpenCPN (its ARPA TLL handling comment): ``$RATLL,01,5603.370,N,01859.976,E,ALPHA,
  015200.36,T,*75``.
"""

from __future__ import annotations

import math

import pynmea2
import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.messages import KNOT_MPS, TargetObservation
from drivers.radar import RadarDecoder, encode_tll, encode_ttm
from drivers.targets import TargetDecoder

TTM_GO_NMEA = b"$RATTM,02,1.43,170.5,T,0.16,264.4,T,1.42,36.9,N,,T,,,M*2A\r\n"
TTM_NAMED = b"$RATTM,01,0.2,190.8,T,12.1,109.7,T,0.1,0.5,N,TGT01,T,,100021.00,A*79\r\n"
TLL_MARINEAPI = b"$RATLL,01,3731.51052,N,02436.00000,E,TEST1,161617.88,T,*0C\r\n"
TLL_OPENCPN = b"$RATLL,01,5603.370,N,01859.976,E,ALPHA,015200.36,T,*75\r\n"
AIS_TYPE1 = b"!AIVDM,1,1,,B,15NG6V0P01G?cFhE`R2IU?wn28R>,0*05\r\n"


def _checksummed(body: str) -> bytes:
    """Wrap an NMEA body as ``$body*hh\\r\\n``."""
    value = 0
    for ch in body:
        value ^= ord(ch)
    return f"${body}*{value:02X}\r\n".encode()


def test_pynmea2_has_ttm_and_tll() -> None:
    """pynmea2 parses both radar sentences itself, so no generic field mapping is needed."""
    assert isinstance(pynmea2.parse(TTM_GO_NMEA.decode().strip()), pynmea2.TTM)
    assert isinstance(pynmea2.parse(TLL_MARINEAPI.decode().strip()), pynmea2.TLL)


def test_ttm_published_examples() -> None:
    """TTM gives range in metres, true bearing, and the target's speed and course."""
    decoder = RadarDecoder()
    first, second = decoder.feed(TTM_GO_NMEA + TTM_NAMED, 3.0)
    assert (first.source, first.target_id, first.name) == ("radar", "2", None)
    assert first.range_m == pytest.approx(1.43 * 1852.0)
    assert first.bearing_rad == pytest.approx(math.radians(170.5))
    assert first.sog_mps == pytest.approx(0.16 * KNOT_MPS)
    assert first.cog_rad == pytest.approx(math.radians(264.4))
    assert first.lat_deg is None
    assert (second.target_id, second.name) == ("1", "TGT01")
    assert second.range_m == pytest.approx(0.2 * 1852.0)
    assert decoder.counters()["frames_ok"] == 2


def test_tll_published_examples() -> None:
    """TLL gives the target's latitude and longitude and its name."""
    first, second = RadarDecoder().feed(TLL_MARINEAPI + TLL_OPENCPN, 3.0)
    assert first.lat_deg == pytest.approx(37 + 31.51052 / 60)
    assert first.lon_deg == pytest.approx(24 + 36.0 / 60)
    assert (first.target_id, first.name) == ("1", "TEST1")
    assert second.lat_deg == pytest.approx(56 + 3.370 / 60)
    assert second.name == "ALPHA"


@pytest.mark.parametrize(("unit", "metres"), [("N", 1852.0), ("K", 1000.0), ("S", 1609.344)])
def test_ttm_units(unit: str, metres: float) -> None:
    """Distance and speed use nautical, metric or statute units as the sentence says."""
    line = _checksummed(f"RATTM,05,2.0,10.0,T,6.0,20.0,T,,,{unit},,T,,,A")
    (obs,) = RadarDecoder().feed(line, 0.0)
    assert obs.range_m == pytest.approx(2.0 * metres)
    assert obs.sog_mps == pytest.approx(6.0 * metres / 3600.0)


def test_relative_bearing_needs_own_heading() -> None:
    """A relative bearing is made true with own heading, and unsupported without one."""
    line = _checksummed("RATTM,03,1.0,350.0,R,,,T,,,N,,T,,,A")
    without = RadarDecoder()
    assert without.feed(line, 0.0) == [] and without.unsupported == 1
    (obs,) = RadarDecoder(own_heading_rad=lambda: math.radians(20.0)).feed(line, 0.0)
    assert obs.bearing_rad == pytest.approx(math.radians(10.0))
    assert RadarDecoder(own_heading_rad=lambda: None).feed(line, 0.0) == []


def test_relative_motion_is_not_target_motion() -> None:
    """With a relative course (motion relative to own ship) sog/cog are not reported."""
    (obs,) = RadarDecoder().feed(_checksummed("RATTM,03,1.0,30.0,T,5.0,90.0,R,,,N,,T,,,A"), 0.0)
    assert obs.sog_mps is None and obs.cog_rad is None


def test_lost_and_acquiring_targets_give_nothing() -> None:
    """Only targets being tracked are reported (status L and Q are not)."""
    decoder = RadarDecoder()
    for status in "LQ":
        assert decoder.feed(_checksummed(f"RATTM,03,1.0,30.0,T,,,T,,,N,,{status},,,A"), 0.0) == []
        assert decoder.feed(_checksummed(f"RATLL,03,5603.370,N,01859.976,E,,,{status},"), 0.0) == []
    assert decoder.frames_ok == 4


def test_bad_units_and_checksum_are_counted() -> None:
    """An unknown unit letter is a bad frame; a corrupted sentence a bad checksum."""
    decoder = RadarDecoder()
    assert decoder.feed(_checksummed("RATTM,03,1.0,30.0,T,,,T,,,X,,T,,,A"), 0.0) == []
    assert decoder.feed(TTM_GO_NMEA.replace(b"1.43", b"1.44"), 0.0) == []
    assert decoder.bad_frames == 1 and decoder.bad_checksum == 1


def test_target_decoder_mixes_ais_and_radar() -> None:
    """One stream carrying AIS and radar sentences yields both kinds of observation."""
    decoder = TargetDecoder()
    out = decoder.feed(TTM_GO_NMEA + AIS_TYPE1 + TLL_OPENCPN, 1.0)
    assert [(o.source, o.target_id) for o in out] == [("radar", "2"), ("ais", "367380120"),
                                                       ("radar", "1")]


def test_target_decoder_can_keep_one_kind() -> None:
    """TargetDecoder('ais') or ('radar') ignores (counts as unsupported) the other kind."""
    only_ais = TargetDecoder("ais")
    assert [o.source for o in only_ais.feed(TTM_GO_NMEA + AIS_TYPE1, 1.0)] == ["ais"]
    only_radar = TargetDecoder("radar")
    assert [o.source for o in only_radar.feed(TTM_GO_NMEA + AIS_TYPE1, 1.0)] == ["radar"]
    assert only_ais.unsupported == only_radar.unsupported == 1
    with pytest.raises(ValueError, match="lidar"):
        TargetDecoder("lidar")


@given(
    number=st.integers(0, 99),
    range_m=st.floats(10, 40_000),
    bearing=st.floats(0, 2 * math.pi, exclude_max=True),
    sog=st.floats(0, 30),
    cog=st.floats(0, 2 * math.pi, exclude_max=True),
    units=st.sampled_from("NKS"),
)
def test_property_ttm_round_trip(
    number: int, range_m: float, bearing: float, sog: float, cog: float, units: str
) -> None:
    """encode_ttm → decode gives the same target to the sentence's resolution."""
    data = encode_ttm(target_number=number, range_m=range_m, bearing_rad=bearing, sog_mps=sog,
                      cog_rad=cog, units=units, name="T", fix_time_s=10.0)
    (obs,) = RadarDecoder().feed(data, 1.0)
    assert obs.target_id == str(number) and obs.name == "T"
    assert obs.range_m == pytest.approx(range_m, abs=0.2)
    assert obs.sog_mps == pytest.approx(sog, abs=0.01)
    for got, want in ((obs.bearing_rad, bearing), (obs.cog_rad, cog)):
        assert got is not None
        assert abs((got - want + math.pi) % (2 * math.pi) - math.pi) < math.radians(0.06)


@given(lat=st.floats(-89.9, 89.9), lon=st.floats(-179.9, 179.9))
def test_property_tll_round_trip(lat: float, lon: float) -> None:
    """encode_tll → decode gives the same position to 1e-5 minute."""
    (obs,) = RadarDecoder().feed(encode_tll(target_number=4, lat_deg=lat, lon_deg=lon), 1.0)
    assert obs.lat_deg == pytest.approx(lat, abs=1e-6)
    assert obs.lon_deg == pytest.approx(lon, abs=1e-6)


@given(st.binary(max_size=400), st.integers(1, 50))
def test_property_fuzz_random_bytes_never_raise(data: bytes, chunk: int) -> None:
    """Random bytes into the mixed target decoder never raise or yield absurd values."""
    decoder = TargetDecoder(own_heading_rad=lambda: 1.0)
    for i in range(0, len(data), chunk):
        for obs in decoder.feed(data[i : i + chunk], 1.0):
            assert isinstance(obs, TargetObservation)
            assert obs.range_m is None or 0 <= obs.range_m <= 1e6


@given(st.lists(st.text(alphabet="0123456789.,-TRNKSLQAM", max_size=12), min_size=1,
                max_size=16))
def test_property_fuzz_checksummed_fields(fields: list[str]) -> None:
    """Checksummed TTM/TLL with random fields never raise or yield absurd values."""
    decoder = RadarDecoder(own_heading_rad=lambda: 0.5)
    for kind in ("RATTM", "RATLL"):
        for obs in decoder.feed(_checksummed(",".join([kind, *fields])), 1.0):
            assert obs.bearing_rad is None or 0 <= obs.bearing_rad < 2 * math.pi
            assert obs.lat_deg is None or abs(obs.lat_deg) <= 90
