"""Failsafes: every row of the table × every mode, and each one raised, acted on and cleared.

The first tests walk the table itself (no I/O). The rest drive the daemon's core with
synthetic driver messages on a simulated clock: a boat running north with both antennas,
a target ahead on AIS, the board's feedback, a ground station's heartbeat. Each failsafe
is triggered by withholding its input, and must announce, take its action, and clear.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import pytest

from autopilot.failsafes import TABLE, Action, FailsafeMonitor, Health, Settings
from autopilot.modes import ModeNumber
from drivers.messages import ActuatorFeedback
from tests.helpers.rig import Rig

HEALTHY = Health(now_s=100.0, fix_age_s=0.1, fix_degraded=False, heading_age_s=0.1,
                 target_age_s=0.5, actuator_age_s=0.05, actuator_fault=False, gcs_age_s=0.5,
                 gcs_seen=True, controller_failures=0)
TRIGGERS = {
    "GNSS": {"fix_age_s": 5.0, "heading_age_s": 5.0},
    "GNSS Degraded": {"fix_degraded": True},
    "GNSS Conflict": {"fix_conflict": True},
    "Heading": {"heading_age_s": 5.0},
    "Target": {"target_age_s": 60.0},
    "Actuator": {"actuator_age_s": 5.0},
    "GCS": {"gcs_age_s": 60.0},
    "Controller": {"controller_failures": 3},
}


def test_every_row_has_a_trigger() -> None:
    """The table and this test agree on the failsafes there are."""
    assert {fs.name for fs in TABLE} == set(TRIGGERS)


@pytest.mark.parametrize("mode", list(ModeNumber))
@pytest.mark.parametrize("name", list(TRIGGERS))
def test_table_row_raises_acts_in_its_modes_and_clears(name: str, mode: ModeNumber) -> None:
    """Each row raises on its condition, holds only in its modes, and clears after 1 s good."""
    mon = FailsafeMonitor()
    s = Settings()
    assert mon.update(HEALTHY, s) == []
    bad = replace(HEALTHY, **TRIGGERS[name])  # type: ignore[arg-type]
    raised = [e for e in mon.update(bad, s) if e.raised]
    assert name in [e.name for e in raised]
    ev = next(e for e in raised if e.name == name)
    assert ev.message == f"{name} Failsafe"
    row = next(fs for fs in TABLE if fs.name == name)
    acts = row.action(s) is Action.HOLD and mode in row.applies_in
    assert (name in mon.holding(mode, s)) == acts
    assert mon.update(replace(HEALTHY, now_s=100.5), s) == []  # not yet: 1 s of good
    cleared = mon.update(replace(HEALTHY, now_s=101.6), s)
    assert f"{name} Failsafe Cleared" in [e.message for e in cleared]
    assert not mon.active


def test_gcs_action_none_only_warns() -> None:
    """With FS_GCS_ACT = 0 a lost ground station is announced but holds nothing."""
    mon = FailsafeMonitor()
    s = Settings(gcs_action=Action.WARN)
    mon.update(replace(HEALTHY, gcs_age_s=60.0), s)
    assert mon.is_active("GCS")
    assert mon.holding(ModeNumber.FOLLOW, s) == []


def test_gcs_never_seen_is_not_a_failsafe() -> None:
    """A boat that never had a ground station does not raise the GCS failsafe."""
    mon = FailsafeMonitor()
    mon.update(replace(HEALTHY, gcs_seen=False, gcs_age_s=math.inf), Settings())
    assert not mon.is_active("GCS")


# ---- the core on a simulated clock -------------------------------------------------------------
def test_arming_refused_without_inputs_then_accepted() -> None:
    """Before any fix and board feedback arming is refused with the reasons; later accepted."""
    rig = Rig()
    rig.inputs.update(gnss=False, board=False)
    rig.run(3.0)
    ok, why = rig.core.request_arm(True, force=False)
    assert not ok and "no GNSS fix" in why and "no actuator link" in why
    assert any(t.startswith("PreArm:") for t in rig.texts)
    rig.inputs.update(gnss=True, board=True)
    rig.run(3.0)
    assert rig.core.request_arm(True, force=False) == (True, "")


def test_follow_refused_without_target() -> None:
    """FOLLOW needs a target; without one the mode change is refused and said why."""
    rig = Rig()
    rig.inputs["target"] = False
    rig.run(5.0)
    ok, why = rig.core.request_mode(int(ModeNumber.FOLLOW))
    assert not ok and "target" in why


@pytest.mark.parametrize(
    ("inp", "name", "limit_s"),
    [("gnss", "GNSS", 1.5 + 1.0), ("target", "Target", 10.0 + 1.0),
     ("board", "Actuator", 1.0 + 1.0), ("gcs", "GCS", 10.0 + 1.0)],
)
def test_lost_input_raises_holds_and_clears(inp: str, name: str, limit_s: float) -> None:
    """Withholding an input raises its failsafe within timeout + T_c, holds, then clears."""
    rig = Rig()
    rig.engage()
    rig.texts.clear()
    rig.inputs[inp] = False
    t_off = rig.t
    raised_at = None
    for _ in range(30):
        rig.run(1.0)
        if f"{name} Failsafe" in rig.texts:
            raised_at = rig.t
            break
    assert raised_at is not None, rig.texts
    assert raised_at - t_off <= limit_s + 1e-6
    assert rig.core.mode.number is ModeNumber.HOLD
    later = rig.core.setpoint(rig.t + 1.0)  # slewed to stop within the propeller's rate
    assert (later.n_rps, later.rudder_rad) == (0.0, 0.0)
    rig.inputs[inp] = True
    rig.run(5.0)
    assert f"{name} Failsafe Cleared" in rig.texts
    assert rig.core.mode.number is ModeNumber.HOLD  # FS_RESUME = 0: stays in HOLD


def test_gnss_timeouts_raised_at_run_time_ride_out_a_gap() -> None:
    """FS_GNSS_TMO and FS_HDG_TMO set to 5 s in FOLLOW: a 3 s GNSS gap keeps the position
    valid and the boat following, with no failsafe (navigation takes the new timeouts)."""
    rig = Rig()
    rig.engage()
    assert rig.params.set("FS_GNSS_TMO", 5.0) == (True, "")
    assert rig.params.set("FS_HDG_TMO", 5.0) == (True, "")
    rig.run(2.0)
    rig.inputs["gnss"] = False
    rig.run(3.0)
    report = rig.core.last_report
    assert report is not None and report.own is not None
    assert rig.core.mode.number is ModeNumber.FOLLOW and not report.failsafes
    assert report.command.setpoint is not None


def test_resume_follow_when_configured() -> None:
    """With FS_RESUME = 1, FOLLOW comes back once the failsafe that stopped it clears."""
    rig = Rig(resume=True)
    rig.engage()
    rig.inputs["target"] = False
    rig.run(15.0)
    assert rig.core.mode.number is ModeNumber.HOLD
    rig.inputs["target"] = True
    rig.run(6.0)
    assert "Target Failsafe Cleared" in rig.texts
    assert rig.core.mode.number is ModeNumber.FOLLOW


def test_gcs_loss_warns_only_when_configured() -> None:
    """FS_GCS_ACT = 0: losing the ground station is announced and FOLLOW carries on."""
    rig = Rig(gcs_action=0)
    rig.engage()
    rig.inputs["gcs"] = False
    rig.run(15.0)
    assert "GCS Failsafe" in rig.texts
    assert rig.core.mode.number is ModeNumber.FOLLOW


def test_controller_fault_holds() -> None:
    """Three held controller steps in a row (a solver that fails) raise the failsafe: HOLD."""
    rig = Rig()
    rig.engage()
    rig.core.controller.params = replace(rig.core.controller.params,  # type: ignore[attr-defined]
                                         solver="no-such-solver")
    rig.core._params_dirty = False
    rig.run(5.0)
    assert "Controller Failsafe" in rig.texts
    assert rig.core.mode.number is ModeNumber.HOLD


def test_pid_baseline_trips_the_controller_failsafe() -> None:
    """The PID baseline's held steps (a non-finite output) raise the Controller failsafe too."""
    rig = Rig(controller="pid")
    rig.engage()
    pid: Any = rig.core.controller
    pid.design = replace(pid.design, kp_heading=math.nan)
    rig.run(5.0)
    assert "Controller Failsafe" in rig.texts
    assert rig.core.mode.number is ModeNumber.HOLD


def test_stuck_rudder_raises_actuator_failsafe() -> None:
    """Feedback that disagrees with the setpoint for 3 s (a stuck rudder) is a fault: HOLD."""
    rig = Rig()
    rig.engage()
    rig.inputs["board"] = False
    rig.core.on_actuator_feedback(ActuatorFeedback(t=rig.t, n_rps=0.0, rudder_rad=0.0,
                                                   supply_v=12.0, faults=0, armed=True))
    stuck = math.radians(20.0)
    for _ in range(40):
        rig.run(0.2)
        sp = rig.core.setpoint(rig.t)
        rig.core.on_actuator_feedback(ActuatorFeedback(t=rig.t, n_rps=sp.n_rps,
                                                       rudder_rad=stuck, supply_v=12.0,
                                                       faults=0, armed=True))
    assert "Actuator Failsafe" in rig.texts
    assert rig.core.mode.number is ModeNumber.HOLD


def test_disarmed_setpoints_are_stop_and_centre() -> None:
    """Disarmed, every setpoint is n = 0, δ = 0 with the armed flag clear."""
    rig = Rig()
    rig.run(5.0)
    sp = rig.core.setpoint(rig.t)
    assert (sp.n_rps, sp.rudder_rad, sp.armed) == (0.0, 0.0, False)


def test_manual_sticks_follow_mavlink_axes() -> None:
    """MANUAL_CONTROL: y right and r clockwise (negative) both put the rudder to starboard."""
    rig = Rig()
    rig.run(5.0)
    assert rig.core.request_arm(True, force=False)[0]
    assert rig.core.request_mode(int(ModeNumber.MANUAL))[0]
    t = rig.t
    for y, r in ((0.5, 0.0), (0.0, -0.5)):
        rig.core.manual_control(0.3, y, 0.0, r, 255, t)
        sp = rig.core.setpoint(t + 0.5)  # fresh input (MANUAL stops after 1 s without)
        assert sp.rudder_rad > 0.0 and sp.n_rps > 0.0
        t += 0.6
