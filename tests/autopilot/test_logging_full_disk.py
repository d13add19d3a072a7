"""Logging cannot hurt control: caps, floods not recorded, and a full disk (ENOSPC from the
kernel's /dev/full, the daemon's log files pointed at it) degrading logging only."""

from __future__ import annotations

import asyncio
import json
import logging
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import development as dialect

from autopilot import eventlog
from autopilot.config import load_config
from autopilot.daemon import Daemon
from autopilot.gcs.tlog import TlogWriter
from tests.helpers.daemon import _config
from tests.helpers.gcs import GcsClient, LinkThread, mavlink
from tests.helpers.paths import free_udp_port

FULL = Path("/dev/full")
WALL = 1_767_225_600.0  # 2026-01-01T00:00:00Z


def _heartbeat_packet(seq: int = 0) -> bytes:
    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.seq = seq % 256
    return bytes(mav.heartbeat_encode(10, 8, 0, 0, 0).pack(mav))


def test_tlog_rotates_within_its_cap_and_every_file_reads_back(tmp_path: Path) -> None:
    """2 kB files, two kept: 10,000 packets leave three files, each under the cap, all whole."""
    path = tmp_path / "run.tlog"
    with TlogWriter(path, time.time, max_bytes=2000, keep=2) as tlog:
        for i in range(10_000):
            tlog.write(_heartbeat_packet(i))
    files = sorted(tmp_path.iterdir())
    assert [f.name for f in files] == ["run.tlog", "run.tlog.1", "run.tlog.2"]
    for f in files:
        assert f.stat().st_size <= 2000
        conn = mavutil.mavlink_connection(str(f))
        n = 0
        while (m := conn.recv_match()) is not None:
            assert m.get_type() == "HEARTBEAT"
            n += 1
        assert n * 29 == f.stat().st_size  # 8-byte stamp + 21-byte HEARTBEAT, no torn record


def test_inbound_flood_is_counted_not_recorded(tmp_path: Path) -> None:
    """5,000 inbound packets at once: only the inbound burst budget is recorded; outbound all."""
    path = tmp_path / "run.tlog"
    packets = [_heartbeat_packet(i) for i in range(5000)]
    t0 = time.monotonic()
    with TlogWriter(path, time.time, inbound_bytes_per_s=1000) as tlog:
        for p in packets:
            tlog.write(p, inbound=True)
        elapsed = time.monotonic() - t0
        for p in packets[:100]:
            tlog.write(p)
    allowed_in = 4000 + 1000 * elapsed  # the burst, then 1000 B/s
    assert tlog.inbound_skipped >= 5000 - allowed_in / 29 - 1
    assert path.stat().st_size <= allowed_in + 100 * 29 + 29


def test_tlog_on_a_full_disk_never_raises_and_says_so_once() -> None:
    """Every write gets ENOSPC: no exception, one problem, packets counted as not written."""
    problems: list[str] = []
    tlog = TlogWriter(FULL, time.time, on_problem=problems.append, retry_s=0.0)
    for i in range(50):
        tlog.write(_heartbeat_packet(i))
    tlog.close()
    assert tlog.packets == 0 and tlog.failed_writes >= 2
    assert len(problems) == 1 and "No space left" in problems[0]


def test_link_keeps_serving_with_its_tlog_on_a_full_disk() -> None:
    """The ground station's commands are answered and telemetry flows; one STATUSTEXT says
    the logging is degraded."""
    with LinkThread(tlog_path=FULL) as server:
        gcs = GcsClient(server.port)
        try:
            gcs.heartbeat()
            gcs.wait("HEARTBEAT")
            for _ in range(10):
                ack = gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE,
                                  mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
                assert ack.result == mavlink.MAV_RESULT_ACCEPTED
            gcs.wait("ATTITUDE")
            texts = []
            end = time.monotonic() + 3.0
            while time.monotonic() < end:
                m = gcs.conn.recv_match(type="STATUSTEXT", blocking=True, timeout=0.2)
                if m is not None:
                    texts.append(m.text)
            assert server.link.tlog is not None and server.link.tlog.problem
        finally:
            gcs.close()
    degraded = [t for t in texts if t.startswith("Logging degraded")]
    assert len(degraded) <= 1  # it may have gone out before this station listened
    assert server.link.tlog.packets == 0


def test_event_log_keeps_what_matters_until_it_can_be_written(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """events.jsonl on a full disk: no exception; failsafe and safe-state lines kept in order
    and written whole once space returns; chatter counted and dropped."""
    monkeypatch.setattr(eventlog, "RETRY_S", 0.0)
    path = tmp_path / "events.jsonl"
    path.symlink_to(FULL)
    eventlog.configure(tmp_path, console=False)
    try:
        log = eventlog.get_logger("test")
        log.info("announce", text="GNSS Failsafe", kind="failsafe")
        for i in range(20):
            log.info("chatter", i=i)
        log.error("task_died", error="OSError: boom")
        log.info("safe_state", armed=False)
        assert "No space left" in eventlog.problem()
        path.unlink()
        path.write_text("")  # space again: a real file where the full one was
        eventlog.retry()
        lines = [json.loads(line) for line in path.read_text().splitlines()]
        assert [e["event"] for e in lines] == ["announce", "task_died", "safe_state"]
        assert eventlog.problem() == ""
        log.info("after", ok=True)
        assert json.loads(path.read_text().splitlines()[-1])["event"] == "after"
    finally:
        eventlog.close()
        logging.getLogger("autopilot").handlers.clear()


def test_daemon_with_both_logs_on_a_full_disk_keeps_control_and_link(tmp_path: Path) -> None:
    """`Daemon.run` with events.jsonl and the tlog on a full disk: the control task survives
    a STATUSTEXT raised inside its step (GCS failsafe), commands are acknowledged, arming is
    refused with "logging degraded", and the failsafe line reaches the file once space
    returns, as does the safe state at the stop."""
    port = free_udp_port()
    cfg_path = _config(tmp_path, port)
    cfg_path.write_text(cfg_path.read_text() + "\n[params]\nFS_GCS_TMO = 1.0\n")
    cfg = load_config(cfg_path)
    log_dir = tmp_path / "logs"
    log_dir.mkdir()
    events = log_dir / "events.jsonl"
    events.symlink_to(FULL)
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(WALL))
    (log_dir / f"autopilot-{stamp}.tlog").symlink_to(FULL)
    daemon = Daemon(cfg, console_log=False, wall_clock=lambda: WALL)
    loop = asyncio.new_event_loop()
    result: dict[str, int] = {}
    thread = threading.Thread(
        target=lambda: result.setdefault("rc", loop.run_until_complete(
            daemon.run(install_signals=False))), daemon=True)
    thread.start()
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                     source_component=190)
    try:
        acks, texts = 0, []
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and acks < 5:
            gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
            gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                      mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
            m = gcs.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=0.5)
            if m is not None and m.get_type() == "COMMAND_ACK":
                acks += 1
            elif m is not None:
                texts.append(m.text)
        assert acks >= 5
        gcs.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        # Silence: the GCS failsafe (1 s) is announced from inside the control step.
        end = time.monotonic() + 4.0
        while time.monotonic() < end:
            m = gcs.recv_match(type="STATUSTEXT", blocking=True, timeout=0.2)
            if m is not None:
                texts.append(m.text)
        assert any(t.startswith("PreArm:") and "logging degraded" in t for t in texts), texts
        assert any(t.startswith("Logging degraded") for t in texts), texts
        assert "GCS Failsafe" in texts, texts
        assert thread.is_alive()  # no task died
        status = json.loads((log_dir / "status.json").read_text())
        assert status["logging"] != "ok"
        events.unlink()
        events.write_text("")  # space again
        deadline = time.monotonic() + eventlog.RETRY_S + 3.0
        while time.monotonic() < deadline and "GCS Failsafe" not in events.read_text():
            time.sleep(0.2)
        kept = [json.loads(line) for line in events.read_text().splitlines()]
        assert any(e.get("text") == "GCS Failsafe" for e in kept)
    finally:
        loop.call_soon_threadsafe(daemon.request_stop)
        thread.join(timeout=20)
        gcs.close()
    assert result.get("rc") == 0
    lines = [json.loads(line) for line in events.read_text().splitlines()]
    assert lines[-1]["event"] == "safe_state"
    assert not [e for e in lines if e.get("event") == "task_died"]
