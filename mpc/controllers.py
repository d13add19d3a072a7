"""Build a distance-keeping controller by name: "bompc" (the paper's MPC) or "pid" (baseline)."""

from __future__ import annotations

import dataclasses
from typing import Any

from mpc.guidance import GuidanceParams, Zone
from mpc.types import Controller

CONTROLLER_NAMES = ("bompc", "pid")


def setting_names(name: str) -> frozenset[str]:
    """What a scenario's ``[controller.<name>]`` table may set: the fields of the
    controller's params (BOMPC) or gains (the PID, and its ``dt_s``)."""
    return frozenset(setting_kinds(name))


def setting_kinds(name: str) -> dict[str, str]:
    """Each setting of :func:`setting_names` with the kind of value it takes: "bool",
    "int", "float" or "str" (a field declared ``float | None`` takes a float)."""
    if name == "pid":
        from mpc.pid import PidGains

        fields, extra = dataclasses.fields(PidGains), {"dt_s": "float"}
    elif name == "bompc":
        from mpc.bompc import BompcParams  # lazy: the MPC pulls in the QP solvers

        fields, extra = dataclasses.fields(BompcParams), {}
    else:
        raise ValueError(f"unknown controller {name!r} (known: {', '.join(CONTROLLER_NAMES)})")
    kinds = {f.name: _kind(f.type) for f in fields}
    return {**kinds, **extra}


def _kind(declared: Any) -> str:
    """The kind of a field's declared type, as annotations name it (``from __future__
    import annotations`` makes them strings)."""
    text = declared if isinstance(declared, str) else getattr(declared, "__name__", str(declared))
    first = text.split("|")[0].strip()
    if first not in ("bool", "int", "float", "str"):
        raise TypeError(f"setting of declared type {text!r} has no scenario-file kind")
    return first


def coerce_fields(cls: type, overrides: dict[str, Any]) -> dict[str, Any]:
    """The overrides that name fields of the dataclass ``cls``, integral floats as ints."""
    types = {f.name: f.type for f in dataclasses.fields(cls)}
    return {k: _coerce(k, v, types[k]) for k, v in overrides.items() if k in types}


def _split(cls: type, overrides: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """An instance of the dataclass ``cls`` from the overrides that name its fields."""
    mine = coerce_fields(cls, overrides)
    rest = {k: v for k, v in overrides.items() if k not in mine}
    return (cls(**mine) if mine else None), rest


def _coerce(name: str, value: Any, declared: Any) -> Any:
    """Scenario and parameter files carry numbers as floats: an integral one fills an int."""
    if declared in (int, "int") and isinstance(value, float):
        if not value.is_integer():
            raise ValueError(f"controller parameter {name!r} must be an integer, got {value}")
        return int(value)
    return value


def build_controller(
    name: str, vessel: Any, zone: Zone, guidance: GuidanceParams | None = None,
    **overrides: Any,
) -> Controller:
    """A controller by name; ``overrides`` set fields of its params/gains, or its constructor."""
    key = name.strip().lower()
    if key == "pid":
        from mpc.pid import AdaptivePid, PidGains

        gains, rest = _split(PidGains, overrides)
        _reject(name, rest, {"dt_s"})
        return AdaptivePid(vessel, zone, guidance=guidance, gains=gains, **rest)
    if key == "bompc":
        from mpc.bompc import Bompc, BompcParams  # lazy: the MPC pulls in the QP solvers

        params, rest = _split(BompcParams, overrides)
        _reject(name, rest, set())
        return Bompc(vessel, zone, params=params, guidance=guidance)
    raise ValueError(f"unknown controller {name!r} (known: {', '.join(CONTROLLER_NAMES)})")


def _reject(name: str, rest: dict[str, Any], allowed: set[str]) -> None:
    """One-line ValueError for an override the controller does not have."""
    bad = sorted(set(rest) - allowed)
    if bad:
        raise ValueError(f"controller {name!r} has no parameter {bad[0]!r}")
