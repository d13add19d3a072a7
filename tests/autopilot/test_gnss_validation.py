"""GNSS validation: an absurd field refuses its whole sentence or epoch; a false fix is flagged.

The bytes are real (pynmea2 sentences with valid checksums, pyubx2 frames); the false fix is
checked against the two antennas' known baseline and the heading solution, in the navigator
alone and through the whole daemon in `autopilot sim` (docs/failsafes.md, "A false fix").
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pymap3d
import pynmea2
from pyubx2 import GET, UBXMessage

from autopilot.navigation import Navigator
from drivers.framing import render_nmea
from drivers.gnss import GnssDecoder
from drivers.messages import FixQuality, GnssAccuracy, GnssMessage, GnssPosition, GnssVelocity
from drivers.nmea import encode_rmc
from drivers.ubx import encode_nav_pvt
from tests.helpers.faults import _events, _failsafes, _modes, _run
from tests.helpers.nav import ORIGIN, RATE_HZ, Truth, _cfg, _feed, _stream


def _decode(data: bytes) -> tuple[list[GnssMessage], GnssDecoder]:
    dec = GnssDecoder("bow")
    return dec.feed(data, 1.0), dec


def test_rmc_with_latitude_400_gives_no_velocity() -> None:
    """A checksummed RMC whose latitude reads 400°: the whole sentence is refused."""
    good = encode_rmc(lat_deg=59.4, lon_deg=10.5, sog_mps=2.0, cog_rad=0.5, fix_time_s=100.0,
                      quality=FixQuality.RTK_FIXED)
    msgs, _ = _decode(good)
    assert [type(m) for m in msgs] == [GnssVelocity]
    fields = pynmea2.parse(good.decode().strip()).data
    fields[2] = "40000.000"  # ddmm.mmm: 400 degrees north
    bad = render_nmea(pynmea2.RMC("GN", "RMC", fields))
    assert pynmea2.parse(bad.decode().strip(), check=True)  # the checksum is valid
    msgs, dec = _decode(bad)
    assert msgs == [] and dec.bad_values == 1


def test_gga_with_longitude_beyond_180_gives_no_position() -> None:
    """GGA with a longitude of 200°: refused, counted."""
    from drivers.nmea import encode_gga

    good = encode_gga(lat_deg=59.4, lon_deg=10.5, alt_m=1.0, quality=FixQuality.RTK_FIXED,
                      num_sats=20, hdop=0.6, fix_time_s=100.0)
    fields = pynmea2.parse(good.decode().strip()).data
    fields[3] = "20000.000"
    msgs, dec = _decode(render_nmea(pynmea2.GGA("GN", "GGA", fields)))
    assert msgs == [] and dec.bad_values == 1


def _pvt(**override: object) -> bytes:
    fields: dict[str, object] = dict(
        iTOW=0, fixType=3, gnssFixOk=1, diffSoln=1, carrSoln=2, numSV=20, lat=59.4, lon=10.5,
        height=1000, hMSL=1000, hAcc=20, vAcc=30, velN=1000, velE=0, velD=0, gSpeed=1000,
        headMot=0.0, pDOP=1.0)
    fields.update(override)
    return UBXMessage("NAV", "NAV-PVT", GET, **fields).serialize()


def test_nav_pvt_absurd_field_refuses_the_whole_epoch() -> None:
    """NAV-PVT with latitude 120°, or a ground speed its own N/E components deny: no
    position and no velocity from that epoch."""
    msgs, _ = _decode(_pvt())
    assert {type(m) for m in msgs} == {GnssPosition, GnssVelocity}
    assert _decode(encode_nav_pvt(lat_deg=59.4, lon_deg=10.5, alt_m=1.0,
                                  quality=FixQuality.RTK_FIXED, num_sats=20, vel_n_mps=1.0,
                                  vel_e_mps=0.5))[0]
    for bad in (_pvt(lat=120.0), _pvt(gSpeed=90_000), _pvt(velN=60_000)):
        msgs, dec = _decode(bad)
        assert msgs == [] and dec.bad_values == 1


def _false_bow(msgs: Iterator[GnssMessage], t0: float, t1: float, dn: float, de: float
               ) -> Iterator[GnssMessage]:
    """The bow receiver's fixes moved by (dn, de) m between t0 and t1, all else intact."""
    for m in msgs:
        if isinstance(m, GnssPosition) and m.receiver == "bow" and t0 <= m.t < t1:
            n, e, _ = pymap3d.geodetic2ned(m.lat_deg, m.lon_deg, m.alt_m, *ORIGIN)
            lat, lon, alt = pymap3d.ned2geodetic(n + dn, e + de, 0.0, *ORIGIN)
            m = replace(m, lat_deg=float(lat), lon_deg=float(lon), alt_m=float(alt))
        yield m


def _walk(nav: Navigator, msgs: Iterator[GnssMessage], truth: Truth
          ) -> list[tuple[float, str, int, float]]:
    """(t, conflict, antennas, position error) after each complete epoch."""
    out = []
    for m in msgs:
        nav.update(m)
        if isinstance(m, GnssPosition) and m.receiver == "stern":
            sol = nav.solution(m.t)
            err = math.inf
            if sol.own is not None:
                x, y = truth.xy(m.t)
                err = math.hypot(sol.own.x_m - x, sol.own.y_m - y)
            out.append((m.t, sol.conflict, sol.antennas, err))
    return out


def test_bow_50_m_off_is_flagged_while_it_lasts_and_never_used() -> None:
    """Bow fixes 50 m off (RTK fixed) from 10 s to 20 s: flagged within 0.5 s and all the
    while, the solution rests on the stern alone (within 0.5 m of the truth), then clears."""
    truth = Truth(u=1.5, v=0.0, r=0.0)
    cfg = _cfg()
    nav = Navigator(cfg, origin=ORIGIN)
    rows = _walk(nav, _false_bow(_stream(truth, cfg, 30.0), 10.0, 20.0, 50.0, 0.0), truth)
    before = [r for r in rows if 3.0 <= r[0] < 10.0]
    during = [r for r in rows if 10.5 <= r[0] < 20.0]
    after = [r for r in rows if r[0] >= 21.0]
    assert all(not c and n == 2 and e < 0.2 for _, c, n, e in before)
    assert during and all(c for _, c, _, _ in during), [r for r in during if not r[1]][:3]
    assert all(e < 0.5 for _, _, _, e in during), max(r[3] for r in during)
    # The multipath gate holds the first false fixes off; from the one it takes, the bow
    # antenna is left out.
    assert all(n == 1 for t, _, n, _ in during if t >= 11.0)
    assert "bow" in during[-1][1] and "baseline" in during[-1][1]
    assert after and all(not c and n == 2 and e < 0.2 for _, c, n, e in after)
    first = next(t for t, c, _, _ in rows if c)
    assert 10.0 <= first <= 10.5 + 1.0 / RATE_HZ
    assert nav.conflicts == 1


def test_fix_keeping_the_baseline_length_but_not_the_heading_is_flagged() -> None:
    """A bow fix moved round the stern antenna (baseline length kept, bearing 90° off): the
    heading solution disagrees, so it is flagged as well."""
    truth = Truth(u=1.5, v=0.0, r=0.0, psi0=0.0)
    cfg = _cfg()
    nav = Navigator(cfg, origin=ORIGIN, jump_gate_m=5.0)  # the 2.3 m move passes this gate
    # Heading 0 (north): bow at stern + (1.6, 0); moved to stern + (0, 1.6).
    rows = _walk(nav, _false_bow(_stream(truth, cfg, 20.0), 10.0, 15.0, -1.6, 1.6), truth)
    during = [r for r in rows if 10.5 <= r[0] < 15.0]
    assert during and all("bearing" in c for _, c, _, _ in during)
    assert all(not c for t, c, _, _ in rows if t >= 16.0)


def test_rtk_float_noise_raises_no_conflict() -> None:
    """Float-quality scatter (0.3 m, reported by GST) for 60 s: no false alarm."""
    truth = Truth(u=1.0, v=0.05, r=0.05)
    cfg = _cfg()
    nav = Navigator(cfg, origin=ORIGIN)

    def with_gst(msgs: Iterator[GnssMessage]) -> Iterator[GnssMessage]:
        for m in msgs:
            yield m
            if isinstance(m, GnssPosition):
                yield GnssAccuracy(m.t, m.receiver, 0.3, 0.3, 0.5)

    quality = {"bow": FixQuality.RTK_FLOAT, "stern": FixQuality.RTK_FLOAT}
    _feed(nav, with_gst(_stream(truth, cfg, 60.0, pos_noise_m=0.3, quality=quality)))
    assert nav.conflicts == 0


def test_daemon_flags_a_false_fix_while_it_lasts_and_treats_it_as_that_antenna_lost() -> None:
    """`autopilot sim`, bow fixes 50 m off for 20 s: GNSS Conflict within T_c + 0.5 s, raised
    all the while, cleared after; the failsafes that follow are those of a lost bow antenna
    (the false fixes never reach the controller)."""
    with tempfile.TemporaryDirectory() as d:
        false_fix = _failsafes(_events(_run("gnss_offset", {"dx_m": 50.0}, Path(d) / "a")))
        lost = _failsafes(_events(_run("gnss_antenna_lost", {"antenna": "bow"}, Path(d) / "b")))
    conflict = [(t, r) for t, n, r in false_fix if n == "GNSS Conflict"]
    assert conflict[0][1] and 30.0 <= conflict[0][0] <= 31.5, conflict
    assert len(conflict) == 2 and not conflict[1][1] and 50.0 <= conflict[1][0] <= 55.0
    others = {n for t, n, r in false_fix if r and 30.0 <= t < 50.0} - {"GNSS Conflict"}
    assert others == {n for t, n, r in lost if r and 30.0 <= t < 50.0}, (false_fix, lost)


def test_a_lost_bow_antenna_in_a_hard_turn_keeps_the_boat_following() -> None:
    """`autopilot sim` paper-sine, bow antenna lost for 20 s: on the other antenna's course
    over ground own ship turns hard at low speed, where one RK4 step per T_c of the 2 m
    model diverges; BOMPC solves those steps at finer substeps, so no step is held, the
    Controller failsafe never fires and the boat stays in FOLLOW (it used to go to HOLD)."""
    with tempfile.TemporaryDirectory() as d:
        events = _events(_run("gnss_antenna_lost", {"antenna": "bow"}, Path(d) / "a"))
    raised = {n for t, n, r in _failsafes(events) if r}
    assert raised == {"GNSS Degraded"}, _failsafes(events)
    assert not [e for e in events if e.get("event") == "controller_held"]
    assert [m for t, m in _modes(events)][-1] == "Mode FOLLOW"
