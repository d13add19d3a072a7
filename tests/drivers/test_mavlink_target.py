"""MAVLink GLOBAL_POSITION_INT / FOLLOW_TARGET → TargetObservation."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.quaternion import QuaternionBase

from drivers.errors import UnsupportedMessageError
from drivers.mavlink_target import (
    MavlinkTargetDecoder,
    observation_from_report,
    target_from_mavlink,
)

NAN = math.nan


def _over_the_wire(msg: mavlink.MAVLink_message, sysid: int = 42) -> mavlink.MAVLink_message:
    """Pack a message as system ``sysid`` and decode it back, as the GCS link would."""
    sender = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(sender)))


def test_global_position_int() -> None:
    """degE7, cm/s north/east and cdeg heading become degrees, sog/cog and radians."""
    msg = _over_the_wire(mavlink.MAVLink_global_position_int_message(
        1000, 501234567, -12345678, 0, 0, 300, -400, 0, 27000))
    obs = target_from_mavlink(msg, 12.5)
    assert (obs.t, obs.source, obs.target_id) == (12.5, "mavlink", "42")
    assert obs.lat_deg == pytest.approx(50.1234567) and obs.lon_deg == pytest.approx(-1.2345678)
    assert obs.sog_mps == pytest.approx(5.0)
    assert obs.cog_rad == pytest.approx(math.atan2(-4.0, 3.0) + 2 * math.pi)
    assert obs.heading_rad == pytest.approx(math.radians(270.0))


def test_global_position_int_unknown_heading_and_still() -> None:
    """hdg 65535 means unknown; zero velocity gives sog 0 and no course."""
    msg = _over_the_wire(mavlink.MAVLink_global_position_int_message(
        0, 10, 20, 0, 0, 0, 0, 0, 65535))
    obs = target_from_mavlink(msg, 0.0)
    assert obs.heading_rad is None and obs.sog_mps == 0.0 and obs.cog_rad is None


def test_follow_target_capabilities() -> None:
    """FOLLOW_TARGET fills only what est_capabilities says it carries."""
    q = QuaternionBase([0.0, 0.0, math.radians(250.0)]).q
    full = _over_the_wire(mavlink.MAVLink_follow_target_message(
        0, 0b1011, 501234567, -12345678, 3.0, [1.0, 1.0, 0.0], [0, 0, 0], list(q), [0, 0, 0],
        [0, 0, 0], 0), sysid=7)
    obs = target_from_mavlink(full, 1.0)
    assert obs.target_id == "7"
    assert obs.lat_deg == pytest.approx(50.1234567)
    assert obs.sog_mps == pytest.approx(math.sqrt(2)) and obs.cog_rad == pytest.approx(math.pi / 4)
    assert obs.heading_rad == pytest.approx(math.radians(250.0))
    position_only = _over_the_wire(mavlink.MAVLink_follow_target_message(
        0, 0b0001, 10, 20, 0.0, [9.0, 9.0, 0.0], [0, 0, 0], [1, 0, 0, 0], [0, 0, 0], [0, 0, 0], 0))
    obs = target_from_mavlink(position_only, 1.0)
    assert obs.lat_deg is not None and obs.sog_mps is None and obs.heading_rad is None


def test_unusable_messages_are_counted_not_raised() -> None:
    """Other messages, absurd positions and empty FOLLOW_TARGETs are counted by the decoder."""
    decoder = MavlinkTargetDecoder()
    heartbeat = mavlink.MAVLink_heartbeat_message(1, 2, 3, 4, 5, 3)
    with pytest.raises(UnsupportedMessageError):
        target_from_mavlink(heartbeat, 0.0)
    absurd = _over_the_wire(mavlink.MAVLink_global_position_int_message(
        0, 950000000, 0, 0, 0, 0, 0, 0, 0))
    empty = _over_the_wire(mavlink.MAVLink_follow_target_message(
        0, 0, 0, 0, 0.0, [0, 0, 0], [0, 0, 0], [1, 0, 0, 0], [0, 0, 0], [0, 0, 0], 0))
    bad_heading = _over_the_wire(mavlink.MAVLink_global_position_int_message(
        0, 0, 0, 0, 0, 0, 0, 0, 40000))
    for msg in (heartbeat, absurd, empty, bad_heading):
        assert decoder.decode(msg, 0.0) == []
    assert decoder.unsupported == 2 and decoder.bad_values == 2


@dataclass
class _Report:
    """Stand-in for the GCS link's unpacked TargetReport."""

    t_s: float
    system_id: int
    lat_deg: float
    lon_deg: float
    vel_n_mps: float = NAN
    vel_e_mps: float = NAN
    heading_rad: float = NAN


def test_observation_from_report() -> None:
    """An unpacked report becomes an observation; NaN fields stay None; absurd gives None."""
    obs = observation_from_report(_Report(3.0, 9, 50.0, 1.0, 0.0, 2.0, -math.pi / 2))
    assert obs is not None
    assert (obs.t, obs.target_id, obs.sog_mps) == (3.0, "9", 2.0)
    assert obs.cog_rad == pytest.approx(math.pi / 2)
    assert obs.heading_rad == pytest.approx(1.5 * math.pi)
    partial = observation_from_report(_Report(3.0, 9, 50.0, 1.0))
    assert partial is not None and partial.sog_mps is None and partial.heading_rad is None
    assert observation_from_report(_Report(3.0, 9, NAN, NAN)) is None
    assert observation_from_report(_Report(3.0, 9, 95.0, 1.0)) is None
