"""`autopilot service`: the packaged unit verifies, and install lays out a boat's computer.

install runs the real useradd/usermod with their own --root on a staging root (a passwd and
group file as Debian has them), so nothing on this machine is touched.
"""

from __future__ import annotations

import os
import re
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from autopilot.cli import main
from autopilot.config import load_config
from autopilot.service import InstallError, install, render_unit
from tests.helpers.paths import REPO

SYSTEMD_ANALYZE = shutil.which("systemd-analyze")
SYSTEM_PYTHON = "/usr/bin/python3"
"""An interpreter outside any home folder, as the boat's (the test venv's may be in /root)."""


def _unit_lines(text: str) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for line in text.splitlines():
        if "=" in line and not line.startswith("#"):
            key, value = line.split("=", 1)
            out.setdefault(key, []).append(value)
    return out


def _verify(path: Path) -> str:
    """systemd-analyze verify's complaints about the unit (empty when it is clean)."""
    assert SYSTEMD_ANALYZE is not None
    done = subprocess.run([SYSTEMD_ANALYZE, "verify", str(path)], capture_output=True,
                          text=True, check=False)
    return (done.stdout + done.stderr + ("" if done.returncode == 0 else f"exit {done.returncode}"))


def test_unit_is_notify_with_watchdog_restart_and_hardening() -> None:
    keys = _unit_lines(render_unit(sys.executable))
    assert keys["Type"] == ["notify"] and keys["WatchdogSec"] == ["10s"]
    assert keys["Restart"] == ["on-failure"]
    assert keys["ExecStart"] == [f"{sys.executable} -m autopilot run --config "
                                 "/etc/autopilot/config.toml --log-format json"]
    assert keys["User"] == ["autopilot"] and keys["SupplementaryGroups"] == ["dialout"]
    assert keys["NoNewPrivileges"] == ["yes"] and keys["ProtectSystem"] == ["strict"]
    assert keys["PrivateTmp"] == ["yes"]
    assert keys["StateDirectory"] == ["autopilot"] and keys["LogsDirectory"] == ["autopilot"]
    assert keys["ReadWritePaths"] == ["/etc/autopilot"]
    # The package is read-only under ProtectSystem=strict: numba caches where it may write.
    assert keys["CacheDirectory"] == ["autopilot"]
    assert "NUMBA_CACHE_DIR=%C/autopilot/numba" in keys["Environment"]
    assert "PrivateDevices" not in keys and "DeviceAllow" not in keys  # serial ports stay open


@pytest.mark.skipif(SYSTEMD_ANALYZE is None, reason="systemd-analyze not installed")
def test_systemd_analyze_verify_passes(tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    """What `autopilot service unit` prints verifies clean; a broken unit does not."""
    unit = tmp_path / "autopilot.service"
    assert main(["service", "unit"]) == 0
    unit.write_text(capsys.readouterr().out)
    assert unit.read_text() == render_unit(sys.executable)
    assert _verify(unit) == ""
    bad = tmp_path / "bad" / "autopilot.service"  # and it does find faults
    bad.parent.mkdir()
    bad.write_text(render_unit("/nonexistent/python3"))
    assert "not executable" in _verify(bad)


def test_unit_refuses_values_that_would_break_it() -> None:
    with pytest.raises(InstallError, match="user"):
        render_unit(sys.executable, user="two words")
    with pytest.raises(InstallError, match="absolute"):
        render_unit("python3")


def _staging_root(root: Path) -> Path:
    etc = root / "etc"
    etc.mkdir(parents=True)
    (etc / "passwd").write_text("root:x:0:0:root:/root:/bin/bash\n")
    (etc / "group").write_text("root:x:0:\ndialout:x:20:\n")
    (etc / "shadow").write_text("root:*:19000:0:99999:7:::\n")
    (etc / "gshadow").write_text("root:*::\ndialout:*::\n")
    for name in ("shadow", "gshadow"):
        (etc / name).chmod(0o640)
    return root


@pytest.mark.skipif(shutil.which("useradd") is None or os.geteuid() != 0
                    or not os.access(SYSTEM_PYTHON, os.X_OK),
                    reason="needs useradd, root (it chowns the folders) and /usr/bin/python3")
def test_install_lays_out_user_folders_config_and_unit(tmp_path: Path) -> None:
    root = _staging_root(tmp_path / "root")
    said: list[str] = []
    install(root, python=SYSTEM_PYTHON, say=said.append)

    passwd = (root / "etc/passwd").read_text().splitlines()
    entry = next(line.split(":") for line in passwd if line.startswith("autopilot:"))
    uid, gid = int(entry[2]), int(entry[3])
    assert uid < 1000 and entry[6] == "/usr/sbin/nologin"  # a system user that cannot log in
    dialout = next(line for line in (root / "etc/group").read_text().splitlines()
                   if line.startswith("dialout:"))
    assert dialout.split(":")[3].split(",") == ["autopilot"]

    for path, mode, owner in (("etc/autopilot", 0o2770, (0, gid)),
                              ("var/lib/autopilot", 0o750, (uid, gid)),
                              ("var/log/autopilot", 0o750, (uid, gid))):
        st = (root / path).stat()
        assert stat.S_IMODE(st.st_mode) == mode and (st.st_uid, st.st_gid) == owner, path

    conf = root / "etc/autopilot/config.toml"
    assert 'dir = "/var/log/autopilot"' in conf.read_text()
    cfg = load_config(conf)  # the sample, as installed, is a valid config
    assert cfg.resolve(cfg.logging.dir) == Path("/var/log/autopilot")

    unit = root / "etc/systemd/system/autopilot.service"
    assert unit.read_text() == render_unit(SYSTEM_PYTHON)
    if SYSTEMD_ANALYZE is not None:
        assert _verify(unit) == ""
    assert said[-1].startswith("systemd: not running here")

    # Again, after the integrator edited the config: it is kept, the user is reused.
    conf.write_text(conf.read_text().replace("system_id = 1 ", "system_id = 7 "))
    said.clear()
    install(root, python=SYSTEM_PYTHON, say=said.append)
    assert "system_id = 7 " in conf.read_text()
    assert "user autopilot: exists, in dialout" in said
    assert "config /etc/autopilot/config.toml: kept as it is" in said
    assert sum(line.startswith("autopilot:") for line in
               (root / "etc/passwd").read_text().splitlines()) == 1


def test_install_refuses_without_root_and_from_a_home_folder(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(os, "geteuid", lambda: 1000)
    with pytest.raises(InstallError, match="must run as root"):
        install(Path("/"), python=sys.executable, say=lambda _: None)
    monkeypatch.undo()
    with pytest.raises(InstallError, match="home folder"):
        install(tmp_path, python="/home/skipper/.local/bin/python3", say=lambda _: None)
    venv = tmp_path / "opt/venv/bin"  # a venv under /opt whose python is a pyenv one in /root
    venv.mkdir(parents=True)
    base = "/root/.pyenv/versions/3.11.7/bin/python3.11"
    (venv / "python").symlink_to(base)
    with pytest.raises(InstallError, match=re.escape(f"{base} is in a home folder")):
        install(tmp_path, python=str(venv / "python"), say=lambda _: None)


def test_service_install_command_reports_a_failed_step(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    """No passwd database in the root: useradd fails, one line names the step, exit 1."""
    if shutil.which("useradd") is None:
        pytest.skip("no useradd")
    assert main(["service", "install", "--root", str(tmp_path), "--python", SYSTEM_PYTHON]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("service user: useradd --root")


def test_compose_example_passes_the_configured_devices_and_host_network() -> None:
    """deploy/compose.yaml gives the container every serial device the sample config names."""
    from autopilot.devices import configured_devices
    from tests.helpers.paths import REPO

    text = (REPO / "deploy/compose.yaml").read_text()
    cfg = load_config(REPO / "config.toml")
    for d in configured_devices(cfg):
        assert f"      - {d.path}:{d.path}\n" in text, d.name
    assert "    network_mode: host\n" in text
    assert "/etc/autopilot\n" in text and "--log-format" in text


def test_compiled_prediction_caches_in_numba_cache_dir(tmp_path: Path) -> None:
    """With NUMBA_CACHE_DIR set (as the unit sets it), BOMPC's compiled prediction is cached
    there, so a daemon whose package folder is read-only still starts and restarts warm."""
    cache = tmp_path / "numba"
    code = ("from mpc.bompc import Bompc; from mpc.guidance import Zone; "
            "from mpc.vessel import load_vessel; "
            "Bompc(load_vessel('dtmb5415'), Zone(500.0, 300.0, 20.0))")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, check=False, cwd=REPO)
    assert done.returncode == 0, done.stderr
    assert any(p.suffix == ".nbi" for p in cache.rglob("*")), sorted(cache.rglob("*"))
