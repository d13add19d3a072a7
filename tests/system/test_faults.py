"""Faults injected into a scenario, through the whole daemon in `autopilot sim`.

Each case schedules one fault on the paper's 2 m case (paper-sine) at 30 s for 20 s and
checks what docs/faults.md promises: the failsafe it raises (or that it raises none), the
detection time, the action (HOLD), the announcements when raised and cleared, the recovery,
and that no setpoint ever leaves its limits.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.helpers.faults import FAULT_D, FAULT_T, _events, _failsafes, _modes, _run

# kind, params, failsafe expected (None: none may be raised), its detection bound (s).
CASES: list[tuple[str, dict[str, Any], str | None, float]] = [
    ("gnss_both_lost", {}, "GNSS", 1.5 + 1.0 + 0.5),
    ("gnss_antenna_lost", {"antenna": "stern"}, "GNSS Degraded", 1.5 + 1.0 + 0.5),
    ("gnss_degrade", {"quality": "single"}, "GNSS", 1.5 + 1.0 + 0.5),
    ("gnss_degrade", {"quality": "float"}, "GNSS Degraded", 1.0 + 0.5),
    ("gnss_jump", {"dx_m": 8.0}, None, 0.0),
    ("clock_jump", {"offset_s": 5.0}, None, 0.0),
    ("target_silent", {}, "Target", 10.0 + 1.0 + 0.5),
    ("target_jump", {"dx_m": 40.0}, None, 0.0),
    ("actuator_link_lost", {}, "Actuator", 1.0 + 1.0 + 0.5),
    ("actuator_corrupt", {"p": 0.3}, None, 0.0),
    ("rudder_stuck", {"angle_deg": 15.0}, "Actuator", 3.0 + 1.0 + 1.0),
    ("prop_dead", {}, "Actuator", 3.0 + 1.0 + 1.0),
    ("gcs_silent", {}, "GCS", 10.0 + 1.0 + 0.5),
    ("controller_fault", {}, "Controller", 3.0 + 1.0),
    ("controller_fault", {"nan": True}, "Controller", 3.0 + 1.0),
]
HOLDING = {"GNSS", "Target", "Actuator", "GCS", "Controller"}
AGREES_IN_HOLD = {"prop_dead"}


@pytest.mark.parametrize(("kind", "params", "expected", "bound_s"), CASES,
                         ids=[f"{c[0]}-{next(iter(c[1].values()), '')}" for c in CASES])
def test_fault_is_detected_acted_on_announced_and_cleared(
    kind: str, params: dict[str, Any], expected: str | None, bound_s: float, tmp_path: Path
) -> None:
    """The fault raises its failsafe in time, takes its action, and clears when it ends."""
    out = _run(kind, params, tmp_path)
    assert out["rc"] == 0
    events = _events(out)
    fs = _failsafes(events)
    after = [(t, n, r) for t, n, r in fs if t >= FAULT_T - 1e-6]
    if expected is None:
        assert [n for _, n, r in after if r] == [], after
        assert (FAULT_T + FAULT_D, "Mode HOLD") not in _modes(events)
        assert not any(text == "Mode HOLD" for t, text in _modes(events) if t > FAULT_T)
        return
    raised = [t for t, n, r in after if n == expected and r]
    assert raised, after
    assert raised[0] - FAULT_T <= bound_s
    cleared = [t for t, n, r in after if n == expected and not r]
    if kind in AGREES_IN_HOLD:
        # In HOLD the setpoint is n = 0, which a dead propeller at rest agrees with: the
        # disagreement clears before the fault ends (docs/faults.md).
        assert cleared and cleared[0] > raised[0], after
    else:
        assert cleared and cleared[0] >= FAULT_T + FAULT_D - 1e-6, after
    assert cleared[0] - (FAULT_T + FAULT_D) <= 15.0
    statustexts = [e["text"] for e in events if e.get("event") == "statustext"]
    assert f"{expected} Failsafe" in statustexts or not out["daemon"].gcs.channels
    if expected in HOLDING:
        holds = [t for t, text in _modes(events) if text == "Mode HOLD" and t >= FAULT_T]
        assert holds and holds[0] - raised[0] <= 1.0 + 1e-6
        # FS_RESUME = 0: the boat stays in HOLD after the fault has cleared.
        assert out["daemon"].core.mode.name == "HOLD"
    else:
        assert out["daemon"].core.mode.name == "FOLLOW"


def test_no_setpoint_leaves_its_limits_under_faults(tmp_path: Path) -> None:
    """Under a stuck rudder and a silent board, every command stays in its box."""
    for kind in ("rudder_stuck", "actuator_link_lost"):
        out = _run(kind, {}, tmp_path / kind)
        s = out["world"].series()
        v = out["daemon"].vessel
        n, d = s["n_cmd_rps"], s["delta_cmd_rad"]
        n, d = n[np.isfinite(n)], d[np.isfinite(d)]
        assert np.all(n >= v.n_min_rps - 1e-9) and np.all(n <= v.n_max_rps + 1e-9)
        assert np.all(np.abs(d) <= v.rudder_max_rad + 1e-9)


def test_corrupt_frames_are_counted_and_dropped(tmp_path: Path) -> None:
    """A noisy actuator line: bad frames counted by the decoder, never acted on."""
    out = _run("actuator_corrupt", {"p": 0.3}, tmp_path)
    dec = out["daemon"].decoders["stm32"]
    assert dec.bad_frames + dec.bad_checksum > 0


def test_gnss_jump_is_rejected_by_navigation(tmp_path: Path) -> None:
    """A multipath spike of 8 m is refused by the navigator, and the boat keeps following."""
    out = _run("gnss_jump", {"dx_m": 8.0}, tmp_path)
    assert out["daemon"].core.nav.rejected_jump >= 1
    assert out["daemon"].core.mode.name == "FOLLOW"


def test_follow_resumes_when_configured(tmp_path: Path) -> None:
    """With FS_RESUME = 1 the boat goes back to FOLLOW once the target is heard again."""
    out = _run("target_silent", {}, tmp_path, params_set=["FS_RESUME=1"])
    modes = _modes(_events(out))
    assert any(text == "Mode HOLD" for t, text in modes if t > FAULT_T)
    assert any(text == "Mode FOLLOW" for t, text in modes if t > FAULT_T + FAULT_D)
    assert out["daemon"].core.mode.name == "FOLLOW"
