"""`autopilot doctor`: what would stop the boat from working, one line per check.

Checks, for the user the service runs as (`autopilot` when that user exists):
config valid; each configured serial device present and readable and writable by that user
(mode bits of the node its symlinks resolve to); the user in `dialout`; the system clock
synchronised (the kernel's own flag, adjtimex(2), which NTP, chrony and a GNSS/PPS-disciplined
chrony all set); free space and write access where the logs go; the parameter file intact;
the configured QP solver installed and solving; the CPU frequency governor. The exit status
is 0 only when every check passes.
"""

from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import grp
import os
import pwd
import shutil
import stat
import tomllib
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from autopilot.config import Config, ConfigError, load_config

TIME_ERROR = 5
"""adjtimex(2) return value: the clock is not synchronised."""
STA_UNSYNC = 0x0040
"""timex.status bit: the clock is not synchronised."""
SERVICE_USER = "autopilot"


@dataclass(frozen=True)
class Check:
    """One check's outcome: its name, pass or fail, and what was found."""

    name: str
    ok: bool
    detail: str

    def line(self) -> str:
        """`PASS name: detail` or `FAIL name: detail`."""
        return f"{'PASS' if self.ok else 'FAIL'} {self.name}: {self.detail}"


# ---- where the facts come from ----------------------------------------------------------------
@dataclass(frozen=True)
class Timex:
    """What adjtimex(2) says about the system clock (errors in µs)."""

    state: int
    status: int
    maxerror_us: int
    esterror_us: int

    @property
    def synchronised(self) -> bool:
        """True if the kernel counts the clock as synchronised (what timedatectl shows)."""
        return self.state != TIME_ERROR and not self.status & STA_UNSYNC


class _Timeval(ctypes.Structure):
    _fields_ = (("tv_sec", ctypes.c_long), ("tv_usec", ctypes.c_long))


class _Timex(ctypes.Structure):
    """struct timex of <sys/timex.h> (Linux, glibc)."""

    _fields_ = (
        ("modes", ctypes.c_uint), ("offset", ctypes.c_long), ("freq", ctypes.c_long),
        ("maxerror", ctypes.c_long), ("esterror", ctypes.c_long), ("status", ctypes.c_int),
        ("constant", ctypes.c_long), ("precision", ctypes.c_long),
        ("tolerance", ctypes.c_long), ("time", _Timeval), ("tick", ctypes.c_long),
        ("ppsfreq", ctypes.c_long), ("jitter", ctypes.c_long), ("shift", ctypes.c_int),
        ("stabil", ctypes.c_long), ("jitcnt", ctypes.c_long), ("calcnt", ctypes.c_long),
        ("errcnt", ctypes.c_long), ("stbcnt", ctypes.c_long), ("tai", ctypes.c_int),
        ("_reserved", ctypes.c_int * 11),
    )


def read_timex() -> Timex:
    """The kernel's clock state (adjtimex with modes 0 only reads); OSError if it fails."""
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    tx = _Timex()
    state = libc.adjtimex(ctypes.byref(tx))
    if state < 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))
    return Timex(state, tx.status, tx.maxerror, tx.esterror)


def chrony_source(csv_line: str) -> str | None:
    """`source NAME, stratum N` from one line of `chronyc -c tracking` (None if not CSV).

    The fields are chrony's: reference id, reference name or address, stratum, ...; a
    GNSS-disciplined clock shows its refclock (PPS, GPS, NMEA) at stratum 1.
    """
    fields = csv_line.strip().split(",")
    if len(fields) < 3 or not fields[2].isdigit():
        return None
    return f"source {fields[1] or fields[0]}, stratum {fields[2]}"


def read_chrony() -> str | None:
    """chrony's current time source, if chronyc is installed and chronyd answers."""
    import subprocess

    exe = shutil.which("chronyc")
    if exe is None:
        return None
    try:
        done = subprocess.run([exe, "-n", "-c", "tracking"], capture_output=True, text=True,
                              timeout=3.0, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return chrony_source(done.stdout) if done.returncode == 0 else None


@dataclass(frozen=True)
class Accounts:
    """Users and groups: the system's databases, or a passwd and a group file."""

    users: dict[str, tuple[int, int]] = field(default_factory=dict)
    """name → (uid, primary gid); empty means the system's (pwd)."""
    groups: dict[str, tuple[int, list[str]]] = field(default_factory=dict)
    """name → (gid, members); empty means the system's (grp)."""

    @classmethod
    def from_files(cls, passwd: Path, group: Path) -> Accounts:
        """Accounts as a root folder's etc/passwd and etc/group list them."""
        users = {f[0]: (int(f[2]), int(f[3])) for f in
                 (line.split(":") for line in passwd.read_text().splitlines()) if len(f) >= 4}
        groups = {f[0]: (int(f[2]), [m for m in f[3].split(",") if m]) for f in
                  (line.split(":") for line in group.read_text().splitlines()) if len(f) >= 4}
        return cls(users, groups)

    def user(self, name: str) -> tuple[int, int] | None:
        """(uid, primary gid) of a user, or None."""
        if self.users:
            return self.users.get(name)
        try:
            pw = pwd.getpwnam(name)
        except KeyError:
            return None
        return pw.pw_uid, pw.pw_gid

    def gids(self, name: str) -> set[int]:
        """Every group id the user is in (primary and supplementary)."""
        ids = self.user(name)
        out = {ids[1]} if ids else set()
        table = self.groups or {g.gr_name: (g.gr_gid, list(g.gr_mem)) for g in grp.getgrall()}
        out |= {gid for gid, members in table.values() if name in members}
        return out

    def gid(self, group: str) -> int | None:
        """The id of a group by name, or None."""
        if self.groups:
            return self.groups[group][0] if group in self.groups else None
        try:
            return grp.getgrnam(group).gr_gid
        except KeyError:
            return None


@dataclass(frozen=True)
class System:
    """The machine the checks look at; a test gives its own where the kernel cannot be bent."""

    accounts: Accounts = field(default_factory=Accounts)
    timex: Callable[[], Timex] = read_timex
    clock_source: Callable[[], str | None] = read_chrony
    sysfs: Path = Path("/sys")


# ---- the checks -------------------------------------------------------------------------------
def _may(path: str, uid: int, gids: set[int], want: int) -> bool:
    """True if mode bits let (uid, gids) do `want` (R_OK | W_OK) on path; root always may."""
    if uid == 0:
        return True
    st = os.stat(path)
    bits = {os.R_OK: (stat.S_IRUSR, stat.S_IRGRP, stat.S_IROTH),
            os.W_OK: (stat.S_IWUSR, stat.S_IWGRP, stat.S_IWOTH),
            os.X_OK: (stat.S_IXUSR, stat.S_IXGRP, stat.S_IXOTH)}
    for flag, (u, g, o) in bits.items():
        if not want & flag:
            continue
        if st.st_uid == uid:
            ok = bool(st.st_mode & u)
        elif st.st_gid in gids:
            ok = bool(st.st_mode & g)
        else:
            ok = bool(st.st_mode & o)
        if not ok:
            return False
    return True


def _owner(path: str) -> str:
    st = os.stat(path)
    try:
        user = pwd.getpwuid(st.st_uid).pw_name
    except KeyError:
        user = str(st.st_uid)
    try:
        group = grp.getgrgid(st.st_gid).gr_name
    except KeyError:
        group = str(st.st_gid)
    return f"{stat.filemode(st.st_mode)} {user}:{group}"


def check_config(path: str) -> tuple[Config | None, Check]:
    """The config validates; if not, the checks after it use what of it can be read."""
    try:
        cfg = load_config(path)
    except ConfigError as exc:
        more = f" (and {len(exc.problems) - 1} more)" if len(exc.problems) > 1 else ""
        return _lenient(path), Check("config", False, exc.problems[0] + more)
    return cfg, Check("config", True, f"{cfg.source} is valid")


def _lenient(path: str) -> Config | None:
    """The config with its bad keys at their defaults (None if it is not TOML at all)."""
    from autopilot.config import build_section

    try:
        table = tomllib.loads(Path(path).read_text(encoding="utf-8"))
        cfg: Config = build_section(Config, table, "", [])
    except (OSError, ValueError, TypeError):
        return None
    return replace(cfg, source=Path(path).resolve())


def check_devices(cfg: Config, user: str, system: System) -> list[Check]:
    """Each configured serial device exists and the user may read and write it."""
    from autopilot.devices import configured_devices

    ids = system.accounts.user(user)
    out: list[Check] = []
    for d in configured_devices(cfg):
        name = f"device {d.name}"
        shown = d.path + (f" -> {d.real}" if d.real != d.path else "")
        if not d.present:
            out.append(Check(name, False, f"{shown} missing (plugged in? `autopilot devices`)"))
        elif ids is None:
            out.append(Check(name, False, f"{shown} present; no user {user} to check for"))
        elif not _may(d.real, ids[0], system.accounts.gids(user), os.R_OK | os.W_OK):
            out.append(Check(name, False, f"{shown} not readable and writable by {user} "
                                          f"({_owner(d.real)})"))
        else:
            out.append(Check(name, True, f"{shown} readable and writable by {user}"))
    return out


def check_dialout(user: str, system: System) -> Check:
    """The service user is in dialout, the group of serial ports."""
    if system.accounts.user(user) is None:
        return Check("dialout", False, f"no user {user} (`autopilot service install` makes it)")
    gid = system.accounts.gid("dialout")
    if gid is None:
        return Check("dialout", False, "no dialout group on this system")
    if gid not in system.accounts.gids(user):
        return Check("dialout", False, f"user {user} is not in dialout "
                                       f"(usermod --append --groups dialout {user})")
    return Check("dialout", True, f"user {user} is in dialout")


def check_clock(system: System) -> Check:
    """The system clock is synchronised (NTP, or chrony disciplined by GNSS/PPS)."""
    try:
        tx = system.timex()
    except OSError as exc:
        return Check("clock", False, f"cannot read the kernel clock state ({exc})")
    if not tx.synchronised:
        return Check("clock", False, "not synchronised: no NTP or GNSS time source has set it "
                                     "(chronyc tracking / timedatectl timesync-status)")
    source = system.clock_source()
    return Check("clock", True, f"synchronised (estimated error {tx.esterror_us / 1000:.1f} ms, "
                                f"maximum {tx.maxerror_us / 1000:.1f} ms"
                                f"{f'; chrony {source}' if source else ''})")


def check_log_space(cfg: Config, user: str, system: System, min_free_mb: float) -> Check:
    """Room for the logs (the event log's rotation, tlogs) and write access where they go."""
    log_dir = cfg.resolve(cfg.logging.dir)
    need_mb = max(min_free_mb, cfg.logging.rotate_mb * (cfg.logging.keep + 1))
    existing = log_dir
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    free_mb = shutil.disk_usage(existing).free / 1e6
    ids = system.accounts.user(user)
    writable = ids is not None and _may(str(existing), ids[0], system.accounts.gids(user),
                                        os.W_OK | os.X_OK)
    where = f"{log_dir}" + ("" if existing == log_dir else f" (to be made in {existing})")
    if not writable:
        return Check("logs", False, f"{where} not writable by {user} ({_owner(str(existing))})")
    if free_mb < need_mb:
        return Check("logs", False, f"{where}: {free_mb:.0f} MB free, {need_mb:.0f} MB needed")
    return Check("logs", True, f"{where}: {free_mb:.0f} MB free (≥ {need_mb:.0f} MB), "
                               f"writable by {user}")


def check_params(cfg: Config) -> Check:
    """The persisted parameter file loads whole: every entry known, in range, consistent."""
    from autopilot.config import param_defaults
    from autopilot.params import ParamStore

    path = cfg.params_file
    if not path.exists():
        return Check("params", True, f"{path}: none yet (every parameter at its default)")
    try:
        store = ParamStore(defaults=param_defaults(cfg), path=path, move_aside=False)
    except (ValueError, KeyError) as exc:
        return Check("params", False, f"{path}: {exc}")
    if store.integrity_problem:  # torn, not JSON or failing its checksum: the daemon won't arm
        return Check("params", False, f"{path}: {store.integrity_problem}")
    if store.load_problems:
        more = (f" (and {len(store.load_problems) - 1} more)"
                if len(store.load_problems) > 1 else "")
        return Check("params", False, store.load_problems[0] + more)
    changed = sum(store.get(s.name) != store.default(s.name) for s in store)
    return Check("params", True, f"{path}: intact, {changed} parameters set")


def check_solver(cfg: Config) -> Check:
    """The configured QP solver is installed and solves a QP with a known answer."""
    import numpy as np
    import qpsolvers

    name = cfg.control.solver
    if name not in qpsolvers.available_solvers:
        return Check("solver", False, f"{name} is not installed (installed: "
                                      f"{', '.join(sorted(qpsolvers.available_solvers))})")
    # min (x0-1)² + (x1-2)² on the box [0, 1.5]²: x = (1, 1.5).
    p, q = np.eye(2) * 2.0, np.array([-2.0, -4.0])
    try:
        with warnings.catch_warnings():  # e.g. clarabel's dense-to-sparse notice
            warnings.simplefilter("ignore")
            x = qpsolvers.solve_qp(p, q, lb=np.zeros(2), ub=np.full(2, 1.5), solver=name)
    except Exception as exc:  # a solver's own failure, whatever it raises
        return Check("solver", False, f"{name} failed on a test QP ({type(exc).__name__}: {exc})")
    if x is None or not np.allclose(x, [1.0, 1.5], atol=1e-4):
        return Check("solver", False, f"{name} gave {x} on a test QP, not [1, 1.5]")
    return Check("solver", True, f"{name} installed, solves a box-constrained QP")


def check_governor(system: System) -> Check:
    """Every CPU's frequency governor is `performance` (the control step's timing)."""
    cpus = sorted((system.sysfs / "devices/system/cpu").glob("cpu[0-9]*/cpufreq/scaling_governor"))
    if not cpus:
        return Check("cpu governor", True, "no frequency scaling (cpufreq) on this machine")
    found = {p.parent.parent.name: p.read_text().strip() for p in cpus}
    slow = {cpu: gov for cpu, gov in found.items() if gov != "performance"}
    if slow:
        shown = ", ".join(f"{cpu} {gov}" for cpu, gov in sorted(slow.items()))
        return Check("cpu governor", False, f"{shown}: the control step may run late "
                                            "(cpupower frequency-set -g performance)")
    return Check("cpu governor", True, f"performance on all {len(found)} CPUs")


def run_checks(config: str, user: str, system: System, min_free_mb: float) -> list[Check]:
    """Every check, in order."""
    cfg, first = check_config(config)
    checks = [first]
    if cfg is None:
        for name in ("devices", "logs", "params", "solver"):
            checks.append(Check(name, False, "not checked: the config cannot be read"))
    else:
        checks += check_devices(cfg, user, system)
    checks.append(check_dialout(user, system))
    checks.append(check_clock(system))
    if cfg is not None:
        checks += [check_log_space(cfg, user, system, min_free_mb), check_params(cfg),
                   check_solver(cfg)]
    checks.append(check_governor(system))
    return checks


# ---- the `autopilot doctor` command -----------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `autopilot doctor`."""
    parser.add_argument("--config", default=None,
                        help="config file (./config.toml, else /etc/autopilot/config.toml)")
    parser.add_argument("--user", default=None,
                        help=f"user the daemon runs as (default {SERVICE_USER} if it exists, "
                             "else you)")
    parser.add_argument("--min-free-mb", type=float, default=1000.0,
                        help="free space needed for the logs (default 1000 MB)")


def main(args: argparse.Namespace, system: System | None = None) -> int:
    """`autopilot doctor`: print one line per check; exit 0 only when all pass."""
    from autopilot import eventlog

    eventlog.configure(None, "error", console=False)  # the check lines say it; no log lines
    system = system or System()
    user = args.user
    if user is None:
        user = SERVICE_USER if system.accounts.user(SERVICE_USER) else pwd.getpwuid(
            os.geteuid()).pw_name
    from autopilot.service import default_config

    checks = run_checks(args.config or default_config(), user, system, args.min_free_mb)
    for c in checks:
        print(c.line())
    failed = sum(not c.ok for c in checks)
    print(f"doctor: {len(checks) - failed} of {len(checks)} checks pass")
    return 0 if failed == 0 else 1
