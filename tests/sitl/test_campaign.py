"""Campaigns on real Dask clusters on loopback: local, external, a killed driver, a killed worker.

Every cluster here listens on 127.0.0.1 only. The external cluster is a `dask scheduler` and
`dask worker` processes started as subprocesses, as a user would run them on other machines.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

import contextlib

from sitl.campaign import (
    CampaignError,
    deterministic_row,
    expand,
    load_spec,
    parse_spec,
    read_rows,
    run_campaign,
)

BIN = Path(sys.executable).parent

SMALL = """
name = "small"
scenarios = ["standard/paper-sine", "standard/turn-reversals"]
seeds = [1, 2]
controllers = ["bompc", "pid"]
duration_s = 8.0

[parameters]
sampling = "grid"
values = { "controller.bompc.n_p" = [5, 8] }
"""


def _spec(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _free_tcp_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port: int = s.getsockname()[1]
    s.close()
    return port


def _by_cell(rows: list[dict]) -> dict[str, dict]:
    return {r["cell_id"]: deterministic_row(r) for r in rows}


# ------------------------------------------------------------------------------------------
def test_the_spec_expands_into_deterministic_cells_with_pid_cells_shared() -> None:
    spec = parse_spec({"scenarios": ["standard/paper-sine"], "seeds": {"first": 3, "count": 2},
                       "parameters": {"sampling": "lhs", "samples": 4, "seed": 7,
                                      "ranges": {"controller.bompc.n_p": [3, 9],
                                                 "guidance.range_time_constant_s": [2.0, 5.0]}}})
    cells = expand(spec)
    # 4 BOMPC sets x 2 seeds, and PID per guidance value x 2 seeds (n_p is not PID's).
    assert sum(c["controller"] == "bompc" for c in cells) == 8
    assert sum(c["controller"] == "pid" for c in cells) == 8
    assert {c["seed"] for c in cells} == {3, 4}
    n_p = sorted(c["params"]["controller.bompc.n_p"] for c in cells if c["controller"] == "bompc")
    assert all(isinstance(v, int) and 3 <= v <= 9 for v in n_p)
    taus = sorted({c["params"]["guidance.range_time_constant_s"] for c in cells})
    # Latin hypercube: one sample in each quarter of the range.
    assert [int((t - 2.0) / 0.75) for t in taus] == [0, 1, 2, 3]
    assert [c["cell_id"] for c in expand(spec)] == [c["cell_id"] for c in cells]
    pid = next(c for c in cells if c["controller"] == "pid")
    assert list(pid["params"]) == ["guidance.range_time_constant_s"]
    b = next(c for c in cells if c["controller"] == "bompc")
    assert b["document"]["controller"]["bompc"]["n_p"] == b["params"]["controller.bompc.n_p"]
    assert b["document"]["guidance"]["range_time_constant_s"] == b["params"][
        "guidance.range_time_constant_s"]


@pytest.mark.parametrize(("data", "message"), [
    ({"scenarios": []}, "scenarios: no scenarios"),
    ({"scenarios": ["paper-sine"], "engine": "ray"}, "engine: must be one of sitl, daemon"),
    ({"scenarios": ["paper-sine"], "controllers": ["lqr"]}, "controllers: must be among"),
    ({"scenarios": ["paper-sine"], "seeds": [1, 1]}, "seeds: a seed is listed twice"),
    ({"scenarios": ["paper-sine"], "sedes": [1]}, "sedes: unknown key"),
    ({"suites": ["nonesuch"]}, "no such built-in suite"),
    ({"scenarios": ["paper-sine"], "parameters": {"sampling": "lhs", "samples": 3,
                                                  "ranges": {"a.b": [2, 1]}}},
     "parameters.ranges.a.b: expected [low, high] with low < high"),
    # An override no cell takes would quietly shrink the grid to one set.
    ({"scenarios": ["paper-sine"], "parameters": {"values": {"controller.bompcc.q1": [1, 2]}}},
     "parameters.controller.bompcc.q1: unknown controller .known: bompc, pid."),
    ({"scenarios": ["paper-sine"], "controllers": ["bompc"],
      "parameters": {"values": {"controller.pid.speed_speedup": [2, 3]}}},
     "parameters.controller.pid.speed_speedup: reaches no cell: the controllers run are bompc"),
    ({"scenarios": ["paper-sine"], "parameters": {"values": {"controller.bompc.q11": [1, 2]}}},
     "parameters.controller.bompc.q11: controller 'bompc' has no such setting"),
    ({"scenarios": ["paper-sine"], "parameters": {"sampling": "lhs", "samples": 3,
                                                  "ranges": {"controller.bompc": [1, 2]}}},
     "parameters.controller.bompc: expected controller.NAME.SETTING"),
])
def test_bad_specs_are_one_line_errors_naming_the_key(data: dict, message: str) -> None:
    with pytest.raises(CampaignError, match=message.replace("[", r"\[").replace("]", r"\]")) as e:
        parse_spec(data, "my.toml")
    assert "\n" not in str(e.value) and str(e.value).startswith("campaign my.toml: ")


# ------------------------------------------------------------------------------------------
def test_a_small_campaign_on_a_local_cluster_of_two_worker_processes(tmp_path: Path) -> None:
    spec = load_spec(_spec(tmp_path, SMALL))
    hosts: set[str] = set()

    def hook(client) -> None:  # type: ignore[no-untyped-def]
        workers = client.scheduler_info()["workers"]
        assert len(workers) == 2
        assert all(addr.startswith("tcp://127.0.0.1:") for addr in workers)
        hosts.update(str(pid) for pid in client.run(os.getpid).values())

    out = run_campaign(spec, tmp_path / "res", workers=2, client_hook=hook)
    assert (out.total, out.already, out.ran, out.failed) == (12, 0, 12, 0)
    rows = read_rows(out.results)  # type: ignore[arg-type]
    assert len(rows) == 12 and all(r["status"] == "ok" for r in rows)
    assert len(hosts) == 2 and str(os.getpid()) not in hosts
    # Both worker processes ran cells; none ran in the driver.
    assert {r["host"].rsplit(":", 1)[1] for r in rows} == hosts
    for r in rows:
        assert r["sim_s"] == 8.0 and r["range_min_m"] > 0 and r["code_version"]
        assert len(r["scenario_hash"]) == 16 and len(r["params_hash"]) == 16
    pid = [r for r in rows if r["controller"] == "pid"]
    assert len(pid) == 4 and all(json.loads(r["params"]) == {} for r in pid)
    # Run again: nothing left to do, the same rows.
    again = run_campaign(spec, tmp_path / "res", workers=2)
    assert (again.already, again.ran) == (12, 0)
    assert _by_cell(read_rows(again.results)) == _by_cell(rows)  # type: ignore[arg-type]


def test_a_cell_that_raises_is_a_failed_row_with_its_error(tmp_path: Path) -> None:
    spec = parse_spec({"scenarios": ["standard/paper-sine"], "seeds": [1],
                       "controllers": ["pid"], "duration_s": 2.0,
                       "parameters": {"values": {"zone.d2_m": [3.0, 9.0]}}})
    out = run_campaign(spec, tmp_path / "res", workers=1)
    rows = sorted(read_rows(out.results), key=lambda r: r["params"])  # type: ignore[arg-type]
    assert [r["status"] for r in rows] == ["ok", "failed"]
    assert "[zone] d2_m: must be < d1_m (7), got 9" in rows[1]["error"]
    assert rows[1]["range_rms_m"] is None and out.failed == 1
    # Failed cells count as done; --retry-failed runs them again.
    assert run_campaign(spec, tmp_path / "res", workers=1).ran == 0
    assert run_campaign(spec, tmp_path / "res", workers=1, retry_failed=True).ran == 1


def test_resumption_after_kill_9_of_the_driver_runs_only_the_missing_cells(
        tmp_path: Path) -> None:
    spec_path = _spec(tmp_path, """
scenarios = ["standard/turn-reversals"]
seeds = { first = 1, count = 10 }
controllers = ["pid"]
duration_s = 40.0
""")
    res = tmp_path / "res"
    parts = res / "parts"
    cmd = [sys.executable, "-m", "sitl.cli", "campaign", str(spec_path), "--out", str(res),
           "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(list(parts.glob("*.parquet"))) < 2:
            assert proc.poll() is None, proc.stdout.read().decode()  # type: ignore[union-attr]
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)  # the driver alone, as kill -9 PID
        proc.wait(timeout=10)
        # Its worker processes notice their parent is gone and exit: nothing left behind.
        deadline = time.monotonic() + 30
        left = True
        while left and time.monotonic() < deadline:
            try:
                os.killpg(proc.pid, 0)
                time.sleep(0.2)
            except ProcessLookupError:
                left = False
        assert not left, "worker processes outlived the killed driver"
    finally:
        with contextlib.suppress(ProcessLookupError):  # its orphaned workers go too
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == -signal.SIGKILL
    before = {p.name: p.stat().st_mtime_ns for p in parts.glob("*.parquet")}
    assert 2 <= len(before) < 10
    assert not (res / "results.parquet").exists()
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"10 cells, {len(before)} already in" in again.stderr
    assert f"ran {10 - len(before)} cells" in again.stdout
    after = {p.name: p.stat().st_mtime_ns for p in parts.glob("*.parquet")}
    assert len(after) == 10
    assert all(after[name] == mtime for name, mtime in before.items())  # not run again
    rows = read_rows(res / "results.parquet")
    assert sorted(r["seed"] for r in rows) == list(range(1, 11))


# ------------------------------------------------------------------------------------------
class _Cluster:
    """A dask scheduler and worker processes on 127.0.0.1, each in its own session."""

    def __init__(self, workers: int, *, nanny: bool = True) -> None:
        self.port = _free_tcp_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.procs: list[subprocess.Popen] = []
        self._start([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port",
                     str(self.port), "--no-dashboard"])
        self.workers = [self._start([str(BIN / "dask"), "worker", self.address, "--host",
                                     "127.0.0.1", "--nthreads", "1", "--no-dashboard",
                                     "--nanny" if nanny else "--no-nanny"])
                        for _ in range(workers)]
        from distributed import Client

        with Client(self.address, timeout=60) as c:
            c.wait_for_workers(workers, timeout=60)

    def _start(self, cmd: list[str]) -> subprocess.Popen:
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             start_new_session=True)
        self.procs.append(p)
        return p

    def close(self) -> None:
        for p in reversed(self.procs):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)


def test_the_local_and_the_external_cluster_give_identical_rows(tmp_path: Path) -> None:
    spec = load_spec(_spec(tmp_path, SMALL))
    local = run_campaign(spec, tmp_path / "local", workers=2)
    cluster = _Cluster(2)
    try:
        remote = run_campaign(spec, tmp_path / "remote", scheduler=cluster.address)
    finally:
        cluster.close()
    a = _by_cell(read_rows(local.results))  # type: ignore[arg-type]
    b = _by_cell(read_rows(remote.results))  # type: ignore[arg-type]
    assert len(a) == 12 and a == b


def test_a_killed_worker_loses_no_cell(tmp_path: Path) -> None:
    spec = load_spec(_spec(tmp_path, """
scenarios = ["standard/turn-reversals"]
seeds = { first = 1, count = 8 }
controllers = ["pid"]
duration_s = 40.0
"""))
    cluster = _Cluster(2, nanny=False)
    killed: list[str] = []
    try:
        victim = cluster.workers[0]

        def kill_when_busy(client) -> None:  # type: ignore[no-untyped-def]
            import threading

            def watch() -> None:  # through the campaign's own client, from another thread
                pids = client.run(os.getpid)
                addr = next(a for a, pid in pids.items() if pid == victim.pid)
                deadline = time.monotonic() + 60
                while time.monotonic() < deadline:
                    if client.processing(workers=[addr]).get(addr):
                        os.kill(victim.pid, signal.SIGKILL)  # mid-cell
                        killed.append(addr)
                        return
                    time.sleep(0.02)

            threading.Thread(target=watch, daemon=True).start()

        out = run_campaign(spec, tmp_path / "res", scheduler=cluster.address,
                           client_hook=kill_when_busy)
    finally:
        cluster.close()
    assert killed and victim.poll() is not None
    rows = read_rows(out.results)  # type: ignore[arg-type]
    assert sorted(r["seed"] for r in rows) == list(range(1, 9))
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    # The same rows as an undisturbed run.
    calm = run_campaign(spec, tmp_path / "calm", workers=1)
    assert _by_cell(read_rows(calm.results)) == _by_cell(rows)  # type: ignore[arg-type]


def test_progress_is_a_bar_with_eta_on_a_terminal_and_plain_lines_otherwise() -> None:
    import io
    import pty

    from sitl.campaign import _Progress

    row = {"scenario": "s", "controller": "pid", "seed": 1, "status": "ok"}
    plain = io.StringIO()
    p = _Progress(4, 1, plain)
    p.update(row)
    p.close()
    assert plain.getvalue().startswith("[2/4] s pid seed 1: ok (elapsed ")
    assert "ETA " in plain.getvalue()
    import fcntl
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # 100 columns
    with open(slave, "w") as tty:
        p = _Progress(4, 1, tty)
        p.update(row)
        p.close()
    import select

    chunks = []
    while select.select([master], [], [], 0.5)[0]:
        try:
            chunks.append(os.read(master, 4096))
        except OSError:  # the slave end is closed
            break
    os.close(master)
    text = b"".join(chunks).decode()
    assert "2/4" in text and "<" in text and "run/s" in text  # tqdm: elapsed<ETA, rate


def test_scenario_paths_in_a_spec_may_be_relative_to_its_folder(tmp_path: Path) -> None:
    import shutil
    from importlib import resources

    (tmp_path / "mine").mkdir()
    src = resources.files("sitl") / "suites" / "standard" / "paper-sine.toml"
    shutil.copy(str(src), tmp_path / "mine" / "sine.toml")
    spec = load_spec(_spec(tmp_path, 'scenarios = ["mine/sine.toml"]\nsuites = ["mine"]\n'))
    assert spec.scenarios == (str(tmp_path / "mine" / "sine.toml"),)
    assert {c["scenario"] for c in expand(spec)} == {"paper-sine"}


def test_ctrl_c_keeps_the_finished_cells_and_exits_130(tmp_path: Path) -> None:
    spec_path = _spec(tmp_path, """
scenarios = ["standard/turn-reversals"]
seeds = { first = 1, count = 10 }
controllers = ["pid"]
duration_s = 40.0
""")
    res = tmp_path / "res"
    cmd = [sys.executable, "-m", "sitl.cli", "campaign", str(spec_path), "--out", str(res),
           "--workers", "1"]
    # Ctrl-C at a terminal: SIGINT at its default action in the child, whatever this process
    # inherited (a job started in the background of a non-interactive shell, as `make test &`,
    # has SIGINT ignored, and an ignored signal stays ignored across exec).
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not list((res / "parts").glob("*.parquet")):
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert "interrupted; the finished cells are kept" in err
    kept = len(list((res / "parts").glob("*.parquet")))
    assert 1 <= kept < 10


def test_the_daemon_engine_runs_autopilot_sim_per_cell(tmp_path: Path) -> None:
    """engine = "daemon": each cell is a whole `autopilot sim` (a subprocess of the worker)."""
    spec = parse_spec({"scenarios": ["standard/turn-reversals"], "seeds": [1],
                       "engine": "daemon", "duration_s": 6.0,
                       "parameters": {"values": {"controller.bompc.n_p": [6]}}})
    out = run_campaign(spec, tmp_path / "res", workers=1)
    rows = {r["controller"]: r for r in read_rows(out.results)}  # type: ignore[arg-type]
    assert sorted(rows) == ["bompc", "pid"]
    for r in rows.values():
        assert r["status"] == "ok", r["error"]
        assert r["engine"] == "daemon" and r["sim_s"] == pytest.approx(6.0, abs=0.2)
        assert r["follow_engaged_s"] is not None  # the daemon's operator engaged FOLLOW
    assert json.loads(rows["bompc"]["params"]) == {"controller.bompc.n_p": 6}


def test_the_campaign_command_gives_one_line_and_exit_2_on_bad_input(
        tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    from sitl.cli import main

    bad = _spec(tmp_path, 'scenarios = ["paper-sine"]\nengine = "ray"\n')
    assert main(["campaign", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err == f"sitl campaign {bad}: engine: must be one of sitl, daemon, got 'ray'\n"
    assert main(["campaign", str(tmp_path / "none.toml")]) == 2
    assert "cannot read file" in capsys.readouterr().err
    assert main(["campaign", str(bad), "--workers", "0"]) == 2
    assert capsys.readouterr().err == "sitl campaign: --workers: must be >= 1\n"
    # Options may come first, as with any command: help, and a bad option before the spec.
    assert main(["campaign", "-h"]) == 0
    assert "SPEC.toml" in capsys.readouterr().out
    assert main(["campaign", "--workers", "0", str(bad)]) == 2
    assert capsys.readouterr().err == "sitl campaign: --workers: must be >= 1\n"
