"""`autopilot devices` on real ptys behind symlinks, as udev's names would be.

The USB ids of a port come from sysfs, which a pty does not have; where a test needs them,
a `Port` carrying the ids a u-blox receiver or an STM32 reports stands in for that listing,
at the pty's real device node, so the matching through the symlinks is the real one.
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from autopilot.cli import main as cli_main
from autopilot.config import load_config
from autopilot.devices import Port, UdevError, configured_devices, main, report, udev_rules


@pytest.fixture
def ptys() -> Iterator[list[str]]:
    """Three pty slaves (their /dev/pts paths), open on the master side for the test."""
    fds, paths = [], []
    for _ in range(3):
        master, slave = os.openpty()
        paths.append(os.ttyname(slave))
        fds += [master, slave]
    yield paths
    for fd in fds:
        os.close(fd)


def _config(tmp: Path, bow: str, stern: str, stm32: str, radio: bool = True) -> Path:
    """A config with the three serial devices and (radio) a telemetry radio as a GCS link."""
    endpoints = '"udpin:127.0.0.1:14550"' + (', "serial:/dev/ttyRadio:57600"' if radio else "")
    path = tmp / "config.toml"
    path.write_text(f"""
[gnss.bow]
url = "serial:{bow}:115200"
[gnss.stern]
url = "serial:{stern}:115200"
[actuators]
url = "serial:{stm32}:115200"
[target]
source = "ais"
url = "udpin:127.0.0.1:10110"
[gcs]
endpoints = [{endpoints}]
[control]
d1_m = 7.0
d2_m = 3.0
""")
    return path


def _ublox(device: str, serial: str | None, location: str = "1-1.2:1.0") -> Port:
    return Port(device, 0x1546, 0x01A9, serial, "u-blox AG", "u-blox GNSS receiver", location)


def _args(config: Path, *extra: str) -> argparse.Namespace:
    ns = argparse.Namespace(config=str(config), udev=False, assign=[], json=False)
    for item in extra:
        if item == "--udev":
            ns.udev = True
        elif item == "--json":
            ns.json = True
        else:
            ns.assign.append(item)
    return ns


def test_symlinked_ptys_are_found_and_missing_devices_named(
        tmp_path: Path, ptys: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    """With the system's own port listing: present through their links, or missing."""
    dev = tmp_path / "dev"
    dev.mkdir()
    (dev / "ttyGNSSbow").symlink_to(ptys[0])
    (dev / "by-id-stern").symlink_to(ptys[1])
    (dev / "ttyGNSSstern").symlink_to(dev / "by-id-stern")  # a link to a link
    cfg = _config(tmp_path, f"{dev}/ttyGNSSbow", f"{dev}/ttyGNSSstern", f"{dev}/ttySTM32")
    assert cli_main(["devices", "--config", str(cfg)]) == 0
    lines = capsys.readouterr().out.splitlines()
    mine = {line.split(" ")[0]: line for line in lines if not line.startswith("/")}
    assert mine["gnss_bow"] == (f"gnss_bow (gnss.bow.url) {dev}/ttyGNSSbow -> {ptys[0]}: "
                                f"{ptys[0]}, present, not a listed serial port (no USB ids)")
    assert f"-> {ptys[1]}:" in mine["gnss_stern"]
    assert mine["stm32"] == f"stm32 (actuators.url) {dev}/ttySTM32: missing"
    assert mine["gcs_1"] == "gcs_1 (gcs.endpoints[1]) /dev/ttyRadio: missing"
    assert "target" not in mine  # a network link, not a serial device


def test_usb_ids_and_which_configured_device_each_port_is(tmp_path: Path,
                                                          ptys: list[str]) -> None:
    dev = tmp_path / "dev"
    dev.mkdir()
    (dev / "ttyGNSSbow").symlink_to(ptys[0])
    (dev / "ttyGNSSstern").symlink_to(ptys[1])
    cfg = load_config(_config(tmp_path, f"{dev}/ttyGNSSbow", f"{dev}/ttyGNSSstern",
                              f"{dev}/ttySTM32"))
    ports = [_ublox(ptys[0], "BOW123"), _ublox(ptys[1], "STERN456", "1-1.3:1.0"),
             Port(ptys[2], 0x0483, 0x5740, "3473355A3037", "STMicroelectronics",
                  "STM32 Virtual ComPort", "1-1.4:1.0"),
             Port(str(dev / "ttyGNSSbow"), 0x1546, 0x01A9, "BOW123")]  # the link, listed too
    lines = report(ports, configured_devices(cfg))
    assert f"{ptys[0]}: 1546:01a9 serial BOW123 at usb 1-1.2:1.0 (u-blox AG / u-blox GNSS " \
           "receiver): gnss_bow" in lines
    assert any(line.startswith(f"{ptys[1]}: 1546:01a9 serial STERN456") and
               line.endswith(": gnss_stern") for line in lines)
    assert any(line.startswith(f"{ptys[2]}: 0483:5740 serial 3473355A3037")
               and line.endswith(": not configured") for line in lines)
    assert sum(line.startswith(str(dev)) for line in lines) == 0  # the link shown once, as its node
    assert f"gnss_bow (gnss.bow.url) {dev}/ttyGNSSbow -> {ptys[0]}: {ptys[0]}, 1546:01a9 " \
           "serial BOW123" in lines


def test_udev_rules_name_each_device_by_serial_number(
        tmp_path: Path, ptys: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    """First install: the /dev names do not exist yet; --assign says which port is which."""
    cfg = _config(tmp_path, "/dev/ttyGNSSbow", "/dev/ttyGNSSstern", "/dev/ttySTM32",
                  radio=False)
    (tmp_path / "board").symlink_to(ptys[2])
    ports = [_ublox(ptys[0], "BOW123"), _ublox(ptys[1], "STERN456", "1-1.3:1.0"),
             Port(ptys[2], 0x0483, 0x5740, "3473355A3037", "STMicroelectronics",
                  "STM32 Virtual ComPort", "1-1.4:1.0")]
    args = _args(cfg, "--udev", f"gnss_bow={ptys[0]}", "gnss_stern=STERN456",
                 f"stm32={tmp_path / 'board'}")  # by path, serial number, or a link
    assert main(args, ports) == 0
    rules = [line for line in capsys.readouterr().out.splitlines() if not line.startswith("#")]
    assert rules == [
        'SUBSYSTEM=="tty", ATTRS{idVendor}=="1546", ATTRS{idProduct}=="01a9", '
        'ATTRS{serial}=="BOW123", SYMLINK+="ttyGNSSbow", GROUP="dialout", MODE="0660"',
        'SUBSYSTEM=="tty", ATTRS{idVendor}=="1546", ATTRS{idProduct}=="01a9", '
        'ATTRS{serial}=="STERN456", SYMLINK+="ttyGNSSstern", GROUP="dialout", MODE="0660"',
        'SUBSYSTEM=="tty", ATTRS{idVendor}=="0483", ATTRS{idProduct}=="5740", '
        'ATTRS{serial}=="3473355A3037", SYMLINK+="ttySTM32", GROUP="dialout", MODE="0660"',
    ]


def test_udev_rule_without_serial_number_uses_the_usb_socket(tmp_path: Path,
                                                             ptys: list[str]) -> None:
    cfg = load_config(_config(tmp_path, "/dev/ttyGNSSbow", "/dev/ttyGNSSstern",
                              "/dev/ttySTM32"))
    devices = [d for d in configured_devices(cfg) if d.name == "gnss_bow"]
    text = udev_rules([_ublox(ptys[0], None, "1-1.2:1.0")], devices, {"gnss_bow": ptys[0]})
    assert 'KERNELS=="1-1.2:1.0", SYMLINK+="ttyGNSSbow"' in text
    assert "keep it in that socket" in text


def test_udev_errors_name_the_device(tmp_path: Path, ptys: list[str],
                                     capsys: pytest.CaptureFixture[str]) -> None:
    cfg = load_config(_config(tmp_path, "/dev/ttyGNSSbow", "/dev/ttyGNSSstern",
                              "/dev/ttySTM32"))
    devices = configured_devices(cfg)
    ports = [_ublox(ptys[0], "BOW123")]
    with pytest.raises(UdevError, match="gnss_bow: /dev/ttyGNSSbow is not a listed serial port"):
        udev_rules(ports, devices)
    with pytest.raises(UdevError, match="--assign rudder: no such configured serial device"):
        udev_rules(ports, devices, {"rudder": ptys[0]})
    with pytest.raises(UdevError, match="no listed serial port with that path or serial"):
        udev_rules(ports, devices, {"gnss_bow": "NOPE"})
    with pytest.raises(UdevError, match="is not a USB port"):
        udev_rules([Port(ptys[0])], devices[:1], {"gnss_bow": ptys[0]})
    with pytest.raises(UdevError, match="cannot be matched"):
        udev_rules([_ublox(ptys[0], 'evil"serial')], devices[:1], {"gnss_bow": ptys[0]})
    # through the command: one line on stderr, exit 1
    assert main(_args(_config(tmp_path, "/dev/ttyGNSSbow", "/dev/ttyGNSSstern", "/dev/ttySTM32"),
                      "--udev"), ports) == 1
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("autopilot devices --udev: gnss_bow:")


def test_json_listing(tmp_path: Path, ptys: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "bow").symlink_to(ptys[0])
    cfg = _config(tmp_path, str(tmp_path / "bow"), "/dev/ttyGNSSstern", "/dev/ttySTM32")
    assert main(_args(cfg, "--json"), [_ublox(ptys[0], "BOW123")]) == 0
    out = json.loads(capsys.readouterr().out)
    bow = next(d for d in out["configured"] if d["name"] == "gnss_bow")
    assert bow["real"] == ptys[0] and bow["port"] == ptys[0] and bow["present"]
    assert out["ports"][0]["serial_number"] == "BOW123"
