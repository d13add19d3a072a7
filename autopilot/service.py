"""`autopilot service`: install the daemon as a supervised systemd service on the boat's PC.

`autopilot service install` (as root) does, in order, and says each on one line:
1. the service user (default `autopilot`), a system user in the `dialout` group (serial ports);
2. /etc/autopilot (config folder, also where the parameter file persists), /var/lib/autopilot
   and /var/log/autopilot, owned by that user;
3. /etc/autopilot/config.toml from the packaged sample with the log folder set to
   /var/log/autopilot, unless a config is there already (it is then left alone);
4. /etc/systemd/system/autopilot.service from the packaged unit, running this interpreter;
5. `systemctl daemon-reload` and `systemctl enable` (and `--now` with --start).

`--root DIR` does all of it inside DIR instead of / (an image being built, or a test), with
useradd's own --root; systemctl is then not called.
"""

from __future__ import annotations

import argparse
import os
import pwd
import re
import shlex
import subprocess
import sys
from collections.abc import Callable, Sequence
from importlib import resources
from pathlib import Path
from string import Template

UNIT_NAME = "autopilot.service"
USER = "autopilot"
CONFIG = Path("/etc/autopilot/config.toml")
STATE_DIR = Path("/var/lib/autopilot")
LOG_DIR = Path("/var/log/autopilot")
UNIT_DIR = Path("/etc/systemd/system")

Runner = Callable[[Sequence[str]], subprocess.CompletedProcess[str]]


class InstallError(RuntimeError):
    """A step of the installation that failed; the message is one line naming it."""


def default_config() -> str:
    """./config.toml if there is one, else the installed service's /etc/autopilot/config.toml."""
    return "config.toml" if Path("config.toml").exists() or not CONFIG.exists() else str(CONFIG)


def packaged_unit() -> str:
    """The unit template shipped in the package (autopilot/systemd/autopilot.service)."""
    return resources.files("autopilot").joinpath("systemd", UNIT_NAME).read_text("utf-8")


def packaged_config() -> str:
    """The sample config shipped in the package (the source tree's config.toml)."""
    return resources.files("autopilot").joinpath("systemd", "config.toml").read_text("utf-8")


def render_unit(python: str = sys.executable, config: Path = CONFIG, user: str = USER) -> str:
    """The unit with the interpreter, the config and the user filled in."""
    for name, value in (("python", python), ("config", str(config)), ("user", user)):
        if not value or any(c.isspace() for c in value) or "$" in value or "%" in value:
            raise InstallError(f"service unit: {name} {value!r} must be non-empty, "
                               "without spaces, '$' or '%'")
    if not Path(python).is_absolute() or not config.is_absolute():
        raise InstallError("service unit: the interpreter and the config need absolute paths")
    return Template(packaged_unit()).substitute(
        python=python, config=config, user=user, config_dir=config.parent)


def boat_config(log_dir: Path = LOG_DIR) -> str:
    """The packaged sample config with its event log in `log_dir`."""
    text, n = re.subn(r'(?m)^dir = "logs"', f'dir = "{log_dir}"', packaged_config())
    if n != 1:
        raise InstallError("sample config: no [logging] dir = \"logs\" line to set")
    return text


def _run(cmd: Sequence[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(list(cmd), capture_output=True, text=True, check=False)


def _lookup(root: Path, user: str) -> tuple[int, int] | None:
    """(uid, gid) of `user` in root's passwd database, or None if there is no such user."""
    if root == Path("/"):
        try:
            pw = pwd.getpwnam(user)
        except KeyError:
            return None
        return pw.pw_uid, pw.pw_gid
    try:
        lines = (root / "etc/passwd").read_text().splitlines()
    except FileNotFoundError:
        return None
    for line in lines:
        fields = line.split(":")
        if len(fields) >= 4 and fields[0] == user:
            return int(fields[2]), int(fields[3])
    return None


def install(root: Path = Path("/"), *, user: str = USER, python: str = sys.executable,
            start: bool = False, run: Runner = _run,
            say: Callable[[str], None] = print) -> None:
    """Install the service under `root` (see the module docstring); raise InstallError."""
    staged = root != Path("/")
    if not staged and os.geteuid() != 0:
        raise InstallError("autopilot service install: must run as root (sudo)")
    for path in (Path(python), Path(python).resolve()):  # a venv's python links to its base
        if path.is_relative_to("/root") or path.is_relative_to("/home"):
            raise InstallError(f"service unit: {path} is in a home folder, which the service "
                               "cannot see (ProtectHome=yes); install autopilot with a Python "
                               "under /usr or /opt")

    def check(cmd: list[str], what: str) -> None:
        done = run(cmd)
        if done.returncode != 0:
            why = (done.stderr or done.stdout).strip().splitlines()
            raise InstallError(f"{what}: {shlex.join(cmd)} failed "
                               f"({why[-1] if why else f'exit {done.returncode}'})")

    at_root = ["--root", str(root)] if staged else []
    if _lookup(root, user) is None:
        check(["useradd", *at_root, "--system", "--user-group", "--groups", "dialout",
               "--home-dir", str(STATE_DIR), "--no-create-home",
               "--shell", "/usr/sbin/nologin", user], "service user")
        say(f"user {user}: created (system user, groups dialout)")
    else:
        check(["usermod", *at_root, "--append", "--groups", "dialout", user], "service user")
        say(f"user {user}: exists, in dialout")
    ids = _lookup(root, user)
    if ids is None:
        raise InstallError(f"service user: {user} not found after useradd")
    uid, gid = ids

    def folder(path: Path, mode: int, owner: tuple[int, int]) -> Path:
        target = root / path.relative_to("/")
        target.mkdir(parents=True, exist_ok=True)
        os.chown(target, *owner)
        os.chmod(target, mode)
        say(f"folder {path}: mode {mode:o}, owner {owner[0]}:{owner[1]}")
        return target

    # The config folder: root owns it, the service's group may write (parameter file).
    conf_dir = folder(CONFIG.parent, 0o2770, (0, gid))
    folder(STATE_DIR, 0o750, (uid, gid))
    folder(LOG_DIR, 0o750, (uid, gid))

    conf = conf_dir / CONFIG.name
    if conf.exists():
        say(f"config {CONFIG}: kept as it is")
    else:
        conf.write_text(boat_config(), encoding="utf-8")
        os.chown(conf, 0, gid)
        os.chmod(conf, 0o640)
        say(f"config {CONFIG}: written from the sample; set the device names in it")

    unit_dir = root / UNIT_DIR.relative_to("/")
    unit_dir.mkdir(parents=True, exist_ok=True)
    unit = unit_dir / UNIT_NAME
    unit.write_text(render_unit(python, CONFIG, user), encoding="utf-8")
    os.chmod(unit, 0o644)
    say(f"unit {UNIT_DIR / UNIT_NAME}: written (ExecStart {python} -m autopilot run)")

    if staged or not Path("/run/systemd/system").is_dir():
        say("systemd: not running here; on the boat run "
            f"`systemctl daemon-reload && systemctl enable --now {UNIT_NAME}`")
        return
    check(["systemctl", "daemon-reload"], "systemd")
    check(["systemctl", "enable", *(["--now"] if start else []), UNIT_NAME], "systemd")
    say(f"systemd: {UNIT_NAME} enabled" + (" and started" if start else
                                            f"; start it with `systemctl start {UNIT_NAME}`"))


# ---- the `autopilot service` command --------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """`autopilot service install | unit`."""
    sub = parser.add_subparsers(dest="service_command", required=True, metavar="ACTION")
    inst = sub.add_parser("install", help="install and enable the systemd service (as root)")
    inst.add_argument("--user", default=USER, help=f"service user (default {USER})")
    inst.add_argument("--start", action="store_true", help="also start it now")
    inst.add_argument("--python", default=sys.executable,
                      help="interpreter autopilot is installed in (default: this one)")
    inst.add_argument("--root", type=Path, default=Path("/"),
                      help="install into this folder instead of / (image builds, tests)")
    inst.set_defaults(service_handler=_install_main)
    unit = sub.add_parser("unit", help="print the systemd unit for this installation")
    unit.add_argument("--user", default=USER)
    unit.add_argument("--config", type=Path, default=CONFIG)
    unit.add_argument("--python", default=sys.executable,
                      help="interpreter autopilot is installed in (default: this one)")
    unit.set_defaults(service_handler=_unit_main)


def main(args: argparse.Namespace) -> int:
    """`autopilot service ACTION`."""
    handler: Callable[[argparse.Namespace], int] = args.service_handler
    return handler(args)


def _install_main(args: argparse.Namespace) -> int:
    try:
        install(args.root.resolve(), user=args.user, python=args.python, start=args.start)
    except (InstallError, OSError) as exc:
        print(f"autopilot service install: {exc}" if isinstance(exc, OSError) else exc,
              file=sys.stderr)
        return 1
    return 0


def _unit_main(args: argparse.Namespace) -> int:
    try:
        sys.stdout.write(render_unit(args.python, args.config, args.user))
    except InstallError as exc:
        print(exc, file=sys.stderr)
        return 2
    return 0
