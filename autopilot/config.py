"""The daemon's configuration: config.toml parsed once into a validated, frozen object.

Every key is declared once here with its type and rule, except the keys that seed a run-time
parameter: their default, meaning and range are the parameter table's (autopilot/params.py),
named here by `_param`. A bad file is reported as one line per problem, each naming the key
and the rule it breaks; nothing half-valid is used.
"""

from __future__ import annotations

import ipaddress
import math
import os
import re
import socket
import stat
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, get_type_hints

from autopilot.params import CONSTRAINTS, PARAMS, SPECS
from mpc.types import TRACKERS


class ConfigError(ValueError):
    """A configuration file that cannot be used; ``problems`` holds one line per fault."""

    def __init__(self, problems: list[str]) -> None:
        super().__init__("\n".join(problems))
        self.problems = problems


def _rule(
    *, ge: float | None = None, gt: float | None = None, le: float | None = None,
    choices: tuple[str, ...] | None = None, doc: str = "",
) -> dict[str, Any]:
    return {"ge": ge, "gt": gt, "le": le, "choices": choices, "doc": doc}


def _f(default: Any, **rule: Any) -> Any:
    return field(default=default, metadata=_rule(**rule))


def _param(name: str, *, flag: bool = False) -> Any:
    """A key that seeds parameter `name`: its default and meaning are the table's, and its
    value is checked against the table's range (`_check_seeded_params`). A choice takes the
    table's labels as its words; `flag` makes a 0/1 parameter a true/false key."""
    spec = SPECS[name]
    default: Any
    if spec.labels:
        default = spec.labels[int(spec.default)]
    elif flag:
        default = bool(spec.default)
    else:
        default = int(spec.default) if spec.kind == "int" else float(spec.default)
    meta = _rule(choices=spec.labels or None, doc=spec.description) | {"param": name}
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class VehicleConfig:
    """Identity and hull."""

    system_id: int = _f(1, ge=1, le=254)
    component_id: int = _f(1, ge=1, le=254)
    vessel: str = _f("dtmb5415_2m", doc="vessel file: a built-in name or a path")


@dataclass(frozen=True)
class GnssReceiverConfig:
    """One GNSS receiver: where its bytes come from and where its antenna sits."""

    url: str = _f("", doc="transport URL; empty disables the receiver")
    protocol: str = _f("nmea", choices=("nmea", "ubx", "auto"))
    antenna_x_m: float = _f(0.0, doc="antenna forward of the reference point")
    antenna_y_m: float = _f(0.0, doc="antenna to starboard of the reference point")
    rate_hz: float = _f(10.0, gt=0.0, le=50.0)


@dataclass(frozen=True)
class GnssConfig:
    """The bow and stern receivers and how heading is made from them."""

    bow: GnssReceiverConfig = field(default_factory=GnssReceiverConfig)
    stern: GnssReceiverConfig = field(default_factory=GnssReceiverConfig)
    heading_source: str = _f("baseline", choices=("baseline", "relposned", "hdt"))
    min_quality: str = _f("float", choices=("single", "dgps", "float", "fixed"))
    cog_min_speed_mps: float = _f(0.5, ge=0.0, doc="single-antenna heading from COG above it")


@dataclass(frozen=True)
class ActuatorConfig:
    """The STM32 actuator board."""

    url: str = _f("", doc="transport URL of the board")
    setpoint_rate_hz: float = _f(20.0, ge=10.0, le=100.0)
    n_max_rps: float = _f(math.inf, gt=0.0, doc="cap below the vessel file's n_max")
    rudder_max_deg: float = _f(35.0, gt=0.0, le=45.0)
    rudder_rate_max_deg_s: float = _f(math.inf, gt=0.0)
    n_rate_max_rps_s: float = _f(math.inf, gt=0.0)


@dataclass(frozen=True)
class TargetConfig:
    """Where the target's observations come from."""

    source: str = _f("ais", choices=("ais", "radar", "mavlink"))
    url: str = _f("", doc="transport URL for ais/radar; mavlink uses the GCS links")
    mmsi: int = _f(0, ge=0, le=999_999_999, doc="AIS: MMSI to follow (0 = first seen)")
    radar_target: int = _f(0, ge=0, le=99, doc="radar: TTM target number (0 = first)")
    follow_sysid: int = _param("FOLL_SYSID")
    tracker: str = _f("singer", choices=TRACKERS,
                      doc="singer: one Singer-model Kalman filter; imm: the multiple-model "
                          "tracker (docs/navigation.md)")
    weave: bool = _f(False, doc="forecast a weaving target along the sinusoid fitted to its "
                                "recent course (mpc.weave, docs/navigation.md)")
    rate_hz: float = _f(0.0, ge=0.0, le=50.0,
                        doc="expected report rate; 0 = the source's (radar 0.4, AIS 0.1, "
                            "MAVLink 1)")
    position_sigma_m: float = _f(0.0, ge=0.0, doc="1σ of a reported position; 0 = source's")
    range_sigma_m: float = _f(0.0, ge=0.0, doc="radar: 1σ of range; 0 = 10 m")
    bearing_sigma_deg: float = _f(0.0, ge=0.0, le=45.0, doc="radar: 1σ of bearing; 0 = 0.5°")
    velocity_sigma_mps: float = _f(0.0, ge=0.0,
                                   doc="1σ of AIS SOG or MAVLink velocity; 0 = source's")


@dataclass(frozen=True)
class GcsConfig:
    """The ground-station links."""

    endpoints: list[str] = field(default_factory=lambda: ["udpin:0.0.0.0:14550"])
    signing_key_file: str = _f("", doc="32-byte key; empty disables signing")
    tlog: bool = _f(True)


@dataclass(frozen=True)
class ControlConfig:
    """The controller and its defaults (tunable at run time as parameters)."""

    controller: str = _f("bompc", choices=("bompc", "pid"))
    period_s: float = _f(1.0, ge=0.05, le=10.0, doc="T_c: a solve must fit in it")
    d1_m: float = _param("TRK_D1")
    d2_m: float = _param("TRK_D2")
    d_t_m_per_rad: float = _param("TRK_DT")
    horizon_steps: int = _param("MPC_NP")
    control_steps: int = _param("MPC_NC")
    solver: str = _f("daqp")
    speed_max_mps: float = _param("SPD_MAX")


@dataclass(frozen=True)
class FailsafeConfig:
    """Failsafe timeouts and actions."""

    gnss_timeout_s: float = _param("FS_GNSS_TMO")
    heading_timeout_s: float = _param("FS_HDG_TMO")
    target_timeout_s: float = _param("FS_TGT_TMO")
    actuator_timeout_s: float = _param("FS_ACT_TMO")
    actuator_action: str = _param("FS_ACT_ACT")
    gcs_timeout_s: float = _param("FS_GCS_TMO")
    gcs_action: str = _param("FS_GCS_ACT")
    resume_follow: bool = _param("FS_RESUME", flag=True)


@dataclass(frozen=True)
class LoggingConfig:
    """Where the event log goes."""

    dir: str = _f("logs")
    level: str = _f("info", choices=("debug", "info", "warning", "error"))
    rotate_mb: float = _f(50.0, ge=0.01, le=10240.0)
    keep: int = _f(10, ge=1, le=1000)


@dataclass(frozen=True)
class Config:
    """The whole configuration; ``source`` is the file it came from (or None)."""

    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    gnss: GnssConfig = field(default_factory=GnssConfig)
    actuators: ActuatorConfig = field(default_factory=ActuatorConfig)
    target: TargetConfig = field(default_factory=TargetConfig)
    gcs: GcsConfig = field(default_factory=GcsConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    failsafe: FailsafeConfig = field(default_factory=FailsafeConfig)
    logging: LoggingConfig = field(default_factory=LoggingConfig)
    params: dict[str, float] = field(default_factory=dict)
    """Parameter defaults by name ([params]); the parameter table gives names and ranges."""
    source: Path | None = None

    @property
    def base_dir(self) -> Path:
        """The folder relative paths in the file are taken from."""
        return self.source.parent if self.source else Path.cwd()

    def resolve(self, path: str) -> Path:
        """A path from the file, relative to the file's folder."""
        p = Path(path).expanduser()
        return p if p.is_absolute() else self.base_dir / p

    @property
    def vessel_is_path(self) -> bool:
        """True if vehicle.vessel names a file (it holds a "/" or ends in .toml), not a built-in."""
        v = self.vehicle.vessel
        return "/" in v or v.endswith(".toml")

    def vessel_ref(self) -> str:
        """The vessel as load_vessel takes it: a built-in name or a path relative to the file."""
        v = self.vehicle.vessel
        return str(self.resolve(v)) if self.vessel_is_path else v

    @property
    def params_file(self) -> Path:
        """The persisted-parameter file, next to the config."""
        stem = self.source.stem if self.source else "config"
        return self.base_dir / f"{stem}.params.json"


def param_seeds(cfg: Config) -> list[tuple[str, str, float]]:
    """(config key, parameter name, value) for every parameter a config key seeds.

    The keys are the table's `config_key`s; a choice's word becomes its index, true/false 1/0.
    """
    seeds: list[tuple[str, str, float]] = []
    for spec in PARAMS:
        if not spec.config_key:
            continue
        section, key = spec.config_key.split(".")
        value = getattr(getattr(cfg, section), key)
        if spec.labels:
            value = spec.labels.index(value)
        elif isinstance(value, bool):
            value = int(value)
        seeds.append((spec.config_key, spec.name, value))
    return seeds


def param_defaults(cfg: Config) -> dict[str, float]:
    """Parameter defaults that config.toml sets (the rest come from the parameter table)."""
    out = {name: value for _key, name, value in param_seeds(cfg)}
    out.update(cfg.params)  # [params] last: the file's explicit parameter defaults
    return out


def _shown(value: Any) -> str:
    """A value for a problem line: its repr, but an integer beyond float range by its size."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 2**1023:
        return f"an integer of about {int(value.bit_length() * math.log10(2)) + 1} digits"
    return repr(value)


def _breaks_lines(text: str) -> bool:
    """True if `text` holds a line break by any rule Python knows (str.splitlines)."""
    return len(f"x{text}x".splitlines()) != 1


def _key_path(prefix: str, key: str, where: str) -> tuple[str, str]:
    """(the name a problem starts with, the key as the problem shows it) for a key in a table.

    A key holding a line break cannot head a one-line problem, so the problem names its
    table (or `where`, the file, at top level) and shows the key quoted and escaped.
    """
    if _breaks_lines(key):
        return prefix or where, f" {key!r}"
    return (f"{prefix}.{key}" if prefix else key), ""


def _check_value(key: str, value: Any, typ: Any, meta: dict[str, Any], problems: list[str]) -> Any:
    """Check one scalar against its declared type and rule; return it converted."""
    if typ is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            problems.append(f"{key}: must be a number (got {value!r})")
            return None
        try:
            value = float(value)
        except OverflowError:
            problems.append(f"{key}: must be a number within float range (got {_shown(value)})")
            return None
        if math.isnan(value):
            problems.append(f"{key}: must be a number (got nan)")
            return None
    elif typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            problems.append(f"{key}: must be an integer (got {value!r})")
            return None
    elif typ is bool:
        if not isinstance(value, bool):
            problems.append(f"{key}: must be true or false (got {value!r})")
            return None
    elif typ is str:
        if not isinstance(value, str):
            problems.append(f"{key}: must be a string (got {value!r})")
            return None
    elif typ == list[str]:
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            problems.append(f"{key}: must be a list of strings (got {value!r})")
            return None
        return list(value)
    if meta.get("choices") and value not in meta["choices"]:
        problems.append(f"{key}: must be one of {', '.join(meta['choices'])} (got {value!r})")
        return None
    if typ in (int, float):
        if meta.get("gt") is not None and not value > meta["gt"]:
            problems.append(f"{key}: must be > {meta['gt']:g} (got {_shown(value)})")
            return None
        if meta.get("ge") is not None and not value >= meta["ge"]:
            problems.append(f"{key}: must be ≥ {meta['ge']:g} (got {_shown(value)})")
            return None
        if meta.get("le") is not None and not value <= meta["le"]:
            problems.append(f"{key}: must be ≤ {meta['le']:g} (got {_shown(value)})")
            return None
    return value


def build_section(cls: type, table: Any, prefix: str, problems: list[str],
                  where: str = "config") -> Any:
    """Build a config dataclass from a TOML table, collecting every problem.

    `where` names the file, for a problem about the top-level table itself.
    """
    if not isinstance(table, dict):
        problems.append(f"{prefix}: must be a table (got {table!r})")
        return cls()
    hints = get_type_hints(cls)
    known = {f.name: f for f in fields(cls) if not (cls is Config and f.name == "source")}
    kwargs: dict[str, Any] = {}
    for key, value in table.items():
        dotted = f"{prefix}.{key}" if prefix else key
        if key not in known:
            named, shown = _key_path(prefix, key, where)
            problems.append(f"{named}: unknown key{shown}{_close_match(key, list(known))}")
            continue
        typ = hints[key]
        if cls is Config and key == "params":
            kwargs[key] = _check_params(value, problems)
            continue
        if isinstance(typ, type) and hasattr(typ, "__dataclass_fields__"):
            kwargs[key] = build_section(typ, value, dotted, problems)
            continue
        checked = _check_value(dotted, value, typ, dict(known[key].metadata), problems)
        if checked is not None:
            kwargs[key] = checked
    return cls(**kwargs)


def _check_params(table: Any, problems: list[str]) -> dict[str, float]:
    """[params]: known parameter names, numbers inside each parameter's range."""
    if not isinstance(table, dict):
        problems.append(f"params: must be a table (got {table!r})")
        return {}
    specs = {p.name: p for p in PARAMS}
    out: dict[str, float] = {}
    for name, value in table.items():
        spec = specs.get(name)
        if spec is None:
            named, shown = _key_path("params", name, "params")
            problems.append(f"{named}: unknown parameter{shown}{_close_match(name, list(specs))}")
            continue
        checked, why = spec.check(value)
        if checked is None:
            problems.append(f"params.{name}: {why.removeprefix(f'{name}: ')}")
            continue
        out[name] = checked
    return out


def _close_match(key: str, names: list[str]) -> str:
    import difflib

    match = difflib.get_close_matches(key, names, n=1)
    return f" (did you mean {match[0]!r}?)" if match else ""


def _cross_checks(cfg: Config, problems: list[str]) -> None:
    """Rules that span keys, and the files the config names."""
    _check_seeded_params(cfg, problems)
    _check_paths(cfg, problems)
    _check_links(cfg, problems)
    try:
        import qpsolvers

        if cfg.control.solver not in qpsolvers.available_solvers:
            problems.append(
                f"control.solver: not an installed QP solver ({cfg.control.solver!r}; "
                f"installed: {', '.join(sorted(qpsolvers.available_solvers))})"
            )
    except ImportError:  # pragma: no cover - qpsolvers is a hard dependency
        pass


def _check_seeded_params(cfg: Config, problems: list[str]) -> None:
    """Every value config.toml seeds a parameter with obeys that parameter's range and the
    table's cross-parameter rules, so a config that validates gives a usable ParamStore.

    A broken rule is reported at the [params] entry involved, else at the config key of the
    rule's last parameter (TRK_D2 < TRK_D1: control.d2_m).
    """
    all_in_range = True
    for key, name, value in param_seeds(cfg):
        checked, why = SPECS[name].check(value)
        if checked is None:
            problems.append(f"{key}: {why.removeprefix(f'{name}: ')} (parameter {name})")
            all_in_range = False
    if not all_in_range:
        return
    values = {s.name: s.default for s in PARAMS} | param_defaults(cfg)
    for message, holds, names in CONSTRAINTS:
        if holds(values):
            continue
        from_params = [n for n in names if n in cfg.params]
        key = f"params.{from_params[0]}" if from_params else SPECS[names[-1]].config_key
        shown = ", ".join(f"{n}={values[n]:g}" for n in names)
        problems.append(f"{key}: {message} (got {shown})")


def _expands(key: str, text: str, problems: list[str]) -> bool:
    """True if a path from the file can be expanded (~user must be a known user)."""
    try:
        Path(text).expanduser()
    except RuntimeError:  # ~nosuchuser, or no home folder for ~
        problems.append(f"{key}: cannot expand {text!r} (no such user, or no home folder)")
        return False
    return True


def _check_paths(cfg: Config, problems: list[str]) -> None:
    """The vessel file and signing key exist; every path the file names can be resolved."""
    from mpc.vessel import VesselFileError, list_vessels, load_vessel

    vessel = cfg.vehicle.vessel
    if not cfg.vessel_is_path or _expands("vehicle.vessel", vessel, problems):
        found = (Path(cfg.vessel_ref()).is_file() if cfg.vessel_is_path
                 else vessel in list_vessels())
        if not found:
            problems.append(f"vehicle.vessel: no such vessel name or file ({vessel!r}; "
                            f"built-in: {', '.join(list_vessels())})")
        else:
            try:
                load_vessel(cfg.vessel_ref())
            except VesselFileError as exc:
                problems.append(f"vehicle.vessel: {exc}")
    key_file = cfg.gcs.signing_key_file
    if key_file and _expands("gcs.signing_key_file", key_file, problems):
        key_path = cfg.resolve(key_file)
        if not key_path.is_file():
            what = "not a file" if key_path.exists() else "file not found"
            problems.append(f"gcs.signing_key_file: {what} ({str(key_path)!r})")
        else:
            from autopilot.gcs.signing import SigningKeyError, load_key

            try:
                load_key(key_path)
            except SigningKeyError as exc:
                problems.append(f"gcs.signing_key_file: {_one_line(exc, str(key_path))}")
    if _expands("logging.dir", cfg.logging.dir, problems):
        _check_log_dir(cfg.resolve(cfg.logging.dir), problems)


def _check_log_dir(path: Path, problems: list[str]) -> None:
    """The log folder is a folder the daemon can write, or can be made in one it can."""
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        named = "is" if probe == path else f"would be inside {str(probe)!r}, which is"
        problems.append(f"logging.dir: {str(path)!r} {named} not a folder")
    elif not os.access(probe, os.W_OK | os.X_OK):
        problems.append(f"logging.dir: {str(probe)!r} is not writable")


def _check_links(cfg: Config, problems: list[str]) -> None:
    """Every device URL and ground-station endpoint is one its transport can open."""
    from autopilot.gcs.transport import LinkEndpoint
    from drivers.transport import parse_url

    before = len(problems)
    urls = {"gnss.bow.url": cfg.gnss.bow.url, "gnss.stern.url": cfg.gnss.stern.url,
            "actuators.url": cfg.actuators.url, "target.url": cfg.target.url}
    for key, url in urls.items():
        if not url:
            continue  # empty: the device is not configured (reported at start-up)
        try:
            parse_url(url)
        except ValueError as exc:  # BadUrlError, or int() of a digit str.isdigit() admits
            problems.append(f"{key}: {_one_line(exc, url)}")
        else:
            _check_device_url(key, url, problems)
    if not cfg.gcs.endpoints:
        problems.append("gcs.endpoints: needs at least one endpoint")
    for text in cfg.gcs.endpoints:
        try:
            LinkEndpoint.parse(text)
        except ValueError as exc:  # EndpointError, or as above
            problems.append(f"gcs.endpoints: {_one_line(exc, text)}")
        else:
            _check_endpoint(text, problems)
    if len(problems) == before:  # every URL parsed: compare them
        _check_unique_links(cfg, problems)


_LABEL = r"(?!-)[A-Za-z0-9-]{1,63}(?<!-)"
_HOSTNAME = re.compile(rf"^(?=.{{1,253}}$){_LABEL}(\.{_LABEL})*\.?$")
_BAUD_TYPO = re.compile(r"^(.+):([A-Za-z0-9_]+)$")


def _check_host(key: str, text: str, host: str, problems: list[str]) -> None:
    """A host is an IP literal, or a well-formed name that resolves now."""
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if ":" in host:  # IPv6 literal
        try:
            ipaddress.IPv6Address(host.split("%", 1)[0])
        except ValueError:
            problems.append(f"{key}: {text!r}: host {host!r} is not an IPv6 address")
        return
    if re.fullmatch(r"[0-9.]+", host):
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            problems.append(f"{key}: {text!r}: host {host!r} is not an IPv4 address")
        return
    if not _HOSTNAME.match(host):
        hint = " (no '//' after the scheme)" if host.startswith("/") else ""
        problems.append(f"{key}: {text!r}: host {host!r} is not an address or host name{hint}")
        return
    try:
        socket.getaddrinfo(host, None)
    except (OSError, UnicodeError):
        problems.append(f"{key}: {text!r}: host {host!r} does not resolve")


def _serial_problem(key: str, text: str, path: str, problems: list[str]) -> None:
    """A serial device: a typo'd baud or a path that can never be a serial device."""
    p = Path(path)
    typo = _BAUD_TYPO.match(path)
    if typo and not p.exists() and not typo[2].isdigit():
        problems.append(f"{key}: {text!r}: baud {typo[2]!r} is not a number")
        return
    try:
        mode = p.stat().st_mode
    except OSError:
        return  # absent now: a warning (config_warnings), it may be plugged in later
    if not stat.S_ISCHR(mode):
        kind = "a folder" if stat.S_ISDIR(mode) else "a regular file" if stat.S_ISREG(
            mode) else "not a character device"
        problems.append(f"{key}: {text!r}: {path!r} is {kind}, not a serial device")


def _check_device_url(key: str, url: str, problems: list[str]) -> None:
    """A device URL that parsed: its host or its serial device path."""
    from drivers.transport import parse_url

    ep = parse_url(url)
    if ep.scheme == "serial":
        _serial_problem(key, url, ep.path, problems)
    elif ep.scheme in ("tcp", "udpout", "tcpin", "udpin"):
        _check_host(key, url, ep.host, problems)


def _check_endpoint(text: str, problems: list[str]) -> None:
    """A ground-station endpoint that parsed: its host or its serial device path."""
    from autopilot.gcs.transport import LinkEndpoint

    ep = LinkEndpoint.parse(text)
    if ep.kind == "serial":
        _serial_problem("gcs.endpoints", text, ep.device, problems)
    else:
        _check_host("gcs.endpoints", text, ep.host, problems)


def _listeners(cfg: Config) -> list[tuple[str, str, str, str, int]]:
    """(key, text, protocol, host, port) of every socket the daemon binds, and every device."""
    from autopilot.gcs.transport import LinkEndpoint
    from drivers.transport import parse_url

    out: list[tuple[str, str, str, str, int]] = []
    for key, url in (("gnss.bow.url", cfg.gnss.bow.url), ("gnss.stern.url", cfg.gnss.stern.url),
                     ("actuators.url", cfg.actuators.url), ("target.url", cfg.target.url)):
        if not url:
            continue
        ep = parse_url(url)
        if ep.scheme == "serial":
            out.append((key, url, "serial", os.path.realpath(ep.path), 0))
        elif ep.scheme in ("udpin", "tcpin"):
            out.append((key, url, ep.scheme[:3], ep.host, ep.port))
    for text in cfg.gcs.endpoints:
        le = LinkEndpoint.parse(text)
        if le.kind == "serial":
            out.append(("gcs.endpoints", text, "serial", os.path.realpath(le.device), 0))
        elif le.kind in ("udpin", "tcpin"):
            out.append(("gcs.endpoints", text, le.kind[:3], le.host, le.port))
    return out


def _check_unique_links(cfg: Config, problems: list[str]) -> None:
    """No two links bind the same port (a wildcard host overlaps every host) or open one device."""
    seen: list[tuple[str, str, str, str, int]] = []
    for item in _listeners(cfg):
        key, text, proto, host, port = item
        for other in seen:
            if proto != other[2]:
                continue
            if proto == "serial":
                clash = host == other[3]
            else:
                wild = {"0.0.0.0", "::", ""}
                clash = port != 0 and port == other[4] and (
                    host == other[3] or host in wild or other[3] in wild)
            if clash:
                what = "device" if proto == "serial" else f"{proto.upper()} port {port}"
                problems.append(f"{key}: {text!r} uses the same {what} as {other[0]} "
                                f"{other[1]!r} (duplicated endpoint)")
                break
        else:
            seen.append(item)


def config_warnings(cfg: Config) -> list[str]:
    """Lines about a usable config that the operator should know: devices absent right now."""
    from autopilot.gcs.transport import LinkEndpoint
    from drivers.transport import parse_url

    out: list[str] = []
    devices = [(k, u, parse_url(u).path) for k, u in (
        ("gnss.bow.url", cfg.gnss.bow.url), ("gnss.stern.url", cfg.gnss.stern.url),
        ("actuators.url", cfg.actuators.url), ("target.url", cfg.target.url))
        if u and parse_url(u).scheme == "serial"]
    devices += [("gcs.endpoints", t, LinkEndpoint.parse(t).device) for t in cfg.gcs.endpoints
                if LinkEndpoint.parse(t).kind == "serial"]
    for key, text, path in devices:
        if not os.path.exists(path):
            out.append(f"{key}: {text!r}: device {path!r} is absent now (the link retries "
                       "until it is plugged in)")
    return out


def _one_line(exc: ValueError, text: str) -> str:
    """A parser's error as one line that quotes the text it refused."""
    message = repr(str(exc)) if _breaks_lines(str(exc)) else str(exc)
    return message if repr(text) in message else f"{text!r}: {message}"


def parse_config(text: str, source: Path | None = None) -> Config:
    """Parse TOML text into a Config, or raise ConfigError listing every problem."""
    name = str(source) if source else "config"
    try:
        table = tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, or an integer of over 4300 digits
        raise ConfigError([f"{name}: not valid TOML ({exc})"]) from None
    problems: list[str] = []
    cfg = build_section(Config, table, "", problems, name)
    cfg = Config(**{f.name: getattr(cfg, f.name) for f in fields(Config) if f.name != "source"},
                 source=source)
    if not problems:
        _cross_checks(cfg, problems)
    if problems:
        raise ConfigError(problems)
    return cfg


def load_config(path: str | Path) -> Config:
    """Load and validate a config file; a missing file is a ConfigError too."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError([f"{p}: config file not found"]) from None
    except UnicodeDecodeError as exc:
        raise ConfigError([f"{p}: not UTF-8 text (byte {exc.start}: {exc.reason})"]) from None
    except OSError as exc:
        raise ConfigError([f"{p}: cannot read ({exc.strerror})"]) from None
    if not re.sub(r"#[^\n]*", "", text).strip():
        raise ConfigError([f"{p}: no settings (an empty file configures no device)"])
    return parse_config(text, p.resolve())
