"""Every parameter, set at run time, reaches each consumer its declaration names.

The walk is driven by the table (autopilot/params.py): for each parameter a new value is set
in the store the daemon's core listens to, one control step runs, and every field the
declaration says it drives is read back from the live object that uses it: the controller's
params, zone and guidance, the failsafe settings, the navigator, the target tracker, and,
over a loopback MAVLink link, the telemetry streams and the ground-station link.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import pytest

from autopilot.config import Config, param_defaults, parse_config
from autopilot.failsafes import Action, Settings
from autopilot.gcs.streams import STREAMS
from autopilot.params import (
    CONSUMERS,
    PARAMS,
    SPECS,
    ParamSpec,
    ParamStore,
    ParamValue,
    markdown_table,
)
from autopilot.vehicle import VehicleCore
from mpc.bompc import BompcParams
from mpc.guidance import GuidanceParams
from mpc.vessel import load_vessel
from tests.helpers.gcs import GcsClient, LinkThread, mavlink

CONFIG = '[target]\nsource = "mavlink"\n'
"""FOLL_SYSID drives the tracker when the target is a MAVLink system."""

CORE_CONSUMERS = ("bompc", "zone", "guidance", "failsafe", "navigation", "tracker")
LINK_CONSUMERS = ("link", "stream")


def _core(controller: str = "bompc") -> VehicleCore:
    cfg = parse_config(CONFIG + f'[control]\ncontroller = "{controller}"\n')
    store = ParamStore(defaults=param_defaults(cfg))
    return VehicleCore(cfg, load_vessel("dtmb5415"), store)


def _new_value(store: ParamStore, spec: ParamSpec) -> ParamValue:
    """A value unlike the current one that the store accepts (ranges and cross-rules)."""
    now = store.get(spec.name)
    span = spec.max - spec.min
    candidates = [now * 0.5, now * 2.0, now + 1.0, now - 1.0, spec.min + span / 3.0,
                  spec.min, spec.max]
    for c in candidates:
        value = round(c) if spec.kind == "int" else c
        converted, _ = store.validate(spec.name, value)
        if converted is not None and converted != now:
            return converted
    raise AssertionError(f"{spec.name}: no other acceptable value found")


def _read(core: VehicleCore, consumer: str, name: str) -> Any:
    """The field as the live consumer holds it now."""
    c: Any = core.controller
    if consumer == "bompc":
        return getattr(c.params, name)
    if consumer == "zone":
        return getattr(c.zone, name)
    if consumer == "guidance":
        return getattr(c.guidance, name)
    if consumer == "failsafe":
        return getattr(core.settings(), name)
    if consumer == "navigation":
        return getattr(core.nav, name)
    if consumer == "tracker" and name == "follow_sysid":
        return core.tracker.follow_id
    return getattr(core.tracker, name)


EXPECTED: dict[str, Callable[[ParamValue], Any]] = {
    "failsafe.gcs_action": lambda v: {0: Action.WARN, 1: Action.HOLD}[int(v)],
    "failsafe.resume_follow": lambda v: v == 1,
    "tracker.follow_sysid": lambda v: str(int(v)) if v else None,
}
"""How a consumer holds a value that is not the number itself."""


def test_every_parameter_drives_a_known_consumer() -> None:
    """Each parameter names at least one field, each of a consumer the table describes."""
    for spec in PARAMS:
        assert spec.drives, f"{spec.name} drives nothing"
        for d in spec.drives:
            consumer, _, name = d.partition(".")
            assert consumer in CONSUMERS and name, f"{spec.name}: {d!r}"
    assert set(CONSUMERS) == set(CORE_CONSUMERS) | set(LINK_CONSUMERS)  # all walked below


@pytest.mark.parametrize("controller", ["bompc", "pid"])
def test_every_parameter_set_at_run_time_reaches_its_consumers(controller: str) -> None:
    """Set each parameter to a new value; after one control step every consumer holds it."""
    core = _core(controller)
    t = 0.0
    checked = 0
    for spec in PARAMS:
        targets = [d for d in spec.drives if d.partition(".")[0] in CORE_CONSUMERS]
        if controller == "pid":  # the baseline has no MPC weights
            targets = [d for d in targets if not d.startswith("bompc.")]
        if not targets:
            continue
        value = _new_value(core.params, spec)
        ok, why = core.params.set(spec.name, value)
        assert ok, why
        t += 1.0
        core.control_step(t)
        for d in targets:
            consumer, _, name = d.partition(".")
            want = EXPECTED.get(d, lambda v: v)(value)
            got = _read(core, consumer, name)
            assert got == pytest.approx(want) if isinstance(want, float) else got == want, (
                f"{spec.name} = {value}: {d} is {got!r}, not {want!r}")
            checked += 1
    assert checked == sum(1 for s in PARAMS for d in s.drives
                          if d.partition(".")[0] in CORE_CONSUMERS
                          and not (controller == "pid" and d.startswith("bompc.")))


def test_config_keys_take_their_defaults_from_the_parameter_table() -> None:
    """Every key that seeds a parameter defaults to the table's value; every seed key exists."""
    cfg = Config()
    keyed = [s for s in PARAMS if s.config_key]
    assert {s.name for s in keyed} >= {"TRK_D1", "FS_GNSS_TMO", "FS_GCS_ACT", "FOLL_SYSID"}
    defaults = param_defaults(cfg)
    for spec in keyed:
        assert defaults[spec.name] == spec.default, spec.name


def test_shipped_config_values_obey_the_parameter_table() -> None:
    """config.toml's seeded values and [params] are inside the table's ranges and rules."""
    from tests.helpers.paths import REPO

    cfg = parse_config((REPO / "config.toml").read_text())
    store = ParamStore(defaults=param_defaults(cfg))
    for name, value in param_defaults(cfg).items():
        assert store.get(name) == value
    # The failsafe section restates the table's defaults: it documents them.
    for spec in PARAMS:
        if spec.config_key.startswith("failsafe."):
            assert store.get(spec.name) == spec.default, spec.name


def test_consumers_own_defaults_agree_with_the_table() -> None:
    """BompcParams, GuidanceParams and failsafes.Settings default to the declared values."""
    owners: dict[str, Any] = {"bompc": BompcParams(), "guidance": GuidanceParams(),
                              "failsafe": Settings()}
    for spec in PARAMS:
        for d in spec.drives:
            consumer, _, name = d.partition(".")
            if consumer in owners:
                want = EXPECTED.get(d, lambda v: v)(spec.default)
                assert getattr(owners[consumer], name) == want, f"{spec.name} vs {d}"


def test_every_stream_rate_names_a_declared_parameter() -> None:
    """Each telemetry stream with a rate parameter names one the table declares as a rate."""
    named = {s.param for s in STREAMS if s.param is not None}
    declared = {s.name for s in PARAMS if "stream.rate_hz" in s.drives}
    assert named == declared


def test_link_parameters_set_at_run_time_reach_the_link() -> None:
    """Over loopback: SR_* rates, FOLL_SYSID and FS_GCS_TMO set by PARAM_SET take effect."""
    link_specs = [s for s in PARAMS if any(d.partition(".")[0] in LINK_CONSUMERS
                                           for d in s.drives)]
    with LinkThread() as server:
        gcs = GcsClient(server.port)
        other = GcsClient(server.port, sysid=254)
        target = GcsClient(server.port, sysid=42, compid=1)
        try:
            gcs.heartbeat()
            gcs.wait("HEARTBEAT")
            rates: dict[str, float] = {}
            for spec in link_specs:
                if "stream.rate_hz" in spec.drives:
                    value = 0.0 if spec.default > 0.0 else 4.0
                    rates[spec.name] = value
                    _param_set(gcs, spec.name, value)
            gcs.drain(0.5)
            seen = gcs.collect([_msg_name(n) for n in rates], 2.0)
            for name, hz in rates.items():
                count = sum(1 for m in seen if m.get_type() == _msg_name(name))
                if hz == 0.0:
                    assert count == 0, f"{name} = 0 but {count} {_msg_name(name)} sent"
                else:
                    assert count >= 4, f"{name} = {hz} Hz but {count} in 2 s"

            _param_set(gcs, "FOLL_SYSID", 42)
            _send_position(other)
            _send_position(target)
            gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            reports = server.call(lambda: [r.system_id for r in server.vehicle.target_reports])
            assert reports == [42]

            _param_set(gcs, "FS_GCS_TMO", SPECS["FS_GCS_TMO"].min)  # 1 s
            gcs.heartbeat()
            time.sleep(SPECS["FS_GCS_TMO"].min + 0.3)
            other.heartbeat()
            gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            assert server.call(lambda: server.link.active_gcs) == 254  # default 10 s: still 255
        finally:
            for c in (gcs, other, target):
                c.close()


_STREAM_MESSAGES = {s.param: mavlink.mavlink_map[s.msg_id].msgname for s in STREAMS
                    if s.param is not None}


def _msg_name(param: str) -> str:
    return _STREAM_MESSAGES[param]


def _param_set(gcs: GcsClient, name: str, value: float) -> None:
    """PARAM_SET over the link (an integer C-cast as INT32); wait for its PARAM_VALUE."""
    if SPECS[name].kind == "int":
        wire = float(int(value))
        gcs.mav.param_set_send(1, 1, name.encode(), wire, mavlink.MAV_PARAM_TYPE_INT32)
    else:
        wire = float(value)
        gcs.mav.param_set_send(1, 1, name.encode(), wire, mavlink.MAV_PARAM_TYPE_REAL32)
    m = gcs.wait("PARAM_VALUE", cond=lambda m: m.param_id == name)
    assert m.param_value == pytest.approx(wire, nan_ok=True)


def _send_position(client: GcsClient) -> None:
    client.mav.global_position_int_send(1000, int(63.45e7), int(10.41e7), 2000, 0, 100, 0, 0,
                                        9000)


def test_the_documented_parameter_table_is_the_declaration() -> None:
    """docs/gcs.md lists every parameter as declared (`params.markdown_table()` regenerates it)."""
    from tests.helpers.paths import REPO

    assert markdown_table() in (REPO / "docs" / "gcs.md").read_text()
