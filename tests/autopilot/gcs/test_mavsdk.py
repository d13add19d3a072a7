"""MAVSDK (PyPI `mavsdk`, the native 4.x library) against the link: telemetry, params, arm."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Awaitable
from typing import Any, TypeVar

import pytest

from tests.helpers.gcs import LinkThread
from tests.helpers.paths import free_udp_port

mavsdk = pytest.importorskip("mavsdk.asyncio", reason="MAVSDK not installed (pip install mavsdk)")
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.follow_me import FollowMeAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync  # noqa: E402

T = TypeVar("T")
TIMEOUT_S = 15.0


async def _within(aw: Awaitable[T]) -> T:
    return await asyncio.wait_for(aw, TIMEOUT_S)


async def _first(gen: AsyncIterator[T]) -> T:
    """The first item an async subscription yields (within the timeout)."""
    async def take() -> T:
        async for item in gen:
            return item
        raise AssertionError("subscription ended")
    return await _within(take())


async def _until(gen: AsyncIterator[Any], cond: Any) -> Any:
    """The first item of a subscription that satisfies `cond`."""
    async def take() -> Any:
        async for item in gen:
            if cond(item):
                return item
        raise AssertionError("subscription ended")
    return await _within(take())


async def test_mavsdk_reads_telemetry_and_parameters_and_arms() -> None:
    """MAVSDK finds the autopilot, reads position/GPS, all parameters (ints C-cast), arms."""
    port = free_udp_port()
    cfg = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    async with mavsdk.Mavsdk(cfg) as m:
        await m.add_any_connection(f"udpin://127.0.0.1:{port}")
        with LinkThread(endpoints=[f"udpout:127.0.0.1:{port}"]) as server:
            system = await _within(m.first_autopilot(timeout_s=TIMEOUT_S))
            assert system is not None
            tel = TelemetryAsync(system)
            pos = await _first(tel.subscribe_position())
            assert pos.latitude_deg == pytest.approx(63.44, abs=1e-6)
            gps = await _first(tel.subscribe_gps_info())
            assert gps.num_satellites == 17 and int(gps.fix_type) == 6  # RTK fixed

            par = ParamAsync(system)
            every = await _within(par.get_all_params())
            assert len(every.int_params) + len(every.float_params) == len(server.params)
            assert await _within(par.get_param_int("MPC_NP")) == 10
            assert await _within(par.get_param_int("FOLL_SYSID")) == 0
            await _within(par.set_param_float("TRK_D1", 450.0))
            assert server.call(lambda: server.params.get("TRK_D1")) == pytest.approx(450.0)
            await _within(par.set_param_int("MPC_NP", 12))
            assert server.call(lambda: server.params.get("MPC_NP")) == 12

            server.vehicle.has_fix = False
            with pytest.raises(Exception, match=r"(?i)denied|failed"):
                await _within(ActionAsync(system).arm())
            server.vehicle.has_fix = True
            await _within(ActionAsync(system).arm())
            assert await _until(tel.subscribe_armed(), bool)
            assert server.vehicle.armed

            texts = tel.subscribe_status_text()
            waiting = asyncio.ensure_future(_until(texts, lambda t: "Target lost" in t.text))
            await asyncio.sleep(0.5)
            server.call(lambda: server.link.send_statustext(4, "Target lost"))
            assert "Target lost" in (await waiting).text


async def test_mavsdk_reports_and_sets_rovers_modes() -> None:
    """MAVSDK reads Hold, FollowMe and Manual; hold() and FollowMe.start() set them; RTL is refused.

    MAVSDK maps an ArduPilot boat's custom modes with Rover's table
    (to_flight_mode_from_ardupilot_rover_mode) and sets a mode with MAV_CMD_DO_SET_MODE,
    param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = Rover's number.
    """
    port = free_udp_port()
    cfg = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    async with mavsdk.Mavsdk(cfg) as m:
        await m.add_any_connection(f"udpin://127.0.0.1:{port}")
        with LinkThread(endpoints=[f"udpout:127.0.0.1:{port}"]) as server:
            system = await _within(m.first_autopilot(timeout_s=TIMEOUT_S))
            assert system is not None
            tel = TelemetryAsync(system)
            modes = tel.subscribe_flight_mode()
            assert await _first(modes) == FlightMode.HOLD

            await _within(FollowMeAsync(system).start())
            assert server.vehicle.custom_mode == 6
            assert await _until(modes, lambda f: f != FlightMode.HOLD) == FlightMode.FOLLOW_ME

            await _within(ActionAsync(system).hold())
            assert server.vehicle.custom_mode == 4
            assert await _until(modes, lambda f: f != FlightMode.FOLLOW_ME) == FlightMode.HOLD

            server.call(lambda: server.vehicle.request_mode(0))  # e.g. the operator's wheel
            assert await _until(modes, lambda f: f != FlightMode.HOLD) == FlightMode.MANUAL

            with pytest.raises(Exception, match=r"(?i)denied|unsupported|failed"):
                await _within(ActionAsync(system).return_to_launch())  # no RTL on this boat
            assert server.vehicle.custom_mode == 0 and 11 not in server.vehicle.mode_requests
