"""The daemon: every long-lived task in one TaskGroup, around the synchronous core.

Tasks: one reconnecting link per device (bow GNSS, stern GNSS, the STM32 board, the target
source), the setpoint pump (board rate), the control loop (T_c), the ground-station link,
and the status file the container's health check reads. A task that dies takes the daemon
to a safe state (HOLD setpoint, propeller stopped, rudder centred) and is reported; SIGINT
or SIGTERM does the same and exits 0.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import gc
import json
import math
import os
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from autopilot import eventlog
from autopilot.config import Config, ConfigError, config_warnings, load_config, param_defaults
from autopilot.gcs.link import GcsLink
from autopilot.params import ParamStore
from autopilot.sdnotify import Notifier
from autopilot.vehicle import VehicleCore
from drivers.gnss import GnssDecoder
from drivers.messages import ActuatorFeedback
from drivers.stm32 import Stm32Decoder, Stm32Encoder
from drivers.targets import TargetDecoder
from drivers.transport import MemoryHub, ReconnectingLink
from mpc.vessel import load_vessel

STATUS_FILE = "status.json"
LINK_IDLE_PERIODS = 4.0
"""A device link is deemed dead after this many of its device's report intervals of silence
(three lost reports in a row are tolerated) ..."""
LINK_IDLE_MIN_S = 5.0
"""... and never sooner than this (fast devices: GNSS at 5-10 Hz, the board at 20 Hz)."""


def link_idle_timeout_s(period_s: float) -> float:
    """The idle timeout of a link whose device reports every ``period_s``."""
    return max(LINK_IDLE_MIN_S, LINK_IDLE_PERIODS * period_s)


READY_WAIT_S = 10.0
"""Longest wait for every device link before READY=1 (a missing device is then a failsafe)."""


def limit_blas_threads() -> int:
    """One thread for every BLAS and OpenMP pool loaded in this process; the most left.

    The controller's QPs are tiny: a second BLAS thread only spins (an idle OpenBLAS worker
    burned 68 % of a core under clarabel), and the boat's computer has few cores. Pools are
    limited as loaded, so this runs once the controller and its solver are imported.
    """
    from threadpoolctl import threadpool_info, threadpool_limits

    threadpool_limits(limits=1)
    return max((int(p["num_threads"]) for p in threadpool_info()), default=1)


def freeze_startup_heap() -> int:
    """Move every object alive into the garbage collector's permanent generation
    (``gc.freeze``); return how many it holds. For a process that runs one daemon.

    What is alive once the daemon is built is mostly the imported libraries' heap (numpy,
    scipy, numba, pymavlink: 90 000-140 000 objects), alive as long as the process. Left in
    the collected generations, every full collection walks it, a pause of 80-90 ms on the
    project's 2-core box inside the 1 Hz loop, and the interpreter walks it once more at
    exit (0.2 s of a 600 s `autopilot sim`). Frozen, collections see only what the running daemon
    allocates; what becomes garbage later is collected as before. What is frozen stays for
    the process's lifetime, garbage among it included, so only a process's entry point
    calls this, once, when its daemon is built (`autopilot run` and `autopilot sim` started
    as the process's command): not a library user, who may build many (tests, an in-process
    `autopilot.cli.main([...])`). No collection is made first: at that point one finds about
    a dozen unreachable objects and costs 30-90 ms (measured).
    """
    gc.freeze()
    return gc.get_freeze_count()


class Daemon:
    """The autopilot process: config → core, links, ground stations, and their tasks."""

    def __init__(self, cfg: Config, *, hub: MemoryHub | None = None,
                 log_dir: Path | None = None, console_log: bool = True,
                 wall_clock: Callable[[], float] = time.time,
                 gcs_endpoints: list[str] | None = None,
                 origin: tuple[float, float, float] | None = None,
                 notifier: Notifier | None = None, log_format: str = "text") -> None:
        self.cfg = cfg
        self.notifier = notifier
        """systemd's notification socket (READY, WATCHDOG, STATUS); None outside systemd."""
        self._log_format = log_format
        self.hub = hub
        self.log_dir = log_dir if log_dir is not None else cfg.resolve(cfg.logging.dir)
        self._console_log = console_log
        self._wall_clock = wall_clock
        self.vessel = load_vessel(cfg.vessel_ref())
        self.params = ParamStore(defaults=param_defaults(cfg), path=cfg.params_file)
        self.gcs: GcsLink | None = None
        self.core = VehicleCore(cfg, self.vessel, self.params, announce=self._announce,
                                origin=origin)
        self.blas_threads = limit_blas_threads()
        self._gcs_endpoints = gcs_endpoints if gcs_endpoints is not None else cfg.gcs.endpoints
        self.links: dict[str, ReconnectingLink] = {}
        self.decoders: dict[str, Any] = {}
        self._encoder = Stm32Encoder()
        self._stop = asyncio.Event()
        self.log = eventlog.get_logger("daemon")
        self.started = False
        self._logging_said = ""
        self.core.logging_problem = self.logging_problem

    # ---- wiring --------------------------------------------------------------------------
    def _announce(self, severity: int, text: str) -> None:
        if self.gcs is not None:
            self.gcs.send_statustext(severity, text)

    def logging_problem(self) -> str:
        """What is wrong with the event log or the tlog ("" while both are written)."""
        tlog = self.gcs.tlog if self.gcs is not None else None
        return "; ".join(p for p in (eventlog.problem(), tlog.problem if tlog else "") if p)

    def _check_logging(self) -> None:
        """Retry the event log; announce a new event-log problem once, and its end.

        The tlog's own problem is announced by the link as it happens.
        """
        eventlog.retry()
        problem = eventlog.problem()
        if problem and not self._logging_said:
            self.log.error("logging_degraded", problem=problem)
            self._announce(4, f"Logging degraded: {problem}")  # MAV_SEVERITY_WARNING
        elif not problem and self._logging_said:
            self.log.info("logging_restored", was=self._logging_said)
        self._logging_said = problem

    def _make_links(self) -> None:
        """One reconnecting link per configured device; a missing URL is reported once."""
        cfg = self.cfg
        for name, rx in (("bow", cfg.gnss.bow), ("stern", cfg.gnss.stern)):
            if not rx.url:
                self.log.warning("device_not_configured", device=f"gnss_{name}")
                continue
            dec = GnssDecoder(name)
            self.decoders[f"gnss_{name}"] = dec
            self.links[f"gnss_{name}"] = self._link(rx.url, f"gnss_{name}",
                                                    self._on_gnss_bytes(dec), 1.0 / rx.rate_hz)
        if cfg.actuators.url:
            dec_b = Stm32Decoder()
            self.decoders["stm32"] = dec_b
            self.links["stm32"] = self._link(cfg.actuators.url, "stm32",
                                             self._on_board_bytes(dec_b),
                                             1.0 / cfg.actuators.setpoint_rate_hz)
        else:
            self.log.warning("device_not_configured", device="stm32")
        if cfg.target.source in ("ais", "radar") and cfg.target.url:
            dec_t = TargetDecoder(cfg.target.source)
            self.decoders["target"] = dec_t
            self.links["target"] = self._link(cfg.target.url, "target",
                                              self._on_target_bytes(dec_t),
                                              self.core.tracker.period_s)
        elif cfg.target.source == "mavlink" and cfg.target.url:
            # A dedicated MAVLink link from the target (its own radio); without a URL the
            # target's GLOBAL_POSITION_INT / FOLLOW_TARGET come over the ground-station links.
            self.links["target"] = self._link(cfg.target.url, "target",
                                              self._on_mavlink_target_bytes(),
                                              self.core.tracker.period_s)

    def _link(self, url: str, name: str, on_data: Callable[[bytes, float], None],
              period_s: float) -> ReconnectingLink:
        """A reconnecting link, deemed dead after `link_idle_timeout_s` of its device's period."""
        def on_state(up: bool) -> None:
            self.log.info("device_link", device=name, connected=up)
            if self.notifier is not None and self.started:
                self.notifier.status(self._links_status())

        return ReconnectingLink(url, on_data, name=name, hub=self.hub, on_state=on_state,
                                idle_timeout_s=link_idle_timeout_s(period_s))

    def _on_gnss_bytes(self, dec: GnssDecoder) -> Callable[[bytes, float], None]:
        def feed(data: bytes, t: float) -> None:
            for msg in dec.feed(data, t):
                self.core.on_gnss(msg)

        return feed

    def _on_board_bytes(self, dec: Stm32Decoder) -> Callable[[bytes, float], None]:
        def feed(data: bytes, t: float) -> None:
            for msg in dec.feed(data, t):
                if isinstance(msg, ActuatorFeedback):
                    self.core.on_actuator_feedback(msg)

        return feed

    def _on_target_bytes(self, dec: TargetDecoder) -> Callable[[bytes, float], None]:
        def feed(data: bytes, t: float) -> None:
            for obs in dec.feed(data, t):
                self.core.on_target_observation(obs)

        return feed

    def _on_mavlink_target_bytes(self) -> Callable[[bytes, float], None]:
        from pymavlink.dialects.v20 import common as mavlink2

        from drivers.mavlink_target import MavlinkTargetDecoder

        mav = mavlink2.MAVLink(None)
        mav.robust_parsing = True
        dec = MavlinkTargetDecoder()
        self.decoders["target"] = dec
        wanted = {mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                  mavlink2.MAVLINK_MSG_ID_FOLLOW_TARGET}

        def feed(data: bytes, t: float) -> None:
            try:
                msgs = mav.parse_buffer(data) or []
            except Exception:  # pymavlink raises on some malformed input; count and drop
                dec.bad_frames += 1
                return
            for msg in msgs:
                if msg.get_msgId() in wanted:
                    for obs in dec.decode(msg, t):
                        self.core.on_target_observation(obs)

        return feed

    # ---- periodic tasks ---------------------------------------------------------------------
    async def _control_loop(self) -> None:
        """The T_c loop on the event loop's clock (no drift: absolute deadlines)."""
        loop = asyncio.get_running_loop()
        period = self.cfg.control.period_s
        next_t = loop.time()
        while True:
            self.core.control_step(loop.time())
            if self.notifier is not None:  # a hung step stops the pets: systemd restarts us
                self.notifier.watchdog()
            next_t += period
            await asyncio.sleep(max(0.0, next_t - loop.time()))

    async def _setpoint_pump(self) -> None:
        """Setpoints to the board at its own rate, slewed within the rate limits."""
        loop = asyncio.get_running_loop()
        period = 1.0 / self.cfg.actuators.setpoint_rate_hz
        next_t = loop.time()
        link = self.links.get("stm32")
        while True:
            sp = self.core.setpoint(loop.time())
            if link is not None:
                await link.write(self._encoder.setpoint(sp))
            next_t += period
            await asyncio.sleep(max(0.0, next_t - loop.time()))

    async def _status_loop(self) -> None:
        """Write the status file about once a wall-clock second for the health check.

        It is a liveness signal for the container's HEALTHCHECK, so it is paced by real
        elapsed time (time.monotonic, measurement only): on a virtual-time loop it would
        otherwise be fsynced at every simulated second.
        """
        loop = asyncio.get_running_loop()
        path = self.log_dir / STATUS_FILE
        last_write = -math.inf
        while True:
            await asyncio.sleep(1.0)
            self._check_logging()
            if time.monotonic() - last_write < 1.0:
                continue
            last_write = time.monotonic()
            report = self.core.last_report
            status = {
                "wall_time": self._wall_clock(),
                "loop_time": loop.time(),
                "mode": self.core.mode.name,
                "armed": self.core.armed,
                "failsafes": list(report.failsafes) if report else [],
                "links": {n: link.connected for n, link in self.links.items()},
                "prearm": self.core.prearm_failures(),
                "blas_threads": self.blas_threads,
                "logging": self.logging_problem() or "ok",
            }
            with contextlib.suppress(OSError):
                replace_file(path, json.dumps(status).encode())

    # ---- lifetime -----------------------------------------------------------------------------
    def request_stop(self) -> None:
        """Ask the daemon to shut down (what SIGINT/SIGTERM do)."""
        self._stop.set()

    async def run(self, *, install_signals: bool = True) -> int:
        """Run every task until stopped; always end in the safe state."""
        loop = asyncio.get_running_loop()
        eventlog.configure(self.log_dir, self.cfg.logging.level, self.cfg.logging.rotate_mb,
                           self.cfg.logging.keep, console=self._console_log, clock=loop.time,
                           console_format=self._log_format)
        if install_signals:
            for sig in (signal.SIGINT, signal.SIGTERM):
                with contextlib.suppress(NotImplementedError, RuntimeError):
                    loop.add_signal_handler(sig, self.request_stop)
        for problem in self.params.load_problems:
            self.log.warning("params_file_problem", problem=problem)
        self._make_links()
        self.blas_threads = limit_blas_threads()  # pools a link's import may have loaded
        tlog = None
        if self.cfg.gcs.tlog:
            stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(self._wall_clock()))
            tlog = self.log_dir / f"autopilot-{stamp}.tlog"
        key = self.cfg.resolve(self.cfg.gcs.signing_key_file) if self.cfg.gcs.signing_key_file \
            else None
        self.gcs = GcsLink(self.core, self.params, self._gcs_endpoints,
                           component_id=self.cfg.vehicle.component_id, signing_key_path=key,
                           signing_timestamp_path=(self.cfg.base_dir / "signing.timestamp")
                           if key else None, tlog_path=tlog, wall_clock=self._wall_clock)
        missing = [n for n in ("gnss_bow", "gnss_stern", "stm32") if n not in self.links]
        self.log.info("daemon_start", vessel=self.vessel.name, mode=self.core.mode.name,
                      armed=False, devices=sorted(self.links), not_configured=missing)
        self.started = True
        rc = 0
        try:
            async with asyncio.TaskGroup() as tg:
                for name, link in self.links.items():
                    tg.create_task(link.run(), name=f"link-{name}")
                tg.create_task(self._control_loop(), name="control")
                tg.create_task(self._setpoint_pump(), name="setpoints")
                tg.create_task(self._status_loop(), name="status")
                tg.create_task(self.gcs.run(), name="gcs")
                tg.create_task(self._wait_stop(), name="stop")
                if self.notifier is not None:
                    tg.create_task(self._notify_ready(), name="ready")
        except* _Stopped:
            self.log.info("daemon_stop", reason="signal or request")
        except* Exception as group:
            rc = 1
            for exc in group.exceptions:
                self.log.error("task_died", error=f"{type(exc).__name__}: {exc}")
        finally:
            if self.notifier is not None:
                self.notifier.stopping()
            await self._safe_state()
        return rc

    async def _notify_ready(self) -> None:
        """READY=1 once the ground-station endpoints are open and every device link is up.

        A device still down after READY_WAIT_S does not fail the start: the daemon runs,
        holds and reports it (failsafe, STATUS line), as it does when one drops later.
        """
        if self.notifier is None or self.gcs is None:
            return
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(READY_WAIT_S):
                await asyncio.gather(*(link.wait_connected() for link in self.links.values()))
        while len(self.gcs.endpoints) < len(self.gcs.specs):
            await asyncio.sleep(0.05)
        usec = self.notifier.watchdog_usec
        if usec is not None and 2.0 * self.cfg.control.period_s > usec / 1e6:
            self.log.warning("watchdog_too_short", watchdog_s=usec / 1e6,
                             control_period_s=self.cfg.control.period_s)
        self.notifier.ready(self._links_status())
        self.log.info("ready", links={n: link.connected for n, link in self.links.items()})

    def _links_status(self) -> str:
        """The STATUS= line: which device links are up and which are down."""
        up = sorted(n for n, link in self.links.items() if link.connected)
        down = sorted(n for n, link in self.links.items() if not link.connected)
        return (f"links up: {', '.join(up) or 'none'}"
                + (f"; down: {', '.join(down)}" if down else ""))

    async def _wait_stop(self) -> None:
        await self._stop.wait()
        raise _Stopped

    async def _safe_state(self) -> None:
        """HOLD setpoint to the board (a few times, in case one is lost), logs flushed."""
        loop = asyncio.get_running_loop()
        self.core.request_arm(False, force=True)
        link = self.links.get("stm32")
        frame = self._encoder.setpoint(self.core.safe_setpoint(loop.time()))
        if link is not None and link.connected:
            for _ in range(3):
                with contextlib.suppress(Exception):
                    await link.write(frame)
        if not self.params.integrity_problem:  # never bless values a corrupt file left
            with contextlib.suppress(OSError):
                self.params.save(self.cfg.params_file)
        self.log.info("safe_state", n_rps=0.0, rudder_rad=0.0, armed=False)
        eventlog.close()


class _Stopped(Exception):
    """Raised inside the TaskGroup to end it cleanly on a stop request."""


# ---- the `autopilot run` command ------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `autopilot run`."""
    parser.add_argument("--config", default="config.toml", help="config file (config.toml)")
    parser.add_argument("--log-dir", default=None, help="override [logging] dir")
    parser.add_argument("--log-format", choices=("text", "json"),
                        default="json" if os.environ.get("JOURNAL_STREAM") else "text",
                        help="console log: readable text on stderr, or JSON lines on stdout "
                             "(the default under systemd, for journald)")


def main(args: argparse.Namespace) -> int:
    """`autopilot run`: validate the config, then run the daemon until SIGINT/SIGTERM."""
    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        for line in exc.problems:
            print(f"{args.config}: {line}" if not line.startswith(str(args.config)) else line,
                  file=sys.stderr)
        return 2
    for line in config_warnings(cfg):
        print(f"{args.config}: warning: {line}", file=sys.stderr)
    log_dir = Path(args.log_dir) if args.log_dir else None
    notifier = Notifier.from_env()
    daemon = Daemon(cfg, log_dir=log_dir, notifier=notifier, log_format=args.log_format)
    if getattr(args, "process_entry", False):
        freeze_startup_heap()
    try:
        return asyncio.run(daemon.run())
    finally:
        if notifier is not None:
            notifier.close()


def replace_file(path: Path, data: bytes) -> None:
    """Replace ``path`` atomically (temporary file, rename) without fsync.

    For the status file: a reader never sees half of it, and after a power cut it is
    rewritten within a second, so flushing it to the medium each second would only wear the
    boat's SD card (and cost ~10 ms a write). Parameters and keys use atomic_write, which
    fsyncs.
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def health_main(args: argparse.Namespace) -> int:
    """`autopilot health`: exit 0 while the daemon's status file is fresh."""
    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        print(exc.problems[0], file=sys.stderr)
        return 2
    path = cfg.resolve(cfg.logging.dir) / STATUS_FILE
    try:
        status = json.loads(path.read_text())
    except (OSError, ValueError):
        print(f"unhealthy: no status file at {path}", file=sys.stderr)
        return 1
    age = time.time() - float(status.get("wall_time", 0.0))
    if age > args.max_age:
        print(f"unhealthy: status is {age:.1f} s old", file=sys.stderr)
        return 1
    print(f"healthy: mode {status.get('mode')}, armed {status.get('armed')}, "
          f"failsafes {status.get('failsafes')}")
    return 0


if os.name != "posix":  # pragma: no cover - the boat's computer runs Linux
    raise ImportError("the daemon needs a POSIX system")
