"""Each device link's idle timeout and the Target failsafe follow the source's report rate."""

from __future__ import annotations

from pathlib import Path

import pytest

from autopilot.config import load_config
from autopilot.daemon import Daemon, link_idle_timeout_s
from drivers.transport import MemoryHub

CONFIG = """
[vehicle]
vessel = "dtmb5415"
[gnss.bow]
url = "memory:gnss_bow"
rate_hz = 5.0
[gnss.stern]
url = "memory:gnss_stern"
rate_hz = 5.0
[actuators]
url = "memory:stm32"
[target]
source = "radar"
url = "memory:target"
{rate}
[gcs]
endpoints = ["udpin:127.0.0.1:0"]
"""


def _daemon(tmp_path: Path, rate: str) -> Daemon:
    path = tmp_path / "config.toml"
    path.write_text(CONFIG.format(rate=rate))
    d = Daemon(load_config(path), hub=MemoryHub(), log_dir=tmp_path, console_log=False)
    d._make_links()
    return d


@pytest.mark.parametrize(("rate", "link_s", "target_s"), [
    ("rate_hz = 0.2", 20.0, 15.0),   # a 0.2 Hz radar: 4 sweeps of silence, 3 for the failsafe
    ("", 10.0, 10.0),                # the radar's default 2.5 s sweep: 10 s, FS_TGT_TMO 10 s
    ("rate_hz = 2.0", 5.0, 10.0),    # fast: the 5 s floor, FS_TGT_TMO
])
def test_target_link_and_failsafe_timeouts_follow_the_rate(
        tmp_path: Path, rate: str, link_s: float, target_s: float) -> None:
    d = _daemon(tmp_path, rate)
    assert d.links["target"].idle_timeout_s == pytest.approx(link_s)
    assert d.core.settings().target_timeout_s == pytest.approx(target_s)
    assert d.core.tracker.lose_after_s == pytest.approx(target_s)
    # GNSS at 5 Hz and the board at 20 Hz keep the 5 s floor.
    assert d.links["gnss_bow"].idle_timeout_s == pytest.approx(5.0)
    assert d.links["stm32"].idle_timeout_s == pytest.approx(5.0)


def test_idle_timeout_is_four_periods_with_a_floor() -> None:
    assert link_idle_timeout_s(0.1) == 5.0
    assert link_idle_timeout_s(10.0) == 40.0
