"""The benchmarks' arithmetic: the host's steal share from /proc/stat, and the scaling of
each run by the yardstick readings around it."""

from __future__ import annotations

from pathlib import Path

import pytest

from benchmarks import hostload
from benchmarks.bench_sim import QUIET_YARDSTICK_MS, scaled

# man 5 proc: cpu  user nice system idle iowait irq softirq steal guest guest_nice
BEFORE = "cpu  1000 10 200 5000 40 5 15 30 0 0\ncpu0 500 5 100 2500 20 2 7 15 0 0\n"
AFTER = "cpu  1600 10 300 5400 60 5 25 330 0 0\ncpu0 800 5 150 2700 30 2 12 165 0 0\n"


def test_steal_share_is_steal_over_what_the_box_wanted(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    a.write_text(BEFORE)
    b.write_text(AFTER)
    before, after = hostload.cpu_ticks(a), hostload.cpu_ticks(b)
    assert before == hostload.CpuTicks(busy=1230, steal=30, idle=5040)
    # busy +600 user +100 system +10 softirq = 710 ticks run; +300 stolen; idle not counted
    assert hostload.steal_share(before, after) == pytest.approx(300 / 1010)
    assert "29.7%" in hostload.describe(hostload.steal_share(before, after))


def test_steal_share_without_a_reading_or_without_demand(tmp_path: Path) -> None:
    a = tmp_path / "a"
    a.write_text(BEFORE)
    ticks = hostload.cpu_ticks(a)
    assert hostload.cpu_ticks(tmp_path / "absent") is None
    (tmp_path / "old").write_text("cpu  1 2 3 4\n")  # a kernel before the steal field
    assert hostload.cpu_ticks(tmp_path / "old") is None
    assert hostload.steal_share(None, ticks) is None
    assert hostload.steal_share(ticks, ticks) is None  # nothing wanted: no share
    assert hostload.describe(None).startswith("steal: not measured")


def test_each_run_is_scaled_by_the_readings_around_it() -> None:
    quiet = QUIET_YARDSTICK_MS
    # The load doubles between the second and third reading: the second run is scaled by
    # the mean of the two around it, not by the series' first and last.
    assert scaled([3.0, 4.5], [quiet, quiet, 2 * quiet]) == pytest.approx([3.0, 3.0])
    assert scaled([3.0], [quiet]) is None  # a reading missing
    assert scaled([3.0], [quiet, None]) is None  # no yardstick script


def test_the_verdict_is_the_median_time_over_the_mean_reading() -> None:
    from benchmarks.bench_sim import _line

    quiet = QUIET_YARDSTICK_MS
    # Readings that catch the box in its fast state half the time: the mean stands for a
    # run that meets both states (0.75 of the slow reading here), a median would pick one.
    line = _line("sim", [3.2, 3.0, 2.8], [quiet, quiet / 2, quiet, quiet / 2], 3.0,
                 steal=0.01)
    assert "= 4.00 s quiet-equivalent" in line and "does not hold" in line
    assert "steal: 1.0%" in line
    line = _line("sim", [3.2, 2.9, 3.3], [quiet] * 4, 3.0)
    assert "= 3.20 s quiet-equivalent" in line and "does not hold" in line
    line = _line("sim", [3.0, 2.9, 3.3], [quiet] * 4, 3.0)
    assert "= 3.00 s quiet-equivalent" in line and "3 s: holds" in line


def test_a_yardstick_path_that_is_not_a_file_is_a_one_line_error(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from benchmarks.bench_sim import find_yardstick

    with pytest.raises(SystemExit, match=r"^--yardstick .*absent: no such file"):
        find_yardstick(str(tmp_path / "absent"))
    monkeypatch.setenv("BOMPC_YARDSTICK", str(tmp_path / "gone"))
    with pytest.raises(SystemExit, match=r"^BOMPC_YARDSTICK .*gone: no such file"):
        find_yardstick(None)
    script = tmp_path / "yardstick.py"
    script.write_text("print(4.82)\n")
    assert find_yardstick(str(script)) == script


def test_the_controller_verdict_is_the_median_step_over_the_mean_reading() -> None:
    from benchmarks.bench_controller import verdict

    out = {"solver": "daqp", "coupling": "decoupled", "steps": 600, "repeats": 2,
           "step_ms_median": 0.8, "step_ms_p99": 3.0}
    quiet = QUIET_YARDSTICK_MS
    # Readings at 1, 2 and 2 × the quiet yardstick: mean 5/3, so the times scale by 0.6.
    line = verdict(out, [quiet, 2 * quiet, 2 * quiet], 0.0)
    assert "median 0.480 ms (holds: ≤ 0.5)" in line and "p99 1.800 ms (holds: ≤ 2)" in line
    assert "steal: 0.0%" in line
    line = verdict(out, [quiet] * 3, None)
    assert "median 0.800 ms (does not hold" in line and "p99 3.000 ms (does not hold" in line
    assert verdict(out, [quiet, None, quiet], None).endswith("no verdict")


def test_the_soak_reads_the_yardstick_inside_the_run_and_leaves_the_pauses_out(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import time

    from benchmarks import soak

    monkeypatch.setattr(soak, "READ_EVERY_S", 60.0)
    calls: list[float] = []

    def reading() -> float:
        time.sleep(0.4)  # a slow reading: its time must not count as the run's
        calls.append(time.perf_counter())
        return 4.82

    t0 = time.perf_counter()
    report = soak.soak(150.0 / 3600.0, tmp_path, read_yardstick=reading)
    elapsed = time.perf_counter() - t0
    assert report["yardstick_during_ms"] == [4.82, 4.82]  # at 60 s and 120 s simulated
    assert report["paused_s"] >= 0.8
    assert report["wall_s"] <= elapsed - 0.8 + 0.1  # rounded to 0.1 s
    assert report["tasks_died"] == 0 and report["rc"] == 0
