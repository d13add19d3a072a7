"""`autopilot devices`: which serial port is which device, and udev rules that fix the names.

The ports and their USB ids (vendor, product, serial number, port location) come from
pyserial's `serial.tools.list_ports` (sysfs on Linux). A configured device matches a port
when its path, symlinks resolved, is that port's device node: /dev/ttyGNSSbow made by a udev
rule and /dev/serial/by-id/usb-u-blox_... both resolve to /dev/ttyACM0.

`--udev` prints rules that give each configured device its configured name from the USB
serial number of the port it is on now (or of the port named with --assign), so the names
survive re-plugging and reboots whatever order the kernel enumerates the ports in.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass

from autopilot.config import Config, ConfigError, load_config


@dataclass(frozen=True)
class Port:
    """One serial port as the system lists it."""

    device: str
    vid: int | None = None
    pid: int | None = None
    serial_number: str | None = None
    manufacturer: str | None = None
    product: str | None = None
    location: str | None = None
    description: str | None = None

    @property
    def usb(self) -> bool:
        """True if the port is a USB device (it has vendor and product ids)."""
        return self.vid is not None and self.pid is not None

    def ids(self) -> str:
        """`vvvv:pppp serial S` or `not USB`."""
        if not self.usb:
            return "not USB"
        serial = f"serial {self.serial_number}" if self.serial_number else "no serial number"
        return f"{self.vid:04x}:{self.pid:04x} {serial}"


@dataclass(frozen=True)
class Configured:
    """A serial device the config names: its role, its configured path, what that resolves to."""

    name: str
    key: str
    path: str

    @property
    def real(self) -> str:
        """The path with every symlink resolved (the device node, if present)."""
        return os.path.realpath(self.path)

    @property
    def present(self) -> bool:
        """True if the path (after symlinks) exists."""
        return os.path.exists(self.path)


def system_ports() -> list[Port]:
    """Every serial port pyserial's list_ports finds (links in /dev included)."""
    from serial.tools import list_ports

    return [Port(p.device, p.vid, p.pid, p.serial_number, p.manufacturer, p.product,
                 p.location, p.description)
            for p in list_ports.comports(include_links=True)]


def configured_devices(cfg: Config) -> list[Configured]:
    """The serial devices of the config, by role (gnss_bow, gnss_stern, stm32, target, gcs_N)."""
    from drivers.transport import parse_url

    urls = [("gnss_bow", "gnss.bow.url", cfg.gnss.bow.url),
            ("gnss_stern", "gnss.stern.url", cfg.gnss.stern.url),
            ("stm32", "actuators.url", cfg.actuators.url),
            ("target", "target.url", cfg.target.url)]
    urls += [(f"gcs_{i}", f"gcs.endpoints[{i}]", url)
             for i, url in enumerate(cfg.gcs.endpoints) if url.startswith("serial:")]
    out: list[Configured] = []
    for name, key, url in urls:
        if not url:
            continue
        endpoint = parse_url(url)
        if endpoint.scheme == "serial" and endpoint.path:
            out.append(Configured(name, key, endpoint.path))
    return out


def match(ports: Sequence[Port], devices: Sequence[Configured]) -> dict[str, Port | None]:
    """Configured device name → the port its path resolves to (None if no listed port)."""
    by_real: dict[str, Port] = {}
    for p in ports:  # a real node before a link to it, so a match shows the node
        real = os.path.realpath(p.device)
        if real not in by_real or os.path.islink(by_real[real].device):
            by_real[real] = p
    return {d.name: by_real.get(d.real) for d in devices}


def report(ports: Sequence[Port], devices: Sequence[Configured]) -> list[str]:
    """The lines `autopilot devices` prints: each port, then each configured device."""
    lines: list[str] = []
    matched = match(ports, devices)
    real_names: dict[str, list[str]] = {}
    for d in devices:
        real_names.setdefault(d.real, []).append(d.name)
    shown: set[str] = set()
    for p in sorted(ports, key=lambda p: (os.path.islink(p.device), p.device)):
        real = os.path.realpath(p.device)
        if real in shown:
            continue
        shown.add(real)
        who = ", ".join(real_names.get(real, [])) or "not configured"
        maker = " / ".join(x for x in (p.manufacturer, p.product) if x) or p.description or ""
        maker = "" if maker == "n/a" else maker
        loc = f" at usb {p.location}" if p.location else ""
        lines.append(f"{p.device}: {p.ids()}{loc}{f' ({maker})' if maker else ''}: {who}")
    for d in devices:
        port = matched[d.name]
        if port is not None:
            where = f"{port.device}, {port.ids()}"
        elif d.present:
            where = f"{d.real}, present, not a listed serial port (no USB ids)"
        else:
            where = "missing"
        arrow = f" -> {d.real}" if d.real != d.path and d.present else ""
        lines.append(f"{d.name} ({d.key}) {d.path}{arrow}: {where}")
    return lines


class UdevError(ValueError):
    """A rule that cannot be written; the message is one line naming the device."""


def _quoted(value: str, what: str) -> str:
    if not value or any(c in value for c in '"\\\n') or not value.isprintable():
        raise UdevError(f"{what}: {value!r} cannot be matched in a udev rule")
    return value


def udev_rules(ports: Sequence[Port], devices: Sequence[Configured],
               assign: dict[str, str] | None = None) -> str:
    """udev rules naming each configured device's port by its USB serial number.

    `assign` maps a device name to a port (its path, or its serial number) for a device whose
    configured name does not exist yet; otherwise the port its path resolves to is used.
    """
    assign = dict(assign or {})
    names = {d.name for d in devices}
    unknown = sorted(set(assign) - names)
    if unknown:
        raise UdevError(f"--assign {unknown[0]}: no such configured serial device "
                        f"(configured: {', '.join(sorted(names)) or 'none'})")
    matched = match(ports, devices)
    lines = ["# Stable names for the autopilot's serial devices (autopilot devices --udev).",
             "# Install: this file as /etc/udev/rules.d/70-autopilot.rules, then",
             "#   udevadm control --reload && udevadm trigger --subsystem-match=tty"]
    for d in devices:
        port = matched[d.name]
        if d.name in assign:
            wanted = assign[d.name]
            real = os.path.realpath(wanted)
            port = next((p for p in ports if os.path.realpath(p.device) == real
                         or (p.serial_number and p.serial_number == wanted)), None)
            if port is None:
                raise UdevError(f"--assign {d.name}={wanted}: no listed serial port with that "
                                "path or serial number")
        if port is None:
            raise UdevError(f"{d.name}: {d.path} is not a listed serial port now; plug it in "
                            f"and give it with --assign {d.name}=/dev/ttyACMn")
        if not port.usb:
            raise UdevError(f"{d.name}: {port.device} is not a USB port (no ids to match)")
        if not d.path.startswith("/dev/") or d.path.startswith(("/dev/serial/", "/dev/pts/")):
            raise UdevError(f"{d.name}: {d.path} must be a name under /dev/ for udev to make "
                            "(e.g. /dev/ttyGNSSbow)")
        link = _quoted(d.path.removeprefix("/dev/"), d.name)
        match_ids = [f'ATTRS{{idVendor}}=="{port.vid:04x}"',
                     f'ATTRS{{idProduct}}=="{port.pid:04x}"']
        if port.serial_number:
            match_ids.append(f'ATTRS{{serial}}=="{_quoted(port.serial_number, d.name)}"')
            how = f"serial number {port.serial_number}"
        elif port.location:
            match_ids.append(f'KERNELS=="{_quoted(port.location, d.name)}"')
            how = f"USB socket {port.location} (no serial number: keep it in that socket)"
        else:
            raise UdevError(f"{d.name}: {port.device} has neither a serial number nor a location")
        maker = " / ".join(x for x in (port.manufacturer, port.product) if x)
        lines.append(f"# {d.name} ({d.key}): {maker or port.device}, by {how}")
        lines.append(", ".join(['SUBSYSTEM=="tty"', *match_ids, f'SYMLINK+="{link}"',
                                'GROUP="dialout"', 'MODE="0660"']))
    return "\n".join(lines) + "\n"


# ---- the `autopilot devices` command --------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `autopilot devices`."""
    parser.add_argument("--config", default=None,
                        help="config file (./config.toml, else /etc/autopilot/config.toml)")
    parser.add_argument("--udev", action="store_true",
                        help="print udev rules naming the configured devices by serial number")
    parser.add_argument("--assign", action="append", default=[], metavar="NAME=PORT",
                        help="with --udev: device NAME is on PORT (path or serial number)")
    parser.add_argument("--json", action="store_true", help="ports and matches as JSON")


def main(args: argparse.Namespace, ports: Iterable[Port] | None = None) -> int:
    """`autopilot devices [--udev]`."""
    from autopilot.service import default_config

    args.config = args.config or default_config()
    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        for line in exc.problems:
            print(line, file=sys.stderr)
        return 2
    listed = list(system_ports() if ports is None else ports)
    devices = configured_devices(cfg)
    if args.udev:
        assign: dict[str, str] = {}
        for item in args.assign:
            name, sep, port = item.partition("=")
            if not sep or not name or not port:
                print(f"--assign {item!r}: expected NAME=PORT", file=sys.stderr)
                return 2
            assign[name] = port
        try:
            sys.stdout.write(udev_rules(listed, devices, assign))
        except UdevError as exc:
            print(f"autopilot devices --udev: {exc}", file=sys.stderr)
            return 1
        return 0
    if args.json:
        ports_of = {n: p.device if p else None for n, p in match(listed, devices).items()}
        print(json.dumps({
            "ports": [asdict(p) for p in listed],
            "configured": [{**asdict(d), "real": d.real, "present": d.present,
                            "port": ports_of[d.name]} for d in devices]}, indent=1))
        return 0
    for line in report(listed, devices):
        print(line)
    return 0

