"""AIS codec against published AIVDM sentences, multi-part reassembly, and its encoders.

Published sentences (checksums as published):
- pyais README (github.com/M0r13n/pyais): type 1 ``15NG6V0P01G?cFhE`R2IU?wn28R>`` (MMSI
  367380120) and the two-part type 5 of MMSI 368060190 (P/V GOLDEN GATE).
- Eric S. Raymond, "AIVDM/AIVDO protocol decoding" (gpsd.gitlab.io/gpsd/AIVDM.html), its
  two test vectors: type 1 ``177KQJ5000G?tO`K>RA1wUbN0TKH`` (MMSI 477553000) and the
  classic two-part type 5 ``55?MbV02;H;s<HtKR20EHE:0@T4@Dn2222222216L961O5Gf0NSQEp6ClRp8``
  / ``88888888880`` (MMSI 351759000, EVER DIADEM).
- gpsd's regression fixtures, also in pyais's tests (tests/test_decode.py): type 18
  ``B52K>;h00Fc>jpUlNV@ikwpUoP06``, type 19
  ``C5N3SRgPEnJGEBT>NhWAwwo862PaLELTBJ:V00000000S0D:R220`` and type 24A
  ``H42O55i18tMET00000000000000`` (PROGUY).
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.ais import AisDecoder, encode_ais_position, encode_ais_static
from drivers.messages import KNOT_MPS, TargetObservation

TYPE1_PYAIS = b"!AIVDM,1,1,,B,15NG6V0P01G?cFhE`R2IU?wn28R>,0*05\r\n"
TYPE1_GPSD = b"!AIVDM,1,1,,B,177KQJ5000G?tO`K>RA1wUbN0TKH,0*5C\r\n"
TYPE18_GPSD = b"!AIVDM,1,1,,A,B52K>;h00Fc>jpUlNV@ikwpUoP06,0*4C\r\n"
TYPE24A_GPSD = b"!AIVDM,1,1,,A,H42O55i18tMET00000000000000,2*6D\r\n"
TYPE19_PYAIS = b"!AIVDM,1,1,,B,C5N3SRgPEnJGEBT>NhWAwwo862PaLELTBJ:V00000000S0D:R220,0*0B\r\n"
TYPE5_GPSD = (
    b"!AIVDM,2,1,1,A,55?MbV02;H;s<HtKR20EHE:0@T4@Dn2222222216L961O5Gf0NSQEp6ClRp8,0*1C\r\n",
    b"!AIVDM,2,2,1,A,88888888880,2*25\r\n",
)
TYPE5_PYAIS = (
    b"!AIVDM,2,1,4,A,55O0W7`00001L@gCWGA2uItLth@DqtL5@F22220j1h742t0Ht0000000,0*08\r\n",
    b"!AIVDM,2,2,4,A,000000000000000,2*20\r\n",
)


def _decode(*chunks: bytes, t: float = 10.0) -> tuple[AisDecoder, list[TargetObservation]]:
    """Feed chunks to a fresh decoder; return it and everything it produced."""
    decoder = AisDecoder()
    out = [m for chunk in chunks for m in decoder.feed(chunk, t)]
    return decoder, out


def test_type1_position_reports() -> None:
    """Class A position reports give MMSI, position, SOG (m/s), COG, and heading if available."""
    _, (a, b) = _decode(TYPE1_PYAIS, TYPE1_GPSD)
    assert (a.source, a.target_id) == ("ais", "367380120")
    assert a.lat_deg == pytest.approx(37.806948) and a.lon_deg == pytest.approx(-122.404333)
    assert a.sog_mps == pytest.approx(0.1 * KNOT_MPS)
    assert a.cog_rad == pytest.approx(math.radians(245.2))
    assert a.heading_rad is None  # 511 = not available
    assert b.target_id == "477553000"
    assert b.lat_deg == pytest.approx(47.582833) and b.lon_deg == pytest.approx(-122.345833)
    assert b.sog_mps == 0.0
    assert b.heading_rad == pytest.approx(math.radians(181))
    assert a.t == b.t == 10.0


def test_class_b_reports() -> None:
    """Type 18 gives a position; type 19 a position and the name; type 24A just the name."""
    _, (b18, b19, b24) = _decode(TYPE18_GPSD, TYPE19_PYAIS, TYPE24A_GPSD)
    assert b18.target_id == "338087471"
    assert b18.lat_deg == pytest.approx(40.68454) and b18.name is None
    assert b19.target_id == "367059850" and b19.name == "CAPT.J.RIMES"
    assert b19.sog_mps == pytest.approx(8.7 * KNOT_MPS)
    assert (b24.target_id, b24.name, b24.lat_deg, b24.sog_mps) == ("271041815", "PROGUY", None,
                                                                   None)


@pytest.mark.parametrize(
    ("parts", "mmsi", "name"),
    [(TYPE5_GPSD, "351759000", "EVER DIADEM"), (TYPE5_PYAIS, "368060190", "P/V_GOLDEN_GATE")],
)
def test_multipart_type5_is_reassembled(parts: tuple[bytes, bytes], mmsi: str, name: str) -> None:
    """A two-part type 5 yields one static observation with the vessel's name."""
    decoder, out = _decode(*parts)
    assert len(out) == 1
    assert (out[0].target_id, out[0].name, out[0].lat_deg) == (mmsi, name, None)
    assert decoder.frames_ok == 2


def test_multipart_interleaved_with_other_traffic() -> None:
    """Other sentences between the two fragments do not disturb reassembly."""
    _, out = _decode(TYPE5_GPSD[0] + TYPE1_PYAIS + TYPE5_GPSD[1])
    assert [m.target_id for m in out] == ["367380120", "351759000"]


def test_orphan_and_out_of_order_fragments_are_dropped() -> None:
    """A second fragment without its first, or fragments in the wrong order, yield nothing."""
    decoder, out = _decode(TYPE5_GPSD[1], TYPE5_GPSD[1], TYPE5_GPSD[0])
    assert out == []
    assert decoder.sentences.fragments_dropped == 2


def test_incomplete_group_times_out() -> None:
    """A first fragment whose second arrives after the timeout is not assembled."""
    decoder = AisDecoder(fragment_timeout_s=2.0)
    assert decoder.feed(TYPE5_GPSD[0], 0.0) == []
    assert decoder.feed(TYPE1_PYAIS, 5.0) != []  # any later sentence expires the group
    assert decoder.feed(TYPE5_GPSD[1], 5.1) == []
    assert decoder.sentences.fragments_dropped == 2


def test_bad_checksum_is_counted() -> None:
    """A corrupted AIS sentence is dropped and counted as bad_checksum."""
    decoder, out = _decode(TYPE1_PYAIS.replace(b"15NG", b"15NH"), TYPE18_GPSD)
    assert len(out) == 1 and decoder.bad_checksum == 1


def test_vdo_own_ship_is_ignored() -> None:
    """Own ship's !AIVDO reports are not targets."""
    decoder, out = _decode(b"!AIVDO,1,1,,,B>qc:003wk?8mP=18D3Q3wgTiT;T,0*13\r\n")
    assert out == [] and decoder.unsupported == 1


def test_encoded_position_round_trip_all_types() -> None:
    """encode_ais_position → decode gives the same report for types 1, 2, 3, 18 and 19."""
    for msg_type in (1, 2, 3, 18, 19):
        data = encode_ais_position(mmsi=244123456, lat_deg=52.1, lon_deg=4.2, sog_mps=5.0,
                                   cog_rad=math.radians(90.0), heading_rad=math.radians(91.0),
                                   msg_type=msg_type, name="TUG ONE")
        _, (obs,) = _decode(data)
        assert obs.target_id == "244123456"
        assert obs.lat_deg == pytest.approx(52.1, abs=1e-5)
        assert obs.sog_mps == pytest.approx(5.0, abs=0.05 * KNOT_MPS)
        assert obs.cog_rad == pytest.approx(math.radians(90.0), abs=1e-3)
        assert obs.heading_rad == pytest.approx(math.radians(91.0))
        assert obs.name == ("TUG ONE" if msg_type == 19 else None)


def test_not_available_values_round_trip_as_none() -> None:
    """Unknown position, speed, course and heading are sent as AIS 'not available'."""
    data = encode_ais_position(mmsi=1, lat_deg=None, lon_deg=None, sog_mps=None, cog_rad=None,
                               heading_rad=None)
    _, (obs,) = _decode(data)
    assert (obs.lat_deg, obs.lon_deg, obs.sog_mps, obs.cog_rad, obs.heading_rad) == (None,) * 5


def test_encoded_static_messages() -> None:
    """encode_ais_static builds a two-part type 5 and a one-part type 24A carrying the name."""
    five = encode_ais_static(mmsi=235000001, name="SEA TRIAL", msg_type=5)
    assert five.count(b"!AIVDM,2,") == 2
    twenty_four = encode_ais_static(mmsi=235000001, name="SEA TRIAL", msg_type=24)
    _, out = _decode(five, twenty_four)
    assert [(o.target_id, o.name) for o in out] == [("235000001", "SEA TRIAL")] * 2


@given(
    lat=st.floats(-89.9, 89.9),
    lon=st.floats(-179.9, 179.9),
    sog=st.floats(0, 50),
    cog=st.floats(0, 2 * math.pi, exclude_max=True),
    heading=st.floats(0, 2 * math.pi, exclude_max=True),
)
def test_property_position_round_trip(
    lat: float, lon: float, sog: float, cog: float, heading: float
) -> None:
    """Any position report survives encode → decode to AIS resolution."""
    data = encode_ais_position(mmsi=366000001, lat_deg=lat, lon_deg=lon, sog_mps=sog,
                               cog_rad=cog, heading_rad=heading)
    _, (obs,) = _decode(data)
    assert obs.lat_deg == pytest.approx(lat, abs=2e-6)
    assert obs.lon_deg == pytest.approx(lon, abs=2e-6)
    assert obs.sog_mps == pytest.approx(sog, abs=0.06 * KNOT_MPS)
    for got, want, tol in ((obs.cog_rad, cog, math.radians(0.06)),
                           (obs.heading_rad, heading, math.radians(0.6))):
        assert got is not None
        assert abs((got - want + math.pi) % (2 * math.pi) - math.pi) <= tol


@given(st.binary(max_size=600), st.integers(1, 64))
def test_property_fuzz_random_bytes_never_raise(data: bytes, chunk: int) -> None:
    """Random bytes never raise and never yield an absurd observation."""
    decoder = AisDecoder()
    for i in range(0, len(data), chunk):
        for obs in decoder.feed(data[i : i + chunk], 1.0):
            assert obs.lat_deg is None or abs(obs.lat_deg) <= 90


@given(st.text(alphabet="0123456789:;<=>?@ABCDEFGHIJKLMNOPQRSTUVW`abcdefghijklmnopqrstuvw",
               min_size=1, max_size=60), st.integers(0, 5))
def test_property_fuzz_random_payloads(payload: str, fill: int) -> None:
    """Correctly checksummed sentences with random payloads never raise or yield absurd values."""
    body = f"AIVDM,1,1,,A,{payload},{fill}"
    checksum = 0
    for ch in body:
        checksum ^= ord(ch)
    decoder = AisDecoder()
    for obs in decoder.feed(f"!{body}*{checksum:02X}\r\n".encode(), 1.0):
        assert obs.lat_deg is None or abs(obs.lat_deg) <= 90
        assert obs.sog_mps is None or 0 <= obs.sog_mps <= 100
        assert obs.heading_rad is None or 0 <= obs.heading_rad < 2 * math.pi
