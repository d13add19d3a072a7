"""The STM32 actuator board: the counterpart of drivers.stm32, per docs/stm32-protocol.md.

`Stm32BoardSim` decodes SETPOINT frames (drivers.stm32.Stm32Decoder), drives the plant's
*actual* propeller speed and rudder angle with the vessel file's actuator dynamics
(mpc.actuators.step_actuators: rudder rate, propeller rate and lag, limits) each time
`step(dt)` is called (the World calls it at every plant step), and sends FEEDBACK at 10 Hz
and HEARTBEAT at 1 Hz.

States as in §5 of the protocol: DISARMED at power-up and on a SETPOINT with ARMED = 0
(propeller stopped, rudder centred), ARMED (follow the last valid SETPOINT), WATCHDOG when
no valid SETPOINT has arrived for 0.5 s (safe outputs, status bit set). ESTOP (a fault bit
set with `set_fault_bits`) holds the outputs safe in any state. Corrupt frames are dropped
and raise RX_ERRORS for a second; a rudder held off its setpoint for `stall_time_s` raises
RUDDER_STALL.

Fault hooks: `link_silent` (nothing in or out), `corrupt_rate` (flip a byte in a fraction
of the frames sent), `rudder_stuck`, `prop_dead` (the motor gives no thrust: measured n
falls to 0 whatever the setpoint), `set_fault_bits`.
"""

from __future__ import annotations

import enum
import math
from typing import Protocol

import numpy as np

from drivers.messages import (
    ActuatorFault,
    ActuatorFeedback,
    ActuatorSetpoint,
    BoardHeartbeat,
    BoardNode,
)
from drivers.stm32 import (
    FEEDBACK_RATE_HZ,
    HEARTBEAT_RATE_HZ,
    PROTOCOL_VERSION,
    WATCHDOG_TIMEOUT_S,
    Stm32Decoder,
    Stm32Encoder,
)
from drivers.transport import ByteStream
from mpc.actuators import step_actuators
from mpc.vessel import Vessel
from sitl.devices.clock import SimClock, serve_until_closed

__all__ = ["ActuatorPort", "BoardState", "Stm32BoardSim"]

RX_ERROR_HOLD_S = 1.0
"""RX_ERRORS stays set this long after the last corrupt frame (§4.2: 'in the last second')."""
_RUDDER_MSG_MAX_RAD = math.radians(89.99)
_N_MSG_MAX_RPS = 299.0


class ActuatorPort(Protocol):
    """Where the actual actuator values live (the Plant)."""

    n_rps: float
    delta_rad: float


class BoardState(enum.Enum):
    """The board's state machine (§5)."""

    DISARMED = "disarmed"
    ARMED = "armed"
    WATCHDOG = "watchdog"


class Stm32BoardSim:
    """The actuator board: setpoints in, actuator dynamics on the plant, feedback out."""

    def __init__(self, plant_actuators: ActuatorPort, vessel: Vessel,
                 rng: np.random.Generator | None = None, *, clock: SimClock | None = None,
                 supply_v: float = 12.6, n_noise_rps: float = 0.01,
                 rudder_noise_rad: float = math.radians(0.05),
                 stall_tolerance_rad: float = math.radians(2.0), stall_time_s: float = 1.0,
                 feedback_rate_hz: float = FEEDBACK_RATE_HZ) -> None:
        """A board driving ``plant_actuators`` within ``vessel``'s actuator limits."""
        self.port = plant_actuators
        self.vessel = vessel
        self.rng = rng or np.random.default_rng(0)
        self.clock = clock or SimClock()
        self.supply_v = supply_v
        self.n_noise_rps = n_noise_rps
        self.rudder_noise_rad = rudder_noise_rad
        self.stall_tolerance_rad = stall_tolerance_rad
        self.stall_time_s = stall_time_s
        self.feedback_rate_hz = feedback_rate_hz
        self.state = BoardState.DISARMED
        self.setpoint: ActuatorSetpoint | None = None
        """Last valid SETPOINT (armed or not)."""
        self.last_valid_t = 0.0
        """Sim time of the last valid SETPOINT (power-up counts as one, for the watchdog)."""
        self.host_heartbeat: BoardHeartbeat | None = None
        self.decoder = Stm32Decoder()
        self.encoder = Stm32Encoder()
        self.fault_bits = ActuatorFault(0)
        self.setpoints_received = 0
        self.watchdog_trips = 0
        self.frames_sent = 0
        self.frames_corrupted = 0
        self.connections = 0
        self._silent_until = -math.inf
        self._corrupt_p = 0.0
        self._corrupt_until = math.inf
        self._stuck_rad: float | None = None
        self._stuck_until = math.inf
        self._prop_dead_until = -math.inf
        self._last_rx_error_t = -math.inf
        self._rx_errors_seen = 0
        self._progress_t = 0.0
        self._stalled = False

    # ---- fault hooks ---------------------------------------------------------------------

    def _now(self, at_s: float | None) -> float:
        """``at_s`` if given, else sim time now."""
        return self.clock.now() if at_s is None else at_s

    def link_silent(self, duration_s: float, *, at_s: float | None = None) -> None:
        """The link is cut for ``duration_s``: bytes in are lost and nothing is sent."""
        self._silent_until = max(self._silent_until, self._now(at_s) + duration_s)

    def corrupt_rate(self, p: float, duration_s: float | None = None, *,
                     at_s: float | None = None) -> None:
        """Flip a byte in a fraction ``p`` of the frames sent (for ``duration_s``, or for good)."""
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"corrupt_rate: p must be in [0, 1], got {p!r}")
        self._corrupt_p = float(p)
        self._corrupt_until = math.inf if duration_s is None else self._now(at_s) + duration_s

    def rudder_stuck(self, angle_rad: float | None = None, duration_s: float | None = None, *,
                     at_s: float | None = None) -> None:
        """The rudder stays at ``angle_rad`` (None: where it is now) for ``duration_s``."""
        self._stuck_rad = float(self.port.delta_rad if angle_rad is None else angle_rad)
        self._stuck_until = math.inf if duration_s is None else self._now(at_s) + duration_s

    def prop_dead(self, duration_s: float | None = None, *, at_s: float | None = None) -> None:
        """The propeller motor gives out: n runs down to 0 whatever the setpoint."""
        self._prop_dead_until = (math.inf if duration_s is None
                                 else self._now(at_s) + duration_s)

    def set_fault_bits(self, bits: int | ActuatorFault) -> None:
        """Report these fault bits (ESTOP also holds the outputs safe); 0 clears them."""
        self.fault_bits = ActuatorFault(int(bits) & 0xFFFF)

    def silent_at(self, t_s: float) -> bool:
        """Whether the link is cut at ``t_s``."""
        return t_s < self._silent_until

    # ---- the state machine and actuators ---------------------------------------------------

    def _update_state(self, t_s: float) -> None:
        """The watchdog: no valid SETPOINT for 0.5 s → WATCHDOG."""
        if self.state != BoardState.WATCHDOG and t_s - self.last_valid_t >= WATCHDOG_TIMEOUT_S:
            self.state = BoardState.WATCHDOG
            self.watchdog_trips += 1

    def on_setpoint(self, sp: ActuatorSetpoint, t_s: float) -> None:
        """A valid SETPOINT: feed the watchdog and take the state it asks for."""
        self.setpoint = sp
        self.setpoints_received += 1
        self.last_valid_t = t_s
        self.state = BoardState.ARMED if sp.armed else BoardState.DISARMED

    def on_bytes(self, data: bytes, t_s: float) -> None:
        """Bytes from the host: decode, act on valid SETPOINTs, note HEARTBEATs and errors."""
        if self.silent_at(t_s):
            return
        for msg in self.decoder.feed(data, t_s):
            if isinstance(msg, ActuatorSetpoint):
                self.on_setpoint(msg, t_s)
            elif isinstance(msg, BoardHeartbeat) and msg.node == BoardNode.HOST:
                self.host_heartbeat = msg
        c = self.decoder
        errors = c.bad_frames + c.bad_checksum + c.bad_values + c.unsupported
        if errors != self._rx_errors_seen:
            self._rx_errors_seen = errors
            self._last_rx_error_t = t_s

    def command_at(self, t_s: float) -> tuple[float, float]:
        """What the board drives towards now: the setpoint when ARMED, else stop/centre."""
        self._update_state(t_s)
        if (self.state != BoardState.ARMED or self.setpoint is None
                or ActuatorFault.ESTOP in self.fault_bits):
            return 0.0, 0.0
        return self.setpoint.n_rps, self.setpoint.rudder_rad

    def step(self, dt_s: float, t_s: float | None = None) -> None:
        """Move the plant's actual n and δ for ``dt_s`` (step_actuators, faults applied)."""
        t = self.clock.now() if t_s is None else t_s
        cmd_n, cmd_d = self.command_at(t)
        if t < self._prop_dead_until:
            cmd_n = 0.0
        before = self.port.delta_rad
        n, d = step_actuators(cmd_n, cmd_d, self.port.n_rps, before, dt_s, self.vessel)
        if self._stuck_rad is not None:
            if t < self._stuck_until:
                d = self._stuck_rad
            else:
                self._stuck_rad = None
        self.port.n_rps, self.port.delta_rad = float(n), float(d)
        self._check_stall(t, cmd_d, moved=abs(float(d) - before) > 1e-9)

    def _check_stall(self, t_s: float, cmd_d: float, *, moved: bool) -> None:
        """RUDDER_STALL: off its target by more than the tolerance, and not moving, too long."""
        target = max(-self.vessel.rudder_max_rad, min(self.vessel.rudder_max_rad, cmd_d))
        if moved or abs(self.port.delta_rad - target) <= self.stall_tolerance_rad:
            self._progress_t = t_s
        self._stalled = t_s - self._progress_t > self.stall_time_s

    async def run_actuators(self, dt_s: float = 0.01) -> None:
        """Step the actuators every ``dt_s`` of sim time (when no World drives them)."""
        k = self.clock.next_tick(dt_s)
        while True:
            await self.clock.sleep_until(k * dt_s)
            self.step(dt_s, k * dt_s)
            k += 1

    # ---- what the board sends --------------------------------------------------------------

    def faults_at(self, t_s: float) -> ActuatorFault:
        """Fault bits reported now: the set ones, RX_ERRORS and RUDDER_STALL as they stand."""
        bits = self.fault_bits
        if t_s - self._last_rx_error_t <= RX_ERROR_HOLD_S:
            bits |= ActuatorFault.RX_ERRORS
        if self._stalled:
            bits |= ActuatorFault.RUDDER_STALL
        return bits

    def feedback(self, t_s: float) -> ActuatorFeedback:
        """The FEEDBACK message for now: measured values (with sensor noise) and status."""
        self._update_state(t_s)
        w0, w1 = self.rng.standard_normal(2).tolist()
        n = self.port.n_rps + self.n_noise_rps * w0
        d = self.port.delta_rad + self.rudder_noise_rad * w1
        return ActuatorFeedback(
            t=t_s,
            n_rps=max(-_N_MSG_MAX_RPS, min(_N_MSG_MAX_RPS, n)),
            rudder_rad=max(-_RUDDER_MSG_MAX_RAD, min(_RUDDER_MSG_MAX_RAD, d)),
            supply_v=self.supply_v,
            faults=self.faults_at(t_s),
            armed=self.state == BoardState.ARMED,
            watchdog_tripped=self.state == BoardState.WATCHDOG,
            setpoint_seq=self.setpoint.seq if self.setpoint is not None else 0,
        )

    def heartbeat(self, t_s: float) -> BoardHeartbeat:
        """The board's HEARTBEAT (uptime = sim time since power-up)."""
        return BoardHeartbeat(t=t_s, node=BoardNode.BOARD, uptime_s=max(t_s, 0.0),
                              protocol_version=PROTOCOL_VERSION)

    def _corrupt(self, frame: bytes) -> bytes:
        """Maybe flip one byte of a frame (never into or out of a 0x00 delimiter)."""
        r = self.rng.random(2)
        if self._corrupt_p <= 0.0 or float(r[0]) >= self._corrupt_p:
            return frame
        data = bytearray(frame)
        i = min(int(float(r[1]) * (len(data) - 1)), len(data) - 2)
        mask = 0x5A if data[i] != 0x5A else 0xA5
        data[i] ^= mask
        self.frames_corrupted += 1
        return bytes(data)

    def _send_frame(self, frame: bytes, t_s: float) -> bytes:
        """A frame as it leaves the board (corruption applied while it lasts)."""
        self.frames_sent += 1
        if t_s < self._corrupt_until:
            return self._corrupt(frame)
        return frame

    # ---- serving ---------------------------------------------------------------------------

    async def serve(self, stream: ByteStream) -> None:
        """Talk to the host on ``stream`` until it closes: setpoints in, feedback out."""
        self.connections += 1
        await stream.write(b"\x00")  # flush the host's partial frame (§2)
        await serve_until_closed(stream, lambda: self._emit(stream),
                                 lambda data: self.on_bytes(data, self.clock.now()))

    async def _emit(self, stream: ByteStream) -> None:
        """FEEDBACK at 10 Hz, HEARTBEAT on every tenth tick (1 Hz)."""
        period = 1.0 / self.feedback_rate_hz
        per_hb = max(1, round(self.feedback_rate_hz / HEARTBEAT_RATE_HZ))
        k = self.clock.next_tick(period)
        while True:
            t = k * period
            await self.clock.sleep_until(t)
            if not self.silent_at(t):
                data = self._send_frame(self.encoder.feedback(self.feedback(t)), t)
                if k % per_hb == 0:
                    data += self._send_frame(self.encoder.heartbeat(self.heartbeat(t)), t)
                await stream.write(data)
            k += 1
