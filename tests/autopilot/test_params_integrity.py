"""Parameter integrity: a checked file, a backup; a corrupt one kept aside, arming blocked."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

from autopilot.config import parse_config
from autopilot.params import ParamStore, backup_path
from autopilot.vehicle import VehicleCore
from mpc.vessel import load_vessel
from tests.helpers.daemon import _config, _gcs, _heartbeat, _param
from tests.helpers.paths import BIN, free_udp_port


def _two_generations(path: Path) -> None:
    """SPD_MAX 1.2 then FS_GCS_TMO 5: the file holds both, the backup the first only."""
    store = ParamStore(path=path)
    store.set("SPD_MAX", 1.2)
    store.set("FS_GCS_TMO", 5.0)


def test_file_is_checksummed_and_keeps_the_previous_generation(tmp_path: Path) -> None:
    """Each save checks its values and keeps the one before in .bak; a reload trusts both."""
    path = tmp_path / "config.params.json"
    _two_generations(path)
    saved = json.loads(path.read_text())
    assert saved["params"] == {"FS_GCS_TMO": 5.0, "SPD_MAX": 1.2} and len(saved["sha256"]) == 64
    assert json.loads(backup_path(path).read_text())["params"] == {"SPD_MAX": 1.2}
    again = ParamStore(path=path)
    assert again.integrity_problem == "" and again.load_problems == []
    assert again.get("SPD_MAX") == 1.2 and again.get("FS_GCS_TMO") == 5.0


def test_flipped_byte_moves_the_file_aside_and_uses_the_backup(tmp_path: Path) -> None:
    """A value changed behind the checksum's back: the file is kept aside byte for byte."""
    path = tmp_path / "config.params.json"
    _two_generations(path)
    tampered = path.read_bytes().replace(b"1.2", b"9.2")
    path.write_bytes(tampered)
    store = ParamStore(path=path)
    assert "fails its checksum" in store.integrity_problem
    assert store.get("SPD_MAX") == 1.2  # from the backup, not the tampered 9.2
    assert store.get("FS_GCS_TMO") == 10.0  # the last change is lost, and that is said
    aside = list(tmp_path.glob("config.params.json.corrupt-*"))
    assert len(aside) == 1 and aside[0].read_bytes() == tampered
    assert not path.exists()
    assert all(str(path) in p and "\n" not in p for p in store.load_problems)


def test_torn_file_without_backup_gives_defaults_and_a_standing_problem(tmp_path: Path) -> None:
    """Half a file and no backup: defaults, the torn file aside, arming blocked until a set."""
    path = tmp_path / "config.params.json"
    path.write_bytes(b'{"params": {"SPD_MAX": 1.2, "FS_GC')
    store = ParamStore(path=path)
    assert "not valid JSON" in store.integrity_problem and "defaults used" in \
        store.integrity_problem
    assert store.get("SPD_MAX") == 15.0
    assert len(list(tmp_path.glob("*.corrupt-*"))) == 1
    ok, _ = store.set("SPD_MAX", 1.0)  # the operator writes a parameter: a fresh checked file
    assert ok and store.integrity_problem == ""
    assert ParamStore(path=path).get("SPD_MAX") == 1.0


def test_read_only_listing_leaves_a_corrupt_file_in_place(tmp_path: Path) -> None:
    """`autopilot params` reads only: the corrupt file stays where it is."""
    path = tmp_path / "config.params.json"
    path.write_bytes(b"\x00\x01garbage")
    store = ParamStore(path=path, move_aside=False)
    assert store.integrity_problem and path.read_bytes() == b"\x00\x01garbage"


def test_corrupt_file_is_a_prearm_reason_and_announced(tmp_path: Path) -> None:
    """The core lists the problem first among its pre-arm reasons and says it as STATUSTEXT."""
    path = tmp_path / "config.params.json"
    path.write_text("{not json")
    said: list[tuple[int, str]] = []
    core = VehicleCore(parse_config(""), load_vessel("dtmb5415_2m"), ParamStore(path=path),
                       announce=lambda sev, text: said.append((sev, text)))
    assert "params file" in core.prearm_failures()[0]
    core.control_step(0.0)
    assert said and said[0][0] == 2 and said[0][1].startswith("PreArm: params file")
    ok, why = core.request_arm(True, force=False)
    assert not ok and "params file" in why


def test_daemon_with_a_corrupt_file_refuses_to_arm_and_never_overwrites_it(
        tmp_path: Path) -> None:
    """`autopilot run` on a truncated params file: backup values served, ARM refused with the
    reason on the ground station's screen, the file kept aside, and a clean stop writes no
    defaults over anything."""
    port = free_udp_port()
    cfg = _config(tmp_path, port)
    path = tmp_path / "config.params.json"
    _two_generations(path)
    torn = path.read_bytes()[:25]
    path.write_bytes(torn)
    proc = subprocess.Popen([str(BIN / "autopilot"), "run", "--config", str(cfg)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        gcs = _gcs(port)
        _heartbeat(gcs)
        assert abs(_param(gcs, "SPD_MAX") - 1.2) < 1e-6
        texts: list[str] = []
        deadline = time.monotonic() + 10
        ack = None
        while time.monotonic() < deadline and ack is None:
            gcs.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                msg = gcs.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True,
                                     timeout=0.2)
                if msg is None:
                    continue
                if msg.get_type() == "STATUSTEXT":
                    texts.append(msg.text)
                elif msg.command == 400:
                    ack = msg
        assert ack is not None and ack.result != 0  # not MAV_RESULT_ACCEPTED
        assert any(t.startswith("PreArm: params file") for t in texts), texts
    finally:
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=20)
    assert rc == 0
    aside = list(tmp_path.glob("config.params.json.corrupt-*"))
    assert len(aside) == 1 and aside[0].read_bytes() == torn
    assert not path.exists()  # not re-written with defaults or the backup at the clean stop
    assert ParamStore(path=path).get("SPD_MAX") == 1.2  # the next start still finds the backup
