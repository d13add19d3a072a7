"""``sitl serve``: the simulator alone, as the boat's hardware on serial ptys, in real time.

Each device of the `World` gets a pty pair (``os.openpty()``): the simulator holds the
master, the daemon opens the slave through pyserial as it would a USB-serial adapter. A
stable symlink per device (``/tmp/bompc-sitl/gnss_bow`` → ``/dev/pts/N``, re-pointed when
the simulator restarts) lets a daemon config name fixed paths: the shipped
``sitl/configs/sim.toml`` does. The target is a pty too, whatever its source (AIS, radar, or
a MAVLink target's own radio); with ``--target-url udpout:HOST:PORT`` a MAVLink target's
GLOBAL_POSITION_INT goes over UDP to one of the daemon's ground-station endpoints instead.

On start it prints one ``NAME=PATH`` line per device (the pty slave, or the UDP URL) and
writes the same to ``--ptys-file`` (TOML, or JSON if the name ends in ``.json``). It stops
at the end of the scenario, on SIGTERM, SIGINT or SIGHUP, closing the ptys and removing its
links; the exit status is then 0. A simulator killed outright (SIGKILL) cannot: the next
start removes the links it left (`sweep_links`), before any daemon can follow one to a pty
number another program has since been given.

The daemon's config (``--config``, default the shipped sim.toml) is read for what the
simulator must match: the antenna offsets, each receiver's protocol, the heading source,
and the target's MMSI / system id. It is read as plain TOML (sitl does not import the
daemon), so keys it does not know are ignored here and checked by ``autopilot run``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import errno
import json
import math
import os
import signal
import stat
import sys
import tomllib
import tty
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from drivers.errors import TransportError
from drivers.transport import READ_SIZE, ByteStream, open_stream

__all__ = [
    "DEFAULT_LINK_DIR",
    "DEFAULT_PTYS_FILE",
    "DEFAULT_SCENARIO",
    "PtyStream",
    "ServeOptions",
    "configure",
    "open_pty",
    "options_from_config",
    "run",
    "serve",
]

DEFAULT_LINK_DIR = Path("/tmp/bompc-sitl")
DEFAULT_PTYS_FILE = Path("sitl-ptys.toml")
DEFAULT_SCENARIO = "paper-sine"
MAX_DURATION_S = 10_800.0
"""Longest run (3 h): the truth series is preallocated, one row per plant step."""
PEER_POLL_S = 0.05
"""How often (loop time) a pty without a reader is checked for one."""


# ---------------------------------------------------------------------------- ptys


class PtyStream(ByteStream):
    """The simulator's end (the master) of a pty pair; the daemon opens the slave.

    While no process has the slave open, reads wait and writes are dropped (as bytes on a
    serial line nobody listens to), so a daemon that connects late never reads stale data.
    """

    def __init__(self, name: str, master_fd: int, slave_path: str,
                 link_path: Path | None = None) -> None:
        """Wrap an open, non-blocking pty master."""
        self.name = name
        self.master_fd = master_fd
        self.slave_path = slave_path
        self.link_path = link_path
        self.peer_open = False
        """Whether a process has the slave open (seen by the last read attempt)."""
        self.dropped_bytes = 0
        self._closed = False
        self._waiter: asyncio.Future[None] | None = None

    async def _readable(self) -> None:
        """Wait until the master fd is readable (data, or EIO when the slave closes)."""
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[None] = loop.create_future()
        loop.add_reader(self.master_fd, lambda: None if fut.done() else fut.set_result(None))
        self._waiter = fut
        try:
            await fut
        finally:
            self._waiter = None
            if not self._closed:
                loop.remove_reader(self.master_fd)

    async def read(self) -> bytes:
        """Bytes the daemon wrote to the slave; b"" only once this end is closed."""
        while not self._closed:
            try:
                data = os.read(self.master_fd, READ_SIZE)
            except BlockingIOError:
                self.peer_open = True
                await self._readable()
                continue
            except OSError as exc:
                if exc.errno != errno.EIO:
                    raise TransportError(f"{self.name}: pty read failed: {exc}") from exc
                self.peer_open = False  # nobody has the slave open
                await asyncio.sleep(PEER_POLL_S)
                continue
            if data:
                self.peer_open = True
                return data
            await asyncio.sleep(PEER_POLL_S)
        return b""

    async def write(self, data: bytes) -> None:
        """Send to the slave if someone has it open; otherwise (or if it is full) drop."""
        if self._closed:
            raise TransportError(f"{self.name}: write on a closed pty")
        if not self.peer_open:
            self.dropped_bytes += len(data)
            return
        try:
            sent = os.write(self.master_fd, data)
        except BlockingIOError:
            sent = 0
        except OSError as exc:
            if exc.errno != errno.EIO:
                raise TransportError(f"{self.name}: pty write failed: {exc}") from exc
            self.peer_open, sent = False, 0
        self.dropped_bytes += len(data) - sent

    async def aclose(self) -> None:
        """Close the master (the slave sees a hang-up) and remove our symlink."""
        if self._closed:
            return
        self._closed = True
        if self._waiter is not None:  # a reader is parked on the fd: wake it (it sees EOF)
            asyncio.get_running_loop().remove_reader(self.master_fd)
            if not self._waiter.done():
                self._waiter.set_result(None)
        with contextlib.suppress(OSError):
            os.close(self.master_fd)
        if self.link_path is not None:
            with contextlib.suppress(OSError):
                if os.readlink(self.link_path) == self.slave_path:
                    self.link_path.unlink()


def sweep_links(link_dir: Path, names: tuple[str, ...]) -> list[Path]:
    """Remove the links a killed simulator left: dangling ones and its half-made ones.

    A `sitl serve` stopped by SIGKILL cannot remove its links; their ptys die with it, and a
    link to a dead pty would later point at whatever terminal reuses that number. Each start
    therefore removes, for every device name, a link whose target is gone or is no longer a
    character device, and any ``.NAME.PID`` temporary whose process is gone.
    """
    removed: list[Path] = []
    if not link_dir.is_dir():
        return removed
    for name in names:
        link = link_dir / name
        if link.is_symlink():
            try:
                alive = stat.S_ISCHR(link.stat().st_mode)
            except OSError:
                alive = False
            if not alive:
                with contextlib.suppress(OSError):
                    link.unlink()
                    removed.append(link)
        for tmp in link_dir.glob(f".{name}.*"):
            pid = tmp.name.rsplit(".", 1)[-1]
            if tmp.is_symlink() and pid.isdigit() and not Path(f"/proc/{pid}").exists():
                with contextlib.suppress(OSError):
                    tmp.unlink()
                    removed.append(tmp)
    return removed


def open_pty(name: str, link_dir: Path | None = None) -> PtyStream:
    """A raw pty pair for device ``name``; ``link_dir/name`` is (re-)pointed at its slave."""
    master, slave = os.openpty()
    try:
        tty.setraw(slave)
        slave_path = os.ttyname(slave)
    finally:
        os.close(slave)
    os.set_blocking(master, False)
    link = None
    if link_dir is not None:
        link_dir.mkdir(parents=True, exist_ok=True)
        link = link_dir / name
        tmp = link_dir / f".{name}.{os.getpid()}"
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        tmp.symlink_to(slave_path)
        os.replace(tmp, link)  # atomic re-point, as udev does for /dev/serial/by-id
    return PtyStream(name, master, slave_path, link)


# ---------------------------------------------------------------------------- options


@dataclass(frozen=True)
class ServeOptions:
    """What the simulator takes from the daemon's config."""

    antenna_bow_xy_m: tuple[float, float] = (0.8, 0.0)
    antenna_stern_xy_m: tuple[float, float] = (-0.8, 0.0)
    gnss_protocol: dict[str, str] = field(default_factory=lambda: {"bow": "nmea",
                                                                   "stern": "nmea"})
    heading_source: str = "baseline"
    target_source: str | None = None
    mmsi: int = 0
    follow_sysid: int = 0
    vessel: str | None = None


def default_config_path() -> Path:
    """The shipped daemon config for the simulator (sitl/configs/sim.toml)."""
    return Path(str(resources.files("sitl") / "configs" / "sim.toml"))


def options_from_config(path: Path) -> ServeOptions:
    """Read the keys the simulator must match from a daemon config file (plain TOML)."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"--config {path}: cannot read ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"--config {path}: not valid TOML ({exc})") from None
    gnss = data.get("gnss", {})
    rx = {k: gnss.get(k, {}) for k in ("bow", "stern")}
    default_x = {"bow": 0.8, "stern": -0.8}

    def xy(k: str) -> tuple[float, float]:
        return (float(rx[k].get("antenna_x_m", default_x[k])),
                float(rx[k].get("antenna_y_m", 0.0)))

    # The daemon's "auto" accepts either; the simulator then speaks the u-blox mix.
    protocol = {k: str(rx[k].get("protocol", "nmea")) for k in rx}
    target = data.get("target", {})
    return ServeOptions(
        antenna_bow_xy_m=xy("bow"), antenna_stern_xy_m=xy("stern"), gnss_protocol=protocol,
        heading_source=str(gnss.get("heading_source", "baseline")),
        target_source=target.get("source"), mmsi=int(target.get("mmsi", 0)),
        follow_sysid=int(target.get("follow_sysid", 0)),
        vessel=data.get("vehicle", {}).get("vessel"))


# ---------------------------------------------------------------------------- serving


def write_ptys_file(path: Path, endpoints: dict[str, str], links: dict[str, str]) -> None:
    """Write NAME = PATH for every device (TOML, or JSON for a .json name)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".json":
        text = json.dumps({**endpoints, "links": links}, indent=2) + "\n"
    else:
        lines = ["# sitl serve: device endpoints (pty slaves; UDP for a MAVLink target)"]
        lines += [f"{k} = {json.dumps(v)}" for k, v in endpoints.items()]
        lines += ["", "[links]  # stable names the daemon config can use"]
        lines += [f"{k} = {json.dumps(v)}" for k, v in links.items()]
        text = "\n".join(lines) + "\n"
    tmp = path.with_name(f".{path.name}.{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)  # a reader never sees half a file


async def serve(scenario: Any, options: ServeOptions, *, speed: float = 1.0,
                duration_s: float | None = None, link_dir: Path | None = DEFAULT_LINK_DIR,
                ptys_file: Path | None = DEFAULT_PTYS_FILE,
                target_url: str | None = None,
                announce: Callable[[str], None] = print) -> None:
    """Run the World on ptys (real time × ``speed``) until its end or cancellation."""
    from sitl.devices.target import DEFAULT_MMSI, DEFAULT_SYSTEM_ID
    from sitl.world import DEVICE_NAMES, World

    mavlink = scenario.target_source.kind == "mavlink"
    streams: dict[str, ByteStream] = {}
    endpoints: dict[str, str] = {}
    links: dict[str, str] = {}
    if link_dir is not None:
        sweep_links(link_dir, DEVICE_NAMES)
    try:
        for name in DEVICE_NAMES:
            if name == "target" and mavlink and target_url:
                streams[name] = await open_stream(target_url)
                endpoints[name] = target_url
                continue
            pty = open_pty(name, link_dir)
            streams[name] = pty
            endpoints[name] = pty.slave_path
            if pty.link_path is not None:
                links[name] = str(pty.link_path)

        async def accept(name: str) -> ByteStream:
            return streams[name]

        world = World(
            scenario, accept=accept, antenna_bow_xy_m=options.antenna_bow_xy_m,
            antenna_stern_xy_m=options.antenna_stern_xy_m,
            gnss_protocol=options.gnss_protocol, heading_source=options.heading_source,
            speed=speed, duration_s=duration_s, mmsi=options.mmsi or DEFAULT_MMSI,
            target_system_id=options.follow_sysid or DEFAULT_SYSTEM_ID)
        if ptys_file is not None:  # first, so whoever reads the lines finds the file
            write_ptys_file(ptys_file, endpoints, links)
        for name, where in endpoints.items():
            announce(f"{name}={where}")
        await world.run()
    finally:
        for stream in streams.values():
            await stream.aclose()


def _install_stop(task: asyncio.Task[Any]) -> None:
    """SIGTERM / SIGINT / SIGHUP cancel the serving task (a clean stop, exit status 0)."""
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, task.cancel)


async def _main(args: argparse.Namespace, scenario: Any, options: ServeOptions) -> bool:
    """Serve until the end or a signal; True if stopped by a signal."""
    task = asyncio.ensure_future(serve(
        scenario, options, speed=args.speed, duration_s=args.duration,
        link_dir=Path(args.link_dir) if args.link_dir else None,
        ptys_file=Path(args.ptys_file) if args.ptys_file else None,
        target_url=args.target_url,
        announce=lambda line: print(line, flush=True)))
    _install_stop(task)
    try:
        await task
    except asyncio.CancelledError:
        return True
    return False


def run(args: argparse.Namespace) -> int:
    """Execute ``sitl serve``; 0 when it ends or is stopped, 2 on bad input."""
    from sitl.scenario import ScenarioError, load_scenario

    try:
        if not (math.isfinite(args.speed) and args.speed > 0.0):
            raise ValueError(f"--speed: must be > 0, got {args.speed:g}")
        scenario = load_scenario(args.scenario)
        if args.duration is not None and not 0.0 < args.duration <= MAX_DURATION_S:
            raise ValueError(f"--duration: must be in (0, {MAX_DURATION_S:g}], "
                             f"got {args.duration:g}")
        config = Path(args.config) if args.config else default_config_path()
        options = options_from_config(config)
        if options.target_source and options.target_source != scenario.target_source.kind:
            print(f"sitl serve: warning: config target.source {options.target_source!r} but "
                  f"scenario {scenario.name!r} reports over {scenario.target_source.kind!r}",
                  file=sys.stderr)
        if options.vessel and options.vessel != scenario.vessel.controller:
            print(f"sitl serve: warning: config vehicle.vessel {options.vessel!r} but "
                  f"scenario {scenario.name!r} is for {scenario.vessel.controller!r}",
                  file=sys.stderr)
        stopped = asyncio.run(_main(args, scenario, options))
    except (ScenarioError, ValueError, OSError, TransportError) as exc:
        print(f"sitl serve: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    print("sitl serve: stopped" if stopped else "sitl serve: scenario finished",
          file=sys.stderr)
    return 0


def configure(p: argparse.ArgumentParser) -> None:
    """Add the ``serve`` options to a parser and set its handler."""
    p.add_argument("--config", default=None, metavar="PATH",
                   help="the daemon's config.toml to match (default: sitl/configs/sim.toml)")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO, metavar="NAME|PATH",
                   help=f"built-in scenario or scenario file (default: {DEFAULT_SCENARIO})")
    p.add_argument("--speed", type=float, default=1.0, metavar="X",
                   help="simulated seconds per wall second (default 1: real time)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S simulated seconds (default: the scenario's duration)")
    p.add_argument("--ptys-file", default=str(DEFAULT_PTYS_FILE), metavar="PATH",
                   help=f"write NAME = PATH per device here (default: {DEFAULT_PTYS_FILE}; "
                        "'.json' for JSON; '' for none)")
    p.add_argument("--link-dir", default=str(DEFAULT_LINK_DIR), metavar="DIR",
                   help=f"stable symlinks to the ptys (default: {DEFAULT_LINK_DIR}; '' none)")
    p.add_argument("--target-url", default=None, metavar="URL",
                   help="send a MAVLink target over this transport (e.g. udpout:127.0.0.1:"
                        "14551, a daemon GCS endpoint) instead of its pty")
    p.set_defaults(handler=run)
