"""The MAVLink parameter protocol over a `ParamStore`.

PARAM_REQUEST_LIST (to this component or MAV_COMP_ID_ALL) answers every parameter to the
requester; PARAM_REQUEST_READ answers one, by name or by index; PARAM_SET is validated by the
store and always answered with a PARAM_VALUE broadcast to every link: the new value, or the
unchanged current value when the set is refused (plus a STATUSTEXT saying why). Changes made
by the daemon itself are broadcast too, so every ground station's cache stays right.

Integer parameters travel bytewise (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE): the
int32's four bytes are sent as the float field's four bytes, as QGC and MAVSDK expect from a
non-ArduPilot autopilot. A PARAM_SET must carry the parameter's own type (REAL32 for a float,
INT32 for an integer); for an integer REAL32 is accepted too, read C-cast (ArduPilot's
convention, pymavlink's default type). Any other type is refused: reading the float's bits as
that type would turn NaN or 2.0 into 0.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable

import structlog
from pymavlink.dialects.v20 import development as mavlink

from autopilot.gcs.transport import Message
from autopilot.params import ParamStore, ParamValue

log = structlog.get_logger(__name__)

_INT_TYPES: dict[int, str] = {
    mavlink.MAV_PARAM_TYPE_UINT8: "<B", mavlink.MAV_PARAM_TYPE_INT8: "<b",
    mavlink.MAV_PARAM_TYPE_UINT16: "<H", mavlink.MAV_PARAM_TYPE_INT16: "<h",
    mavlink.MAV_PARAM_TYPE_UINT32: "<I", mavlink.MAV_PARAM_TYPE_INT32: "<i",
}


def encode_value(kind: str, value: ParamValue) -> tuple[float, int]:
    """(float field, MAV_PARAM_TYPE) for a value: ints bytewise as INT32, floats as REAL32."""
    if kind == "int":
        return struct.unpack("<f", struct.pack("<i", int(value)))[0], mavlink.MAV_PARAM_TYPE_INT32
    return float(value), mavlink.MAV_PARAM_TYPE_REAL32


ACCEPTED_TYPES: dict[str, tuple[int, ...]] = {
    "float": (mavlink.MAV_PARAM_TYPE_REAL32,),
    "int": (mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_REAL32),
}
"""The PARAM_SET param_types taken for each kind of parameter (the first is its own type)."""


def type_name(param_type: int) -> str:
    """MAV_PARAM_TYPE as its short name (UINT8, REAL32, ...), or the number if unknown."""
    entry = mavlink.enums["MAV_PARAM_TYPE"].get(param_type)
    if entry is None or param_type == mavlink.MAV_PARAM_TYPE_ENUM_END:
        return f"type {param_type}"
    return entry.name.removeprefix("MAV_PARAM_TYPE_")


def decode_value(param_value: float, param_type: int) -> float | int:
    """The value a PARAM_SET carries, read bytewise according to its declared MAV_PARAM_TYPE.

    Only meaningful for a type the parameter accepts (`ACCEPTED_TYPES`): ParamProtocol
    refuses the others before decoding.
    """
    fmt = _INT_TYPES.get(param_type)
    if fmt is None:  # REAL32: the float as is
        return float(param_value)
    raw = struct.pack("<f", param_value)
    size = struct.calcsize(fmt)
    return int(struct.unpack(fmt, raw[:size])[0])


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
        if msg.param_type not in ACCEPTED_TYPES[kind]:
            own = type_name(ACCEPTED_TYPES[kind][0])
            reason = f"{name} is {own}, not {type_name(msg.param_type)}"
            log.info("param_set_refused", param=name, param_type=msg.param_type, reason=reason)
            self._statustext(mavlink.MAV_SEVERITY_WARNING, f"Param refused: {reason}")
            self._broadcast(self.value_message(name))
            return False
        value = self._decode(name, msg.param_value, msg.param_type)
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

    def _decode(self, name: str, param_value: float, param_type: int) -> float | int:
        """Bytewise decoding, with a C-cast fallback for integer parameters.

        `param_type` is one the parameter accepts (handle_set refuses the others). MAVProxy
        (ArduPilot's convention) sends integers C-cast (12 as 12.0) even to a bytewise
        autopilot. For this table the two readings cannot be confused: a bytewise integer in
        range reads as a denormal float, a C-cast one as a huge integer.
        """
        value = decode_value(param_value, param_type)
        spec = self.store.spec(name)
        if (spec.kind == "int" and param_type in _INT_TYPES
                and not spec.min <= value <= spec.max
                and math.isfinite(param_value) and param_value == math.floor(param_value)
                and spec.min <= param_value <= spec.max):
            return int(param_value)
        return value

    def refuse_set(self, msg: Message, reason: str) -> None:
        """Answer a PARAM_SET the link will not apply (e.g. unsigned) with the current value."""
        name = param_id_str(msg.param_id)
        if name in self.store and self._for_me(msg.target_system, msg.target_component):
            self._broadcast(self.value_message(name))

    def _on_change(self, name: str, value: ParamValue) -> None:
        """A change from elsewhere in the daemon: tell every ground station."""
        if not self._setting:
            self._broadcast(self.value_message(name))
