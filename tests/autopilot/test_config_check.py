"""`autopilot config check` is as strict as `autopilot run`: 36 broken configs, kind by kind.

Each config is broken in one way only; `config check` must print exactly one line naming the
key and exit 2. Devices absent now are a warning line and pass (they may be plugged in later).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from autopilot import cli

BIN = Path(sys.executable).parent
KEY_HEX = "00112233445566778899aabbccddeeff" * 2


def _base(tmp: Path) -> dict[str, str]:
    return {"gcs": 'endpoints = ["udpin:127.0.0.1:14555"]', "logging": f'dir = "{tmp}/logs"'}


def _merge(base: dict[str, str], extra: dict[str, str]) -> dict[str, str]:
    """The base tables with the case's lines added; a line for a key the base sets replaces it."""
    out = {name: {line.split("=")[0].strip(): line for line in body.splitlines()}
           for name, body in base.items()}
    for name, body in extra.items():
        for line in body.splitlines():
            out.setdefault(name, {})[line.split("=")[0].strip()] = line
    return {name: "\n".join(lines.values()) for name, lines in out.items()}


def _write(tmp: Path, tables: dict[str, str]) -> Path:
    path = tmp / "config.toml"
    path.write_text("".join(f"[{name}]\n{body}\n" for name, body in tables.items()))
    return path


def _regular_file(tmp: Path) -> Path:
    f = tmp / "plain.txt"
    f.write_text("not a device\n")
    return f


def _key(tmp: Path, data: bytes) -> str:
    f = tmp / "signing.key"
    f.write_bytes(data)
    return f'signing_key_file = "{f}"'


# (id, the key the one line must name, a function of tmp giving {table: extra lines})
CASES = [
    # ground-station endpoints: URLs parsed whole
    ("gcs_udp_no_port", "gcs.endpoints",
     lambda t: {"gcs": 'endpoints = ["udp://0.0.0.0"]'}),
    ("gcs_host_300", "gcs.endpoints", lambda t: {"gcs": 'endpoints = ["udpout:300.1.1.1:14550"]'}),
    ("gcs_host_unresolvable", "gcs.endpoints",
     lambda t: {"gcs": 'endpoints = ["udpout:no-such-host.invalid:14550"]'}),
    ("gcs_endpoint_duplicated", "gcs.endpoints",
     lambda t: {"gcs": 'endpoints = ["udpin:127.0.0.1:14555", "udpin:127.0.0.1:14555"]'}),
    ("gcs_port_bound_twice", "gcs.endpoints",
     lambda t: {"gcs": 'endpoints = ["udpin:0.0.0.0:14555", "udp:127.0.0.1:14555"]'}),
    ("gcs_tcp_port_bound_twice", "gcs.endpoints",
     lambda t: {"gcs": 'endpoints = ["tcpin:0.0.0.0:5760", "tcpin:127.0.0.1:5760"]'}),
    ("gcs_serial_baud_typo", "gcs.endpoints",
     lambda t: {"gcs": 'endpoints = ["serial:/dev/ttyUSB0:fast"]'}),
    ("gcs_port_out_of_range", "gcs.endpoints",
     lambda t: {"gcs": 'endpoints = ["udpin:0.0.0.0:70000"]'}),
    ("gcs_no_endpoint", "gcs.endpoints", lambda t: {"gcs": "endpoints = []"}),
    ("gcs_serial_regular_file", "gcs.endpoints",
     lambda t: {"gcs": f'endpoints = ["serial:{_regular_file(t)}:57600"]'}),
    # device URLs
    ("device_baud_typo", "gnss.bow.url", lambda t: {"gnss.bow": 'url = "serial:/dev/ttyX:fast"'}),
    ("device_baud_out_of_range", "gnss.bow.url",
     lambda t: {"gnss.bow": 'url = "serial:/dev/ttyX?baud=12"'}),
    ("device_regular_file", "actuators.url",
     lambda t: {"actuators": f'url = "serial:{_regular_file(t)}:115200"'}),
    ("device_folder", "actuators.url", lambda t: {"actuators": f'url = "serial:{t}:115200"'}),
    ("device_host_300", "actuators.url", lambda t: {"actuators": 'url = "tcp:300.1.1.1:5000"'}),
    ("device_host_unresolvable", "target.url",
     lambda t: {"target": 'url = "tcp:no-such-host.invalid:10110"'}),
    ("device_shared_by_two_links", "gnss.stern.url",
     lambda t: {"gnss.bow": 'url = "serial:/dev/null:115200"',
                "gnss.stern": 'url = "serial:/dev/null:115200"'}),
    ("target_port_is_the_gcs_port", "gcs.endpoints",
     lambda t: {"target": 'url = "udpin:0.0.0.0:14555"'}),
    ("device_unknown_scheme", "target.url", lambda t: {"target": 'url = "http://x:1"'}),
    # signing key files: length and format
    ("key_16_bytes", "gcs.signing_key_file", lambda t: {"gcs": _key(t, b"k" * 16)}),
    ("key_bad_hex", "gcs.signing_key_file", lambda t: {"gcs": _key(t, b"zz" * 32 + b"\n")}),
    ("key_empty", "gcs.signing_key_file", lambda t: {"gcs": _key(t, b"")}),
    ("key_missing", "gcs.signing_key_file",
     lambda t: {"gcs": f'signing_key_file = "{t}/no-such.key"'}),
    ("key_is_a_folder", "gcs.signing_key_file", lambda t: {"gcs": f'signing_key_file = "{t}"'}),
    # the log folder's type
    ("log_dir_regular_file", "logging.dir", lambda t: {"logging": f'dir = "{_regular_file(t)}"'}),
    ("log_dir_inside_a_file", "logging.dir",
     lambda t: {"logging": f'dir = "{_regular_file(t)}/logs"'}),
    # period bounds
    ("period_1us", "control.period_s", lambda t: {"control": "period_s = 1e-6"}),
    ("period_zero", "control.period_s", lambda t: {"control": "period_s = 0.0"}),
    ("period_too_long", "control.period_s", lambda t: {"control": "period_s = 100.0"}),
    ("setpoint_rate_too_high", "actuators.setpoint_rate_hz",
     lambda t: {"actuators": "setpoint_rate_hz = 1000.0"}),
    # rotation bounds
    ("rotate_1e-9_mb", "logging.rotate_mb", lambda t: {"logging": "rotate_mb = 1e-9"}),
    ("rotate_inf", "logging.rotate_mb", lambda t: {"logging": "rotate_mb = inf"}),
    ("keep_zero", "logging.keep", lambda t: {"logging": "keep = 0"}),
    ("gcs_host_bad_ipv6", "gcs.endpoints",
     lambda t: {"gcs": 'endpoints = ["udpout:[zz::1]:14550"]'}),
]
EMPTY_CASES = [("empty_file", ""), ("comments_only", "# nothing here\n\n# at all\n")]


def _check(path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str], str]:
    rc = cli.main(["config", "check", str(path)])
    out = capsys.readouterr()
    return rc, [line for line in out.err.splitlines() if line], out.out


def test_36_broken_configs_are_counted() -> None:
    """The list holds 36 kinds (34 one-key configs and 2 empty files)."""
    assert len(CASES) + len(EMPTY_CASES) == 36
    assert len({c[0] for c in CASES}) == len(CASES)


@pytest.mark.parametrize(("case", "key", "make"), CASES, ids=[c[0] for c in CASES])
def test_broken_config_fails_check_with_one_line_naming_the_key(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str, key: str, make) -> None:
    """One fault: exit 2 and one line `<file>: <key>: ...`."""
    path = _write(tmp_path, _merge(_base(tmp_path), make(tmp_path)))
    rc, lines, out = _check(path, capsys)
    assert rc == 2 and out == "", (case, lines)
    assert len(lines) == 1, (case, lines)
    assert lines[0].startswith(f"{path}: {key}: "), (case, lines)


@pytest.mark.parametrize(("case", "text"), EMPTY_CASES, ids=[c[0] for c in EMPTY_CASES])
def test_empty_config_fails_check(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                  case: str, text: str) -> None:
    """A file with no settings configures no device: exit 2, one line naming the file."""
    path = tmp_path / "config.toml"
    path.write_text(text)
    rc, lines, _ = _check(path, capsys)
    assert rc == 2 and len(lines) == 1 and lines[0].startswith(f"{path}: no settings")


def test_base_config_passes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The base every broken case starts from is itself valid and quiet."""
    rc, lines, out = _check(_write(tmp_path, _base(tmp_path)), capsys)
    assert rc == 0 and lines == [] and out.strip() == "config OK"


def test_udp_url_with_slashes_is_the_listening_endpoint(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`udp://0.0.0.0:14550` is read in the devices' one URL grammar: udpin on that port."""
    from drivers.transport import parse_url

    base = _base(tmp_path)
    doc = _write(tmp_path, _merge(base, {"gcs": 'endpoints = ["udp://0.0.0.0:14550"]'}))
    rc, lines, out = _check(doc, capsys)
    assert rc == 0 and lines == [], out
    ep = parse_url("udp://0.0.0.0:14550")
    assert (ep.scheme, ep.host, ep.port) == ("udpin", "0.0.0.0", 14550)


def test_absent_device_is_a_warning_line_not_an_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A serial device missing now may be plugged in later: `config OK` and one warning."""
    tables = _merge(_base(tmp_path), {"gnss.bow": f'url = "serial:{tmp_path}/ttyGNSSbow:115200"'})
    rc, lines, out = _check(_write(tmp_path, tables), capsys)
    assert rc == 0 and out.strip() == "config OK"
    assert len(lines) == 1 and "warning: gnss.bow.url:" in lines[0] and "absent now" in lines[0]


def test_good_hex_key_and_by_path_device_names_pass(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A 64-hex-digit key passes; a by-path device name with colons is not a baud typo."""
    tables = _merge(_base(tmp_path), {
        "gcs": _key(tmp_path, KEY_HEX.encode() + b"\n"),
        "gnss.bow": 'url = "serial:/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0-port0"'})
    rc, lines, _ = _check(_write(tmp_path, tables), capsys)
    assert rc == 0 and len(lines) == 1 and "absent now" in lines[0]


@pytest.mark.parametrize("case", ["key_16_bytes", "log_dir_regular_file"])
def test_run_refuses_what_check_refuses_with_the_same_line(tmp_path: Path, case: str) -> None:
    """`autopilot run` exits 2 with the line `config check` prints (no traceback)."""
    key, make = next((k, m) for c, k, m in CASES if c == case)
    path = _write(tmp_path, _merge(_base(tmp_path), make(tmp_path)))
    run = subprocess.run([str(BIN / "autopilot"), "run", "--config", str(path)],
                         capture_output=True, text=True, timeout=60)
    check = subprocess.run([str(BIN / "autopilot"), "config", "check", str(path)],
                           capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and check.returncode == 2
    assert run.stderr == check.stderr and run.stderr.startswith(f"{path}: {key}: ")
    assert "Traceback" not in run.stderr
