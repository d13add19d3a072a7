"""Loss of everything: the action is a parameter (HOLD, or HOLD and disarm, config.toml's
default), and a killed simulator leaves no links to dead ptys behind for long."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from autopilot.config import load_config, param_defaults
from autopilot.modes import ModeNumber
from autopilot.params import ParamStore
from sitl.serve import open_pty, sweep_links
from tests.helpers.paths import BIN, REPO, free_udp_port
from tests.helpers.rig import Rig
from tests.helpers.serve import _config, _stop

HOLD = 4


def test_config_toml_default_is_hold_and_disarm() -> None:
    """The shipped config.toml says "hold_disarm"; the parameter's default follows it."""
    cfg = load_config(REPO / "config.toml")
    assert cfg.failsafe.actuator_action == "hold_disarm"
    assert ParamStore(defaults=param_defaults(cfg)).get("FS_ACT_ACT") == 1


@pytest.mark.parametrize(("action", "stays_armed"), [(1, False), (0, True)])
def test_everything_lost_holds_and_disarms_as_the_parameter_says(
        action: int, stays_armed: bool) -> None:
    """GNSS, target and board all silent while following: HOLD, and disarmed unless
    FS_ACT_ACT = 0."""
    rig = Rig()
    rig.params.set("FS_ACT_ACT", action)
    rig.engage()
    rig.inputs.update(gnss=False, target=False, board=False)
    rig.run(4.0)
    assert rig.core.mode.number is ModeNumber.HOLD
    assert rig.core.armed is stays_armed
    assert ("Disarmed: Actuator failsafe" in rig.texts) is not stays_armed
    assert "Actuator Failsafe" in rig.texts


def test_sweep_removes_links_to_dead_ptys_and_keeps_live_ones(tmp_path: Path) -> None:
    """A link whose pty is gone (or is no device) goes; a live pty's link and other files stay."""
    live = open_pty("gnss_bow", tmp_path)
    (tmp_path / "stm32").symlink_to("/dev/pts/99999")
    (tmp_path / "target").symlink_to(tmp_path / "plain")
    (tmp_path / "plain").write_text("x")
    (tmp_path / ".gnss_stern.999999999").symlink_to("/dev/pts/99998")
    try:
        removed = sweep_links(tmp_path, ("gnss_bow", "gnss_stern", "stm32", "target"))
        assert sorted(p.name for p in removed) == [".gnss_stern.999999999", "stm32", "target"]
        assert (tmp_path / "gnss_bow").is_symlink() and (tmp_path / "plain").exists()
    finally:
        os.close(live.master_fd)


def test_simulator_killed_under_run_disarms_and_the_next_start_cleans_its_links(
        tmp_path: Path) -> None:
    """`sitl serve` + `autopilot run`, armed; SIGKILL the simulator: the daemon goes to HOLD
    and disarms within a few seconds; the links it left are dangling until the next
    `sitl serve`, which removes them before serving."""
    from pymavlink import mavutil

    port = free_udp_port()
    cfg = _config(tmp_path, port)
    dev = tmp_path / "dev"
    ptys = tmp_path / "ptys.toml"
    serve_cmd = [str(BIN / "sitl"), "serve", "--config", str(cfg), "--link-dir", str(dev),
                 "--ptys-file", str(ptys), "--duration", "120"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    serve = subprocess.Popen(serve_cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             env=env)
    daemon: subprocess.Popen[bytes] | None = None
    try:
        deadline = time.monotonic() + 30
        while not ptys.exists():
            assert serve.poll() is None and time.monotonic() < deadline
            time.sleep(0.2)
        daemon = subprocess.Popen([str(BIN / "autopilot"), "run", "--config", str(cfg)],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                         source_component=190)

        def beats(seconds: float, arm: bool) -> list[tuple[bool, int]]:
            out: list[tuple[bool, int]] = []
            end, next_send = time.monotonic() + seconds, 0.0
            while time.monotonic() < end:
                if time.monotonic() >= next_send:
                    gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
                    if arm and not (out and out[-1][0]):
                        gcs.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
                    next_send = time.monotonic() + 1.0
                msg = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
                if msg is not None and msg.get_srcSystem() == 1:
                    out.append((bool(msg.base_mode & 128), msg.custom_mode))
                    if arm and out[-1][0]:
                        return out
            return out

        armed = beats(40.0, arm=True)
        assert armed and armed[-1][0], armed[-5:]
        serve.send_signal(signal.SIGKILL)
        serve.wait(timeout=10)
        after = beats(6.0, arm=False)
        assert after and after[-1] == (False, HOLD), after
        stale = [p for p in dev.iterdir() if p.is_symlink()]
        assert stale and all(not p.exists() for p in stale)  # dangling: their ptys died
        serve = subprocess.Popen(serve_cmd, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL, env=env)
        deadline = time.monotonic() + 30
        while not all(p.exists() for p in stale):
            assert serve.poll() is None and time.monotonic() < deadline
            time.sleep(0.2)
        assert all(p.resolve().is_char_device() for p in dev.iterdir() if p.is_symlink())
    finally:
        if daemon is not None:
            _stop(daemon)
        _stop(serve)
    assert not [p for p in dev.iterdir() if p.is_symlink()]  # a clean stop removes them all
