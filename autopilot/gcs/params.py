"""The MAVLink parameter protocol over a `ParamStore`.

PARAM_REQUEST_LIST (to this component or MAV_COMP_ID_ALL) answers every parameter to the
requester; PARAM_REQUEST_READ answers one, by name or by index; PARAM_SET is validated by the
store and always answered with a PARAM_VALUE broadcast to every link: the new value, or the
unchanged current value when the set is refused (plus a STATUSTEXT saying why). Changes made
by the daemon itself are broadcast too, so every ground station's cache stays right.

Values are encoded as ArduPilot encodes them (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST):
PARAM_VALUE carries the parameter's declared type (INT32 for an integer, REAL32 for a float)
and the value cast to float, so 12 travels as 12.0. That is what QGC's APM plugin converts
(APMFirmwarePlugin::_handleIncomingParamValue / _handleOutgoingParamSetThreadSafe), what
MAVProxy assumes and what MAVSDK uses for an ArduPilot autopilot. A PARAM_SET is read the way
ArduPilot's AP_Param::set_float reads it: NaN and infinities are refused, and for an integer
parameter 0.01 is added away from zero before the value is truncated, so 11.9999 is 12 and 2.7
is 2. Every int32 in this table's ranges (far below 2**24) is exact in a float.

Two checks ArduPilot does not make, because each would otherwise turn a client's mistake into
a silent 0: the param_type must be the parameter's own (INT32 or REAL32) or REAL32 (what
pymavlink and MAVSDK send for a float), and a non-zero subnormal for an integer parameter is
refused as a bytewise-encoded integer (a PX4-style client's 12 is 1.7e-44).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import structlog

from autopilot.gcs import dialect as mavlink
from autopilot.gcs.transport import Message
from autopilot.params import ParamStore, ParamValue

log = structlog.get_logger(__name__)

ROUNDING_ADDITION = 0.01
"""ArduPilot adds this (away from zero) before casting a set value to an integer (AP_Param)."""


def encode_value(kind: str, value: ParamValue) -> tuple[float, int]:
    """(float field, MAV_PARAM_TYPE) for a value: C-cast, ints as INT32, floats as REAL32."""
    if kind == "int":
        return float(int(value)), mavlink.MAV_PARAM_TYPE_INT32
    return float(value), mavlink.MAV_PARAM_TYPE_REAL32


ACCEPTED_TYPES: dict[str, tuple[int, ...]] = {
    "float": (mavlink.MAV_PARAM_TYPE_REAL32,),
    "int": (mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_REAL32),
}
"""The PARAM_SET param_types taken for each kind of parameter (the first is its own type)."""
FLOAT32_TINY = 1.1754943508222875e-38
"""The smallest normal float32: below it (but not 0) an integer set was encoded bytewise."""


def type_name(param_type: int) -> str:
    """MAV_PARAM_TYPE as its short name (UINT8, REAL32, ...), or the number if unknown."""
    entry = mavlink.enums["MAV_PARAM_TYPE"].get(param_type)
    if entry is None or param_type == mavlink.MAV_PARAM_TYPE_ENUM_END:
        return f"type {param_type}"
    return entry.name.removeprefix("MAV_PARAM_TYPE_")


def decode_value(kind: str, param_value: float) -> float | int | None:
    """The value a PARAM_SET carries for a parameter of `kind`; None for NaN or infinity.

    ArduPilot's AP_Param::set_float: an integer is the float plus 0.01 away from zero,
    truncated towards zero (the C cast).
    """
    if not math.isfinite(param_value):
        return None
    if kind != "int":
        return float(param_value)
    # In float32, as ArduPilot adds it; the cast truncates towards zero.
    step = np.float32(math.copysign(ROUNDING_ADDITION, param_value))
    return int(np.float32(param_value) + step)


def param_id_str(param_id: bytes | str) -> str:
    """A received param_id as text (pymavlink gives str or bytes; at most 16 chars, no NUL)."""
    if isinstance(param_id, bytes):
        param_id = param_id.decode("ascii", "replace")
    return param_id.split("\0", 1)[0]


class ParamProtocol:
    """Serves a ParamStore over MAVLink."""

    def __init__(
        self,
        store: ParamStore,
        system_id: int,
        component_id: int,
        broadcast: Callable[[Message], None],
        statustext: Callable[[int, str], None],
    ) -> None:
        self.store = store
        self.system_id = system_id
        self.component_id = component_id
        self._broadcast = broadcast
        self._statustext = statustext
        self._setting = False
        store.subscribe(self._on_change)

    def value_message(self, name: str) -> Message:
        """PARAM_VALUE for the current value of `name`."""
        spec = self.store.spec(name)
        value, ptype = encode_value(spec.kind, self.store.get(name))
        return mavlink.MAVLink_param_value_message(
            param_id=name.encode("ascii"), param_value=value, param_type=ptype,
            param_count=len(self.store), param_index=self.store.index(name))

    def _for_me(self, target_system: int, target_component: int) -> bool:
        return target_system == self.system_id and target_component in (
            self.component_id, mavlink.MAV_COMP_ID_ALL)

    def handle_request_list(self, send: Callable[[Message], None], msg: Message) -> None:
        """PARAM_REQUEST_LIST: every parameter, in index order, to the requester."""
        if not self._for_me(msg.target_system, msg.target_component):
            return
        for spec in self.store:
            send(self.value_message(spec.name))

    def handle_request_read(self, send: Callable[[Message], None], msg: Message) -> None:
        """PARAM_REQUEST_READ: one parameter by index (>= 0) or by name (index -1)."""
        if not self._for_me(msg.target_system, msg.target_component):
            return
        if msg.param_index >= 0:
            try:
                name = self.store.spec_at(msg.param_index).name
            except IndexError:
                log.info("param_read_bad_index", index=msg.param_index)
                return
        else:
            name = param_id_str(msg.param_id)
            if name not in self.store:
                log.info("param_read_unknown", param=name)
                return
        send(self.value_message(name))

    def handle_set(self, msg: Message) -> bool:
        """PARAM_SET: validate, apply, broadcast the resulting value; True if applied."""
        if not self._for_me(msg.target_system, msg.target_component):
            return False
        name = param_id_str(msg.param_id)
        if name not in self.store:
            self._statustext(mavlink.MAV_SEVERITY_WARNING, f"Param {name}: unknown parameter")
            return False
        kind = self.store.spec(name).kind
        value = decode_value(kind, msg.param_value)
        reason = ""
        if msg.param_type not in ACCEPTED_TYPES[kind]:
            reason = (f"{name} is {type_name(ACCEPTED_TYPES[kind][0])}, "
                      f"not {type_name(msg.param_type)}")
        elif value is None:
            reason = f"{name}: {msg.param_value} is not a number"
        elif kind == "int" and 0.0 < abs(msg.param_value) < FLOAT32_TINY:
            reason = (f"{name}: {msg.param_value:.3g} is a bytewise integer; "
                      "send integers as floats (12 as 12.0)")
        if reason:
            log.info("param_set_refused", param=name, param_type=msg.param_type,
                     reason=reason)
            self._statustext(mavlink.MAV_SEVERITY_WARNING, f"Param refused: {reason}")
            self._broadcast(self.value_message(name))
            return False
        assert value is not None
        self._setting = True
        try:
            ok, reason = self.store.set(name, value)
        finally:
            self._setting = False
        if not ok:
            log.info("param_set_refused", param=name, value=value, reason=reason)
            self._statustext(mavlink.MAV_SEVERITY_WARNING, f"Param refused: {reason}")
        self._broadcast(self.value_message(name))
        return ok

    def refuse_set(self, msg: Message, reason: str) -> None:
        """Answer a PARAM_SET the link will not apply (e.g. unsigned) with the current value."""
        name = param_id_str(msg.param_id)
        if name in self.store and self._for_me(msg.target_system, msg.target_component):
            self._broadcast(self.value_message(name))

    def _on_change(self, name: str, value: ParamValue) -> None:
        """A change from elsewhere in the daemon: tell every ground station."""
        if not self._setting:
            self._broadcast(self.value_message(name))
