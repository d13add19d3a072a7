"""Message dataclasses: validation, enums and angle helpers."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from drivers.errors import DecodeError, InvalidValueError
from drivers.messages import (
    N_MAX_RPS,
    RUDDER_MAX_RAD,
    SPEED_MAX_MPS,
    TWO_PI,
    ActuatorFault,
    ActuatorFeedback,
    ActuatorSetpoint,
    BoardHeartbeat,
    BoardNode,
    FixQuality,
    GnssAccuracy,
    GnssHeading,
    GnssPosition,
    GnssVelocity,
    TargetObservation,
    angle_from_deg,
    deg_0_360,
    wrap_2pi,
)


def _position(**overrides: object) -> GnssPosition:
    """A valid position with some fields replaced."""
    fields: dict[str, object] = dict(
        t=1.0, receiver="bow", lat_deg=50.0, lon_deg=-1.0, alt_m=10.0,
        quality=FixQuality.RTK_FIXED, num_sats=12, hdop=0.8, fix_time_s=3600.0,
    )
    fields.update(overrides)
    return GnssPosition(**fields)  # type: ignore[arg-type]


def test_fix_quality_maps_to_mavlink_gps_fix_type() -> None:
    """Each FixQuality maps to the GPS_FIX_TYPE value pymavlink defines for it."""
    expected = {
        FixQuality.NONE: mavlink.GPS_FIX_TYPE_NO_FIX,
        FixQuality.SINGLE: mavlink.GPS_FIX_TYPE_3D_FIX,
        FixQuality.DGPS: mavlink.GPS_FIX_TYPE_DGPS,
        FixQuality.RTK_FLOAT: mavlink.GPS_FIX_TYPE_RTK_FLOAT,
        FixQuality.RTK_FIXED: mavlink.GPS_FIX_TYPE_RTK_FIXED,
    }
    assert {q: q.to_mavlink_fix_type() for q in FixQuality} == expected
    assert [int(q) for q in FixQuality] == [0, 1, 2, 3, 4]


def test_messages_are_frozen_and_slotted() -> None:
    """Messages cannot be mutated and carry no per-instance dict."""
    msg = _position()
    with pytest.raises(dataclasses.FrozenInstanceError):
        msg.lat_deg = 0.0  # type: ignore[misc]
    assert not hasattr(msg, "__dict__")


@pytest.mark.parametrize(
    "overrides",
    [
        {"lat_deg": 90.0001},
        {"lat_deg": -91.0},
        {"lon_deg": 180.5},
        {"lat_deg": math.nan},
        {"lon_deg": math.inf},
        {"alt_m": math.nan},
        {"t": math.inf},
        {"num_sats": 300},
        {"hdop": -1.0},
        {"receiver": ""},
        {"quality": 3},
    ],
)
def test_absurd_position_values_raise(overrides: dict[str, object]) -> None:
    """A position with an absurd or non-finite field cannot be constructed."""
    with pytest.raises(InvalidValueError):
        _position(**overrides)


def test_invalid_value_error_is_a_decode_error() -> None:
    """Absurd values are a kind of decode error, so decoders can count them as such."""
    assert issubclass(InvalidValueError, DecodeError)
    assert issubclass(InvalidValueError, ValueError)


def test_speed_and_angle_limits() -> None:
    """Speeds above 100 m/s and angles outside [0, 2π) are rejected everywhere."""
    GnssVelocity(0.0, "bow", 100.0, 0.0, 0.0, 0.0)
    with pytest.raises(InvalidValueError):
        GnssVelocity(0.0, "bow", 100.1, None, None, None)
    with pytest.raises(InvalidValueError):
        GnssVelocity(0.0, "bow", 1.0, TWO_PI, None, None)
    with pytest.raises(InvalidValueError):
        GnssHeading(0.0, "bow", -0.1, "hdt", None)
    with pytest.raises(InvalidValueError):
        TargetObservation(0.0, "ais", "1", sog_mps=150.0)
    with pytest.raises(InvalidValueError):
        TargetObservation(0.0, "ais", "1", heading_rad=7.0)
    with pytest.raises(InvalidValueError):
        GnssAccuracy(0.0, "bow", -0.1, 0.1, 0.1)


def test_target_observation_rules() -> None:
    """A target needs a known source, an id, and lat/lon both set or both absent."""
    TargetObservation(0.0, "radar", "3", range_m=100.0, bearing_rad=1.0)
    with pytest.raises(InvalidValueError):
        TargetObservation(0.0, "lidar", "3")
    with pytest.raises(InvalidValueError):
        TargetObservation(0.0, "ais", "")
    with pytest.raises(InvalidValueError):
        TargetObservation(0.0, "ais", "1", lat_deg=1.0)


def test_actuator_messages_validate() -> None:
    """Actuator messages refuse rudder beyond 90°, absurd shaft speed and bad supply values."""
    ActuatorSetpoint(0.0, 10.0, math.radians(35), True)
    with pytest.raises(InvalidValueError):
        ActuatorSetpoint(0.0, 10.0, math.radians(91), True)
    with pytest.raises(InvalidValueError):
        ActuatorSetpoint(0.0, math.nan, 0.0, True)
    with pytest.raises(InvalidValueError):
        ActuatorFeedback(0.0, 0.0, 0.0, -1.0, ActuatorFault(0))
    with pytest.raises(InvalidValueError):
        BoardHeartbeat(0.0, 2, 1.0, 1)  # type: ignore[arg-type]
    assert BoardHeartbeat(0.0, BoardNode.BOARD, 1.0, 1).node is BoardNode.BOARD


def test_fault_flags_keep_unknown_bits() -> None:
    """Reserved fault bits from a newer board survive decoding into ActuatorFault."""
    faults = ActuatorFault(0x8000 | ActuatorFault.ESTOP)
    assert ActuatorFault.ESTOP in faults
    assert int(faults) == 0x8001


def test_angle_helpers() -> None:
    """Angle helpers keep results in [0, 2π) and refuse 360° or negative degrees."""
    assert angle_from_deg(0.0) == 0.0
    assert angle_from_deg(359.999999999) < TWO_PI
    with pytest.raises(InvalidValueError):
        angle_from_deg(360.0)
    with pytest.raises(InvalidValueError):
        angle_from_deg(-0.5)
    assert wrap_2pi(-1e-18) < TWO_PI
    assert wrap_2pi(-math.pi / 2) == pytest.approx(1.5 * math.pi)
    assert deg_0_360(math.radians(359.9999), 2) == 0.0


# ---- the one-expression test and the per-field checks give one verdict ------------------

# Every bound the checks use, each side of it and on it: a one-expression test that let
# through one ulp more than its check would be caught here.
_BOUNDS = [0.0, 90.0, 180.0, 1.0e4, 1.0e5, 100.0, 86401.0, 1.0e7, SPEED_MAX_MPS, N_MAX_RPS,
           RUDDER_MAX_RAD, 65.535, 255.0, 0xFFFF, TWO_PI]
_EDGES = sorted({v for b in _BOUNDS for v in (b, -b, math.nextafter(b, math.inf),
                                              math.nextafter(b, -math.inf),
                                              math.nextafter(-b, -math.inf))})
_NUMBER = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-400.0, max_value=400.0),
    st.sampled_from(_EDGES),
    st.sampled_from([256, -1, 0xFFFF, 0x10000]),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.just(10**400),  # too big for a float: math.isfinite raises OverflowError
    st.none(),
    st.sampled_from(["", "1", "bow", b"1", True]),
)
_VALID: dict[type, dict[str, object]] = {
    GnssPosition: dict(t=1.0, receiver="bow", lat_deg=50.0, lon_deg=-1.0, alt_m=10.0,
                       quality=FixQuality.RTK_FIXED, num_sats=12, hdop=0.8, fix_time_s=3600.0,
                       h_acc_m=0.02, v_acc_m=0.04),
    GnssVelocity: dict(t=1.0, receiver="bow", sog_mps=5.0, cog_rad=1.0, vel_n_mps=3.0,
                       vel_e_mps=4.0, speed_acc_mps=0.05),
    GnssAccuracy: dict(t=1.0, receiver="bow", std_north_m=0.02, std_east_m=0.03,
                       std_alt_m=0.05),
    ActuatorSetpoint: dict(t=1.0, n_rps=2.0, rudder_rad=-0.1, armed=True, seq=7),
    ActuatorFeedback: dict(t=1.0, n_rps=2.0, rudder_rad=-0.1, supply_v=24.0,
                           faults=ActuatorFault(0), armed=True, watchdog_tripped=False,
                           setpoint_seq=7),
}
_WILD: dict[str, st.SearchStrategy[object]] = {
    "receiver": st.sampled_from(["bow", "", None, 3, b"bow"]),
    "quality": st.sampled_from([FixQuality.RTK_FIXED, FixQuality.NONE, 4, None, "4"]),
    "faults": st.one_of(st.sampled_from([ActuatorFault(0), ActuatorFault.ESTOP, 0x1FFFF, -1,
                                         "x", None]), _NUMBER),
    "armed": st.booleans(),
    "watchdog_tripped": st.booleans(),
}


def _verdict(call: object) -> tuple[str, str]:
    """('ok', '') or the exception's type and text."""
    try:
        call()  # type: ignore[operator]
    except Exception as exc:
        return type(exc).__name__, str(exc)
    return "ok", ""


def _checks_alone(cls: type, values: dict[str, object]) -> tuple[str, str]:
    """The per-field checks' verdict on ``values``, without the one-expression test."""
    msg = object.__new__(cls)
    for name, value in values.items():
        object.__setattr__(msg, name, value)
    return _verdict(msg._check)  # type: ignore[attr-defined]


_SPECIALS = [math.nan, math.inf, -math.inf, 256, -1, 0x10000, 0x1FFFF, 2**70, 10**400, None,
             "", "1", "bow", b"1", True, False, FixQuality.NONE, ActuatorFault.ESTOP]


@pytest.mark.parametrize("cls", list(_VALID), ids=lambda c: c.__name__)
def test_fast_validation_agrees_on_every_edge(cls: type) -> None:
    """Each field in turn set to each bound, one ulp either side of it, and the odd values
    (NaN, ±inf, None, text, a too-big int): the message is made exactly when its field
    checks pass, and refused with their error."""
    for name in _VALID[cls]:
        for value in [*_EDGES, *_SPECIALS]:
            values = {**_VALID[cls], name: value}
            assert _verdict(lambda v=values: cls(**v)) == _checks_alone(cls, values), (
                name, value)


@pytest.mark.parametrize("cls", list(_VALID), ids=lambda c: c.__name__)
def test_fast_validation_gives_the_field_checks_verdict(cls: type) -> None:
    """Whatever the values, a message is made exactly when its field checks pass, and a
    refusal is the field checks' own error (type and text), naming the first bad field.
    A valid message with one or two fields replaced: the one-expression test is only
    exercised when the other fields pass it."""

    @settings(max_examples=600)
    @given(st.data())
    def check(data: st.DataObject) -> None:
        values = dict(_VALID[cls])
        for name in data.draw(st.lists(st.sampled_from(list(values)), max_size=2, unique=True)):
            values[name] = data.draw(_WILD.get(name, _NUMBER), label=name)
        assert _verdict(lambda: cls(**values)) == _checks_alone(cls, values)

    check()
