"""`autopilot sim` end to end: the whole daemon against the simulator, a MAVLink client on.

The client is a separate pymavlink MAVLink object on a loopback UDP socket in the same
(virtual-time) loop: it sends a ground station's HEARTBEAT and reads what the boat sends.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from autopilot.sim import simulate
from autopilot.vtime import VirtualTimeEventLoop
from tests.helpers.paths import REPO, free_udp_port

FOLLOW = 6


class GroundStation(asyncio.DatagramProtocol):
    """A minimal MAVLink ground station: heartbeats out, the boat's messages in."""

    def __init__(self) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.modes_seen: set[int] = set()
        self.types_seen: set[int] = set()
        self.texts: list[str] = []
        self.target_seen = False
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: object) -> None:
        for msg in self.mav.parse_buffer(data) or []:
            kind = msg.get_type()
            if kind == "HEARTBEAT":
                self.types_seen.add(msg.type)
                self.modes_seen.add(msg.custom_mode)
            elif kind == "STATUSTEXT":
                self.texts.append(msg.text)
            elif kind in ("ADSB_VEHICLE", "AIS_VESSEL"):
                self.target_seen = True

    async def beat(self, port: int) -> None:
        hb = self.mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID,
                                       0, 0, mavlink2.MAV_STATE_ACTIVE)
        while True:
            assert self.transport is not None
            self.transport.sendto(hb.pack(self.mav), ("127.0.0.1", port))
            await asyncio.sleep(1.0)


def _args(scenario: str, port: int, **kw: object) -> argparse.Namespace:
    base = dict(scenario=scenario, controller="bompc", duration=None, seed=None,
                realtime=False, speed=1.0, gcs=[f"udpin:127.0.0.1:{port}"], out=None,
                json=False, no_plots=True, gnss_protocol="nmea")
    base.update(kw)
    return argparse.Namespace(**base)


def _run_with_gcs(scenario: str, run_dir: Path) -> tuple[dict, GroundStation]:
    port = free_udp_port()

    async def main() -> tuple[dict, GroundStation]:
        loop = asyncio.get_running_loop()
        _, gs = await loop.create_datagram_endpoint(GroundStation,
                                                    local_addr=("127.0.0.1", 0))
        beat = asyncio.create_task(gs.beat(port))
        out = await simulate(_args(scenario, port), run_dir)
        beat.cancel()
        assert gs.transport is not None
        gs.transport.close()
        return out, gs

    with asyncio.Runner(loop_factory=VirtualTimeEventLoop) as runner:
        return runner.run(main())


@pytest.fixture(scope="module")
def square(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, GroundStation]:
    """paper-square through the whole daemon with a ground station attached."""
    return _run_with_gcs("paper-square", tmp_path_factory.mktemp("square"))


def test_paper_square_through_the_daemon_meets_the_acceptance(square: tuple) -> None:
    """Settles by 74 s, ≥ 99% in the zone, never inside d2, with the evaluator's travel."""
    out, _ = square
    m = out["result"].metrics
    assert out["rc"] == 0
    assert m["settle_s"] is not None and m["settle_s"] <= 74.0
    assert m["in_zone_fraction"] >= 0.99
    assert m["range_min_m"] >= 300.0
    assert m["held_steps"] == 0
    # The closed-loop evaluator's figures on the same case (tests/mpc/test_bompc.py) are
    # ~184 deg and ~23 rev/s (it brakes astern in the turns, D20); the daemon's navigation
    # adds some noise, not a multiple. The propeller stays inside #4's bound: 70 % of the
    # PID's 33.6 rev/s on this case.
    assert m["rudder_travel_deg"] <= 300.0
    assert m["prop_travel_rps"] <= 0.7 * 33.6


def test_ground_station_sees_the_boat_follow(square: tuple) -> None:
    """The client sees a surface boat in FOLLOW (HEARTBEAT custom_mode) and the target."""
    _, gs = square
    assert mavlink2.MAV_TYPE_SURFACE_BOAT in gs.types_seen
    assert FOLLOW in gs.modes_seen
    assert gs.target_seen


def test_run_folder_holds_the_logs(square: tuple, tmp_path_factory: pytest.TempPathFactory
                                   ) -> None:
    """The run folder has the event log (with the mode change) and a tlog pymavlink reads."""
    from pymavlink import mavutil

    out, _ = square
    daemon = out["daemon"]
    events = (daemon.log_dir / "events.jsonl").read_text().splitlines()
    assert any(json.loads(e).get("text") == "Mode FOLLOW" for e in events)
    tlogs = list(daemon.log_dir.glob("*.tlog"))
    assert len(tlogs) == 1
    conn = mavutil.mavlink_connection(str(tlogs[0]))
    kinds = set()
    while (msg := conn.recv_match()) is not None:
        kinds.add(msg.get_type())
    assert {"HEARTBEAT", "GLOBAL_POSITION_INT"} <= kinds


def test_paper_sine_through_the_daemon_holds_the_band(tmp_path: Path) -> None:
    """The paper's 2 m experiment through the daemon: ≥ 95% in the 3-7 m band."""
    out, gs = _run_with_gcs("paper-sine", tmp_path)
    m = out["result"].metrics
    assert m["in_zone_fraction"] >= 0.95
    assert m["range_min_m"] >= 3.0
    assert FOLLOW in gs.modes_seen


def test_same_seed_gives_byte_identical_metrics(tmp_path: Path) -> None:
    """Two runs with the same seed write byte-identical metrics.json."""
    outs = []
    for i in range(2):
        run = tmp_path / f"r{i}"
        subprocess.run([sys.executable, "-m", "autopilot.cli", "sim", "--scenario",
                        "paper-sine", "--seed", "7", "--out", str(run), "--no-plots"],
                       check=True, cwd=REPO, capture_output=True)
        outs.append((run / "metrics.json").read_bytes())
    assert outs[0] == outs[1]
    assert json.loads(outs[0])["in_zone_fraction"] is not None
