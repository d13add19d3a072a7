"""The STM32 board emulator: setpoints in, actuator dynamics, feedback, watchdog and faults."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from autopilot.vtime import run_virtual
from drivers.messages import (
    ActuatorFault,
    ActuatorFeedback,
    ActuatorSetpoint,
    BoardHeartbeat,
    BoardNode,
)
from drivers.stm32 import Stm32Decoder, Stm32Encoder
from drivers.transport import memory_pipe
from mpc.vessel import load_vessel
from sitl.devices.board import BoardState, Stm32BoardSim
from sitl.devices.clock import SimClock

VESSEL = load_vessel("dtmb5415")  # rudder 9°/s, propeller 0.5 rev/s per s
Command = Callable[[float], ActuatorSetpoint | None]


@dataclass
class Port:
    """The plant's actual actuator values."""

    n_rps: float = 0.0
    delta_rad: float = 0.0


@dataclass
class Run:
    """What the host saw: feedback and heartbeats with their receive times."""

    board: Stm32BoardSim
    port: Port
    feedback: list[ActuatorFeedback]
    heartbeats: list[BoardHeartbeat]
    decoder: Stm32Decoder

    def at(self, t: float) -> ActuatorFeedback:
        """The last feedback received at or before ``t``."""
        return [fb for fb in self.feedback if fb.t <= t + 1e-9][-1]


def _drive(command: Command, duration_s: float,
           setup: Callable[[Stm32BoardSim], None] | None = None,
           hooks: dict[float, Callable[[Stm32BoardSim], None]] | None = None) -> Run:
    """Run the board for ``duration_s`` in virtual time with a host sending ``command(t)``."""

    async def main() -> Run:
        clock = SimClock()
        port = Port()
        board = Stm32BoardSim(port, VESSEL, np.random.default_rng(1), clock=clock,
                              n_noise_rps=0.0, rudder_noise_rad=0.0)
        if setup is not None:
            setup(board)
        host, dev = memory_pipe()
        decoder = Stm32Decoder()
        encoder = Stm32Encoder()
        run = Run(board, port, [], [], decoder)
        loop = asyncio.get_running_loop()

        async def rx() -> None:
            while data := await host.read():
                for m in decoder.feed(data, clock.now()):
                    if isinstance(m, ActuatorFeedback):
                        run.feedback.append(m)
                    elif isinstance(m, BoardHeartbeat):
                        run.heartbeats.append(m)

        async def tx() -> None:
            k = 0
            while True:
                await clock.sleep_until(k * 0.1)
                t = k * 0.1
                for at, hook in (hooks or {}).items():
                    if abs(at - t) < 1e-6:
                        hook(board)
                sp = command(t)
                if sp is not None:
                    await host.write(encoder.setpoint(sp))
                k += 1

        tasks = [asyncio.ensure_future(c) for c in (board.serve(dev), board.run_actuators(0.01),
                                                    rx(), tx())]
        await asyncio.sleep(duration_s - loop.time() + 0.001)
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        return run

    return run_virtual(main())


def _armed(n: float, rudder_deg: float) -> Command:
    return lambda t: ActuatorSetpoint(t, n, math.radians(rudder_deg), True)


def test_feedback_follows_the_setpoint_at_the_vessels_rates() -> None:
    """Armed: rudder moves at 9°/s to 20°, propeller at 0.5 rev/s² to 1.5; FEEDBACK at 10 Hz."""
    run = _drive(_armed(1.5, 20.0), 5.0)
    rate = math.degrees(VESSEL.rudder_rate_max_rad_s)
    for t in (0.6, 1.1, 2.0):  # setpoint from t = 0 (arrives at once), feedback each 0.1 s
        assert math.degrees(run.at(t).rudder_rad) == pytest.approx(rate * t, abs=0.2)
        assert run.at(t).n_rps == pytest.approx(VESSEL.n_rate_max_rps_s * t, abs=0.02)
    assert math.degrees(run.at(4.9).rudder_rad) == pytest.approx(20.0, abs=0.01)
    assert run.at(4.9).n_rps == pytest.approx(1.5, abs=0.01)
    assert run.at(4.9).armed and not run.at(4.9).watchdog_tripped
    assert run.at(4.9).setpoint_seq in (48, 49)  # the 4.9 s setpoint and feedback tie
    times = [fb.t for fb in run.feedback]
    assert len(times) == 51 and np.allclose(np.diff(times), 0.1)  # 0.0 ... 5.0 s
    assert [round(h.t, 6) for h in run.heartbeats] == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    assert all(h.node == BoardNode.BOARD and h.protocol_version == 1 for h in run.heartbeats)
    assert run.heartbeats[-1].uptime_s == pytest.approx(5.0)


def test_the_board_clamps_to_its_limits() -> None:
    """A 60° / 50 rev/s setpoint drives the rudder to 35° and n to n_max only."""
    run = _drive(_armed(50.0, 60.0), 8.0)
    assert math.degrees(run.at(7.9).rudder_rad) == pytest.approx(35.0, abs=0.01)
    assert run.at(7.9).n_rps == pytest.approx(VESSEL.n_max_rps, abs=0.01)


def test_watchdog_centres_and_stops_after_half_a_second() -> None:
    """Setpoints stop at 3 s: by 3.5 s WATCHDOG, rudder centring, propeller slowing; then back."""

    def command(t: float) -> ActuatorSetpoint | None:
        if 3.0 <= t < 6.0:
            return None
        return ActuatorSetpoint(t, 1.0, math.radians(15.0), True)

    run = _drive(command, 9.0)
    last = run.at(2.95)  # the last setpoint was sent at 2.9 s
    assert not run.at(3.3).watchdog_tripped and run.at(3.3).armed
    tripped = [fb for fb in run.feedback if fb.watchdog_tripped]
    assert tripped[0].t == pytest.approx(3.4)  # 0.5 s after the 2.9 s setpoint
    assert not tripped[0].armed
    assert abs(run.at(4.5).rudder_rad) < abs(last.rudder_rad) - math.radians(5.0)
    assert run.at(4.5).n_rps < last.n_rps - 0.3
    assert run.at(5.9).rudder_rad == pytest.approx(0.0, abs=1e-6)
    assert run.at(5.9).n_rps == pytest.approx(0.0, abs=1e-6)
    assert run.at(6.2).armed and not run.at(6.2).watchdog_tripped  # the host resumes
    assert run.board.watchdog_trips == 1


def test_no_setpoint_ever_trips_the_watchdog_too() -> None:
    """From power-up with no host the board reports WATCHDOG after 0.5 s, outputs safe."""
    run = _drive(lambda t: None, 2.0, setup=lambda b: setattr(b.port, "delta_rad", 0.2))
    assert not run.at(0.3).watchdog_tripped and not run.at(0.3).armed
    assert run.at(1.0).watchdog_tripped
    assert run.at(1.9).rudder_rad == pytest.approx(0.0, abs=1e-6)


def test_disarmed_setpoints_hold_centre_and_stop() -> None:
    """armed=False: whatever n and rudder it carries, the board centres and stops."""
    run = _drive(lambda t: ActuatorSetpoint(t, 1.5, math.radians(20.0), t < 2.0), 6.0)
    assert math.degrees(run.at(1.9).rudder_rad) > 15.0
    fb = run.at(5.9)
    assert not fb.armed and not fb.watchdog_tripped
    assert fb.rudder_rad == pytest.approx(0.0, abs=1e-6)
    assert fb.n_rps == pytest.approx(0.0, abs=1e-6)
    assert run.board.state == BoardState.DISARMED


def test_link_silent_is_silence_both_ways() -> None:
    """link_silent(1 s): no feedback in that second, setpoints lost, so the watchdog trips."""
    run = _drive(_armed(1.0, 10.0), 4.0,
                 hooks={1.0: lambda b: b.link_silent(1.0)})
    assert not [fb for fb in run.feedback if 1.05 <= fb.t < 1.95]
    assert run.board.watchdog_trips == 1  # setpoints were lost for 1 s
    assert run.at(3.9).armed


def test_corrupt_rate_flips_bytes_in_that_share_of_frames() -> None:
    """corrupt_rate(0.3): about 30 % of frames fail their CRC at the host and are dropped."""
    run = _drive(_armed(1.0, 0.0), 20.0, setup=lambda b: b.corrupt_rate(0.3))
    sent = run.board.frames_sent
    bad = run.decoder.bad_checksum + run.decoder.bad_frames + run.decoder.unsupported
    assert run.board.frames_corrupted / sent == pytest.approx(0.3, abs=0.08)
    assert bad >= 0.8 * run.board.frames_corrupted
    assert len(run.feedback) + len(run.heartbeats) + bad >= sent - 2


def test_rudder_stuck_and_prop_dead_make_feedback_disagree() -> None:
    """Stuck rudder stays put (RUDDER_STALL after a while); a dead motor's n runs down to 0."""

    def setup(b: Stm32BoardSim) -> None:
        b.rudder_stuck(math.radians(5.0), 10.0, at_s=0.0)
        b.prop_dead(10.0, at_s=0.0)
        b.port.n_rps = 1.0

    run = _drive(_armed(1.5, -20.0), 14.0, setup=setup)
    fb = run.at(6.0)
    assert math.degrees(fb.rudder_rad) == pytest.approx(5.0, abs=1e-6)
    assert fb.n_rps == pytest.approx(0.0, abs=1e-6)
    assert fb.faults & ActuatorFault.RUDDER_STALL
    assert math.degrees(run.at(13.9).rudder_rad) == pytest.approx(-20.0, abs=0.01)  # freed
    assert run.at(13.9).n_rps == pytest.approx(1.5, abs=0.01)
    assert not run.at(13.9).faults & ActuatorFault.RUDDER_STALL


def test_fault_bits_and_estop() -> None:
    """set_fault_bits is reported; ESTOP also holds the outputs safe while armed."""
    bits = ActuatorFault.ESTOP | ActuatorFault.UNDERVOLTAGE
    run = _drive(_armed(1.0, 10.0), 6.0, hooks={3.0: lambda b: b.set_fault_bits(bits)})
    assert run.at(2.9).faults == ActuatorFault(0)
    assert run.at(5.9).faults == bits
    assert run.at(5.9).rudder_rad == pytest.approx(0.0, abs=1e-6)


def test_corrupt_input_raises_rx_errors_for_a_second() -> None:
    """A corrupt SETPOINT is dropped, not obeyed, and RX_ERRORS shows for about a second."""

    async def main() -> tuple[ActuatorFeedback, ActuatorFeedback, int]:
        port = Port()
        board = Stm32BoardSim(port, VESSEL, np.random.default_rng(2), clock=SimClock())
        frame = bytearray(Stm32Encoder().setpoint(ActuatorSetpoint(0.0, 1.0, 0.1, True)))
        frame[3] ^= 0x40
        board.on_bytes(bytes(frame), 0.2)
        return board.feedback(0.3), board.feedback(1.5), board.setpoints_received

    during, after, received = run_virtual(main())
    assert during.faults & ActuatorFault.RX_ERRORS
    assert not after.faults & ActuatorFault.RX_ERRORS
    assert received == 0
