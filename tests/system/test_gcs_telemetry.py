"""The whole daemon against the simulator: HOME_POSITION and a complete GPS_RAW_INT.

A ground station (the project dialect's MAVLink object on a loopback UDP socket in the
virtual-time loop) says hello, asks for HOME_POSITION both ways (MAV_CMD_GET_HOME_POSITION and
REQUEST_MESSAGE) and records what the boat streams.
"""

from __future__ import annotations

import argparse
import asyncio
from pathlib import Path
from typing import Any

import pytest

from autopilot.gcs import dialect as mavlink
from autopilot.sim import simulate
from autopilot.vtime import VirtualTimeEventLoop
from tests.helpers.paths import free_udp_port


class Station(asyncio.DatagramProtocol):
    """Heartbeats and the two home requests out; every message of the boat kept by type."""

    def __init__(self) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.got: dict[str, list[Any]] = {}
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: object) -> None:
        for msg in self.mav.parse_buffer(data) or []:
            self.got.setdefault(msg.get_type(), []).append(msg)

    def _send(self, msg: Any, port: int) -> None:
        assert self.transport is not None
        self.transport.sendto(msg.pack(self.mav), ("127.0.0.1", port))

    async def run(self, port: int) -> None:
        hb = self.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                       0, 0, mavlink.MAV_STATE_ACTIVE)
        for i in range(10_000):
            self._send(hb, port)
            if i in (20, 21):  # once the boat has a fix
                cmd = (mavlink.MAV_CMD_GET_HOME_POSITION if i == 20
                       else mavlink.MAV_CMD_REQUEST_MESSAGE)
                self._send(self.mav.command_long_encode(
                    1, 1, cmd, 0, mavlink.MAVLINK_MSG_ID_HOME_POSITION if i == 21 else 0,
                    0, 0, 0, 0, 0, 0), port)
            await asyncio.sleep(1.0)


def _run(tmp_path: Path, gnss_protocol: str) -> tuple[dict, Station]:
    port = free_udp_port()
    args = argparse.Namespace(scenario="paper-square", controller="bompc", duration=40.0,
                              seed=None, realtime=False, speed=1.0,
                              gcs=[f"udpin:127.0.0.1:{port}"], out=None, json=False,
                              no_plots=True, gnss_protocol=gnss_protocol)

    async def main() -> tuple[dict, Station]:
        loop = asyncio.get_running_loop()
        _, st = await loop.create_datagram_endpoint(Station, local_addr=("127.0.0.1", 0))
        task = asyncio.create_task(st.run(port))
        out = await simulate(args, tmp_path)
        task.cancel()
        assert st.transport is not None
        st.transport.close()
        return out, st

    with asyncio.Runner(loop_factory=VirtualTimeEventLoop) as runner:
        return runner.run(main())


@pytest.mark.parametrize("gnss_protocol", ["ubx", "nmea"])
def test_home_position_and_a_complete_gps_raw_int(tmp_path: Path, gnss_protocol: str) -> None:
    """HOME_POSITION streamed and answered; GPS_RAW_INT with speed, course, accuracies, yaw."""
    _, st = _run(tmp_path, gnss_protocol)
    acks = {m.command: m.result for m in st.got.get("COMMAND_ACK", [])}
    assert acks[mavlink.MAV_CMD_GET_HOME_POSITION] == mavlink.MAV_RESULT_ACCEPTED
    assert acks[mavlink.MAV_CMD_REQUEST_MESSAGE] == mavlink.MAV_RESULT_ACCEPTED
    homes = st.got["HOME_POSITION"]
    assert len(homes) >= 4  # streamed at 0.2 Hz, on arming, and the two answers
    raw = st.got["GPS_RAW_INT"][-1]
    assert abs(homes[-1].latitude - raw.lat) < 2e5 and homes[-1].latitude != 0
    assert raw.fix_type >= 3 and raw.satellites_visible > 0
    assert 0 < raw.vel < 65535 and raw.cog < 36000  # cm/s and cdeg, not "unknown"
    gs = [m for m in st.got["GLOBAL_POSITION_INT"] if m.time_boot_ms <= 40_000][-1]
    assert raw.vel == pytest.approx(abs(complex(gs.vx, gs.vy)), rel=0.2, abs=30)
    assert raw.h_acc > 0 and raw.v_acc > 0  # mm, from NAV-PVT hAcc/vAcc or GST
    if gnss_protocol == "ubx":
        assert raw.vel_acc > 0  # NAV-PVT sAcc
    assert 0 < raw.yaw <= 36000  # the dual-antenna heading, 0 = unavailable
    hdg = st.got["GLOBAL_POSITION_INT"][-1].hdg
    assert min(abs(raw.yaw % 36000 - hdg), 36000 - abs(raw.yaw % 36000 - hdg)) < 500
