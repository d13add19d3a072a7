"""``sitl serve``: devices on ptys for a daemon, the shipped sim configs, and a clean stop."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
import serial

from autopilot.config import load_config
from sitl.serve import DEFAULT_LINK_DIR, default_config_path, open_pty, options_from_config
from tests.helpers.paths import REPO

CONFIGS = sorted((REPO / "sitl" / "configs").glob("*.toml"))
START_TIMEOUT_S = 30.0


def _nmea_ok(line: bytes) -> bool:
    """A complete ``$...*hh`` sentence whose XOR checksum matches."""
    text = line.strip().decode("ascii")
    if not text.startswith("$") or "*" not in text:
        return False
    body, _, given = text[1:].partition("*")
    crc = 0
    for ch in body.encode("ascii"):
        crc ^= ch
    return f"{crc:02X}" == given.upper()


def test_serve_exposes_ptys_with_nmea_and_stops_cleanly_on_sigterm(tmp_path: Path) -> None:
    """The printed gnss_bow pty carries checksummed NMEA to pyserial; SIGTERM exits 0."""
    links = tmp_path / "links"
    ptys_file = tmp_path / "ptys.toml"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl.cli", "serve", "--scenario", "paper-sine",
         "--speed", "4", "--link-dir", str(links), "--ptys-file", str(ptys_file)],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        printed: dict[str, str] = {}
        deadline = time.monotonic() + START_TIMEOUT_S
        while len(printed) < 4 and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            name, _, path = line.strip().partition("=")
            printed[name] = path
        assert set(printed) == {"gnss_bow", "gnss_stern", "stm32", "target"}, printed
        assert all(p.startswith("/dev/pts/") for p in printed.values())
        written = tomllib.loads(ptys_file.read_text())
        assert {k: written[k] for k in printed} == printed
        assert os.readlink(links / "gnss_bow") == printed["gnss_bow"]

        port = serial.Serial(str(links / "gnss_bow"), 115200, timeout=0.2)
        try:
            got = b""
            deadline = time.monotonic() + 10.0
            while got.count(b"\r\n") < 6 and time.monotonic() < deadline:
                got += port.read(4096)
        finally:
            port.close()
        lines = got.split(b"\r\n")[1:-1]  # the first may be cut
        assert len(lines) >= 4
        assert all(_nmea_ok(line) for line in lines), lines
        assert any(line.startswith(b"$GNGGA") for line in lines)
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert "stopped" in err
    assert not (links / "gnss_bow").exists()  # its links are removed


def test_pty_drops_bytes_until_someone_opens_it(tmp_path: Path) -> None:
    """Nothing written before the slave is opened is delivered: no stale data on connect."""
    import asyncio

    async def main() -> bytes:
        pty = open_pty("dev", tmp_path)
        await pty.write(b"stale\r\n")
        port = serial.Serial(str(tmp_path / "dev"), 115200, timeout=0.3)
        try:
            reader = asyncio.ensure_future(pty.read())  # notices the reader on the slave
            await asyncio.sleep(0.2)
            await pty.write(b"fresh\r\n")
            data = await asyncio.to_thread(port.read, 100)
            port.write(b"up")
            assert await asyncio.wait_for(reader, 2.0) == b"up"
            return data
        finally:
            port.close()
            await pty.aclose()

    assert asyncio.run(main()) == b"fresh\r\n"
    assert not (tmp_path / "dev").exists()


@pytest.mark.parametrize("path", CONFIGS, ids=[p.stem for p in CONFIGS])
def test_shipped_sim_configs_validate_and_name_the_serve_links(path: Path) -> None:
    """Each sitl/configs file is a valid daemon config whose devices are the serve links."""
    cfg = load_config(path)
    urls = [cfg.gnss.bow.url, cfg.gnss.stern.url, cfg.actuators.url, cfg.target.url]
    names = ["gnss_bow", "gnss_stern", "stm32", "target"]
    assert urls == [f"serial:{DEFAULT_LINK_DIR / n}:115200" for n in names]
    opts = options_from_config(path)
    assert opts.antenna_bow_xy_m == (cfg.gnss.bow.antenna_x_m, cfg.gnss.bow.antenna_y_m)
    assert opts.antenna_stern_xy_m == (cfg.gnss.stern.antenna_x_m,
                                       cfg.gnss.stern.antenna_y_m)
    assert opts.target_source == cfg.target.source


def test_default_config_is_the_shipped_sim_toml() -> None:
    """Without --config the simulator matches sitl/configs/sim.toml (paper-sine, MAVLink)."""
    opts = options_from_config(default_config_path())
    assert opts.target_source == "mavlink" and opts.follow_sysid == 2
    assert opts.vessel == "dtmb5415_2m"


def test_bad_input_is_one_line_and_status_2(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    """An unknown scenario or an unreadable config exits 2 with one line on stderr."""
    from sitl.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text("[gnss\n")
    for argv, words in ((["--scenario", "no-such-scenario"], "no such built-in"),
                        (["--config", str(tmp_path / "missing.toml")], "cannot read"),
                        (["--config", str(bad)], "not valid TOML"),
                        (["--speed", "0"], "--speed")):
        assert main(["serve", "--ptys-file", "", "--link-dir", "", *argv]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and words in err, err


def test_closing_a_pty_wakes_its_reader(tmp_path: Path) -> None:
    """aclose() while a read waits on an open slave makes that read return EOF (b"")."""
    import asyncio

    async def main() -> bytes:
        pty = open_pty("dev", tmp_path)
        port = serial.Serial(str(tmp_path / "dev"), 115200, timeout=0.1)
        try:
            reader = asyncio.ensure_future(pty.read())
            await asyncio.sleep(0.2)  # parked on the fd, the slave open
            await pty.aclose()
            return await asyncio.wait_for(reader, 2.0)
        finally:
            port.close()

    assert asyncio.run(main()) == b""
