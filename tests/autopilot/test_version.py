"""One version everywhere: the package metadata, `autopilot --version`, AUTOPILOT_VERSION."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from importlib import metadata

from autopilot import __version__, version_triple
from tests.helpers.gcs import GcsClient, LinkThread, mavlink
from tests.helpers.paths import REPO


def test_version_is_the_one_in_pyproject() -> None:
    declared = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    assert __version__ == metadata.version("bompc-autopilot") == declared


def test_autopilot_version_flag() -> None:
    out = subprocess.run([sys.executable, "-m", "autopilot", "--version"], capture_output=True,
                         text=True, check=True).stdout
    assert out == f"autopilot {__version__}\n"


def test_version_triple() -> None:
    assert version_triple("1.12.3") == (1, 12, 3)
    assert version_triple("2.0") == (2, 0, 0)
    assert version_triple("0.4.0rc1+g1234") == (0, 4, 0)
    assert version_triple("0+unknown") == (0, 0, 0)


def test_ground_station_reads_the_same_version_in_autopilot_version() -> None:
    """flight_sw_version packs major.minor.patch as MAVLink defines (bytes 3, 2, 1)."""
    with LinkThread() as server:
        gcs = GcsClient(server.port)
        try:
            gcs.heartbeat()
            gcs.wait("HEARTBEAT")
            ack = gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE,
                              mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED
            msg = gcs.wait("AUTOPILOT_VERSION")
        finally:
            gcs.close()
    sw = msg.flight_sw_version
    assert (sw >> 24 & 0xFF, sw >> 16 & 0xFF, sw >> 8 & 0xFF) == version_triple(__version__)
