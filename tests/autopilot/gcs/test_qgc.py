"""QGroundControl's connection sequence, replayed from its source, against the link.

QGroundControl cannot run here, so `QgcReplay` sends what QGC sends, in QGC's order, and
checks what QGC checks, as read in QGC's source (mavlink/qgroundcontrol):

- `src/Vehicle/InitialConnectStateMachine.cc`: REQUEST_MESSAGE AUTOPILOT_VERSION (capabilities
  from it), REQUEST_MESSAGE PROTOCOL_VERSION (a vehicle that never answers is talked to in
  MAVLink 1 from then on; the current source skips this step for ArduPilot, older QGC and
  non-ArduPilot plugins ask), component information, standard modes, parameters, mission,
  then geofence and rally points only when the capabilities claim them;
- `ComponentInformationManager`: REQUEST_MESSAGE COMPONENT_METADATA, then
  COMPONENT_INFORMATION, both may be refused;
- `StandardModes.cc`: REQUEST_MESSAGE AVAILABLE_MODES with param2 = 1, 2, ... until
  mode_index reaches number_modes;
- `ParameterManager.cc`: PARAM_REQUEST_LIST to MAV_COMP_ID_ALL, every index 0..count-1;
- `PlanManager.cc`: MISSION_REQUEST_LIST (mission type 0) answered by MISSION_COUNT;
- `Vehicle.cc`: HEARTBEAT 1 Hz as a GCS; `setFlightMode` sends MAV_CMD_DO_SET_MODE
  (param1 MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 the custom mode) because
  `APMFirmwarePlugin::MAV_CMD_DO_SET_MODE_is_supported()` is true; `setArmed` sends
  COMPONENT_ARM_DISARM param1 1, `forceArm` param2 2989; `APMFirmwarePlugin` reads the
  integer PARAM_VALUEs C-cast.

The client is the project dialect's generated `MAVLink` class over a loopback UDP socket,
like QGC's own MAVLink 2 C library: every packet in both directions is checked to be
MAVLink 2 (and signed, when signing is on).
"""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from autopilot.gcs import dialect as mavlink
from autopilot.gcs.signing import TICKS_PER_S
from tests.helpers.fake_vehicle import FakeVehicle
from tests.helpers.gcs import LinkThread

KEY = bytes(range(7, 39))
WAIT_S = 5.0
QGC_SYSID, QGC_COMPID = 255, mavlink.MAV_COMP_ID_MISSIONPLANNER  # QGC's defaults (190)
SIGNING_EPOCH = 1420070400


class QgcReplay:
    """A ground station that speaks as QGroundControl does, checking every packet it gets."""

    def __init__(self, port: int, key: bytes | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.peer = ("127.0.0.1", port)
        self.mav = mavlink.MAVLink(self, srcSystem=QGC_SYSID, srcComponent=QGC_COMPID)
        self.mav.robust_parsing = True
        self.signed = key is not None
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 1
            self.mav.signing.timestamp = int((time.time() - SIGNING_EPOCH) * TICKS_PER_S)
            self.mav.signing.allow_unsigned_callback = lambda mav, msg_id: False
        self.sent_v1 = 0
        self.received: list[Any] = []
        self.pending: list[Any] = []

    # pymavlink writes packed packets here
    def write(self, packet: bytes) -> None:
        """Send one packet to the vehicle (always MAVLink 2, signed when keyed)."""
        if packet[0] != mavlink.PROTOCOL_MARKER_V2:
            self.sent_v1 += 1
        self.sock.sendto(packet, self.peer)

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()

    def _pump(self) -> None:
        try:
            data, _ = self.sock.recvfrom(65536)
        except TimeoutError:
            return
        for msg in self.mav.parse_buffer(data) or []:
            buf = bytes(msg.get_msgbuf())
            assert buf[0] == mavlink.PROTOCOL_MARKER_V2, f"MAVLink 1 from the vehicle: {msg}"
            if self.signed:
                assert buf[2] & mavlink.MAVLINK_IFLAG_SIGNED, f"unsigned from the vehicle: {msg}"
            assert msg.get_type() != "BAD_DATA", msg
            self.received.append(msg)
            self.pending.append(msg)

    def wait(self, mtype: str, cond: Any = None, timeout: float = WAIT_S) -> Any:
        """The next message of `mtype` (matching `cond`) from the vehicle, else fail."""
        deadline = time.monotonic() + timeout
        while True:
            for i, msg in enumerate(self.pending):
                if msg.get_type() == mtype and (cond is None or cond(msg)):
                    del self.pending[i]
                    return msg
            self.pending = self.pending[-500:]
            assert time.monotonic() < deadline, f"no {mtype} within {timeout} s"
            self._pump()

    def heartbeat(self) -> None:
        """QGC's 1 Hz GCS heartbeat (Vehicle.cc / MAVLinkProtocol)."""
        self.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                mavlink.MAV_STATE_ACTIVE)

    def command(self, command: int, *params: float) -> Any:
        """COMMAND_LONG to component 1 (QGC's sendMavCommand) and its COMMAND_ACK."""
        p = [*params, *[0.0] * (7 - len(params))]
        self.mav.command_long_send(1, mavlink.MAV_COMP_ID_AUTOPILOT1, command, 0, *p)
        return self.wait("COMMAND_ACK", cond=lambda m: m.command == command)

    def request_message(self, msg_id: int, param2: float = 0.0) -> tuple[int, Any]:
        """Vehicle::requestMessage: the ack's result and, if ACCEPTED, the message."""
        ack = self.command(mavlink.MAV_CMD_REQUEST_MESSAGE, msg_id, param2)
        if ack.result != mavlink.MAV_RESULT_ACCEPTED:
            return ack.result, None
        name = mavlink.mavlink_map[msg_id].msgname
        return ack.result, self.wait(name, timeout=1.0)  # QGC: within 1 s of the ack


@pytest.fixture(params=[False, True], ids=["unsigned", "signed"])
def replay(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[tuple[LinkThread,
                                                                              QgcReplay]]:
    """The link (signing on or off) and a QGC replay client that has sent a heartbeat."""
    kwargs: dict[str, Any] = {}
    key = None
    if request.param:
        key = KEY
        (tmp_path / "signing.key").write_bytes(KEY)
        (tmp_path / "signing.key").chmod(0o600)
        kwargs["signing_key_path"] = tmp_path / "signing.key"
    with LinkThread(FakeVehicle(), **kwargs) as server:
        qgc = QgcReplay(server.port, key)
        try:
            qgc.heartbeat()
            yield server, qgc
        finally:
            qgc.close()


def test_qgc_connects_selects_hold_and_follow_and_arms(
        replay: tuple[LinkThread, QgcReplay]) -> None:
    """QGC's whole connect sequence completes in MAVLink 2, then HOLD, FOLLOW and arming work."""
    server, qgc = replay
    hb = qgc.wait("HEARTBEAT", cond=lambda m: m.get_srcSystem() == 1)
    # APMFirmwarePluginFactory: an ArduPilot boat gets ArduRoverFirmwarePlugin.
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.type == mavlink.MAV_TYPE_SURFACE_BOAT
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.custom_mode == 4

    # _stateRequestAutopilotVersion
    result, version = qgc.request_message(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert result == mavlink.MAV_RESULT_ACCEPTED
    caps = version.capabilities
    assert caps & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert caps & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert not caps & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    fence_rally = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                   | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
    assert not caps & fence_rally  # so QGC skips _stateRequestGeoFence / _RallyPoints

    # _stateRequestProtocolVersion: answered, so QGC keeps MAVLink 2 (max_version 200).
    result, proto = qgc.request_message(mavlink.MAVLINK_MSG_ID_PROTOCOL_VERSION)
    assert result == mavlink.MAV_RESULT_ACCEPTED
    assert proto.max_version >= 200 and proto.min_version <= 200

    # _stateRequestCompInfo: COMPONENT_METADATA then COMPONENT_INFORMATION, refused at once.
    for msg_id in (mavlink.MAVLINK_MSG_ID_COMPONENT_METADATA,
                   mavlink.MAVLINK_MSG_ID_COMPONENT_INFORMATION):
        assert qgc.request_message(msg_id)[0] != mavlink.MAV_RESULT_ACCEPTED

    # _stateRequestStandardModes: one index at a time until mode_index == number_modes.
    names: dict[int, str] = {}
    index = 1
    while True:
        result, mode = qgc.request_message(mavlink.MAVLINK_MSG_ID_AVAILABLE_MODES, index)
        assert result == mavlink.MAV_RESULT_ACCEPTED and mode.mode_index == index
        names[mode.custom_mode] = mode.mode_name
        if mode.mode_index >= mode.number_modes:
            break
        index += 1
    assert names == {0: "MANUAL", 4: "HOLD", 6: "FOLLOW"}

    # _stateRequestParameters: every index once, integers C-cast (APMFirmwarePlugin).
    qgc.mav.param_request_list_send(1, mavlink.MAV_COMP_ID_ALL)
    values: dict[int, Any] = {}
    while len(values) < len(server.params):
        m = qgc.wait("PARAM_VALUE")
        assert m.param_count == len(server.params)
        values[m.param_index] = m
    np_value = values[server.params.index("MPC_NP")]
    assert np_value.param_type == mavlink.MAV_PARAM_TYPE_INT32 and np_value.param_value == 10.0

    # _stateRequestMission: an empty plan.
    qgc.mav.mission_request_list_send(1, mavlink.MAV_COMP_ID_AUTOPILOT1,
                                      mavlink.MAV_MISSION_TYPE_MISSION)
    assert qgc.wait("MISSION_COUNT").count == 0
    qgc.heartbeat()

    # The Fly View's mode menu: ArduRoverFirmwarePlugin "Hold", then "Follow".
    for number in (4, 6):
        ack = qgc.command(mavlink.MAV_CMD_DO_SET_MODE,
                          mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert qgc.wait("HEARTBEAT", cond=lambda m, n=number: m.get_srcSystem() == 1
                        and m.custom_mode == n)
    assert server.vehicle.custom_mode == 6

    # Arm (Vehicle::setArmed); refused without a fix, then QGC's force-arm (2989) arms.
    server.vehicle.has_fix = False
    assert qgc.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == \
        mavlink.MAV_RESULT_FAILED
    assert qgc.wait("STATUSTEXT").text.startswith("PreArm:")
    ack = qgc.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 2989)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert server.vehicle.arm_requests[-1] == (True, True)
    hb = qgc.wait("HEARTBEAT", cond=lambda m: m.get_srcSystem() == 1
                  and m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.custom_mode == 6
    assert qgc.sent_v1 == 0


def test_protocol_version_also_answers_the_old_command(
        replay: tuple[LinkThread, QgcReplay]) -> None:
    """MAV_CMD_REQUEST_PROTOCOL_VERSION (519) is ACCEPTED and followed by PROTOCOL_VERSION."""
    _, qgc = replay
    ack = qgc.command(mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    proto = qgc.wait("PROTOCOL_VERSION", timeout=1.0)
    assert (proto.version, proto.min_version, proto.max_version) == (200, 100, 200)
    assert bytes(proto.spec_version_hash) == bytes.fromhex("de1e078a3a7c53c9")
