"""The adaptive-PID baseline: limits, angle wrapping, schedule, anti-windup, the factory."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mpc.controllers import build_controller
from mpc.guidance import GuidanceParams, Zone, desired_heading, desired_speed
from mpc.pid import AdaptivePid, PidGains, design_pid, rate_box
from mpc.types import OwnShip, StepStatus, TargetTrack
from mpc.vessel import list_vessels, load_vessel

VESSEL_NAME = "dtmb5415" if "dtmb5415" in list_vessels() else "kvlcc2_l7"
VESSEL = load_vessel(VESSEL_NAME)
L = VESSEL.lpp_m
ZONE = Zone(d1_m=3.5 * L, d2_m=2.1 * L, d_t_m_per_rad=0.1 * L)
U_REF = VESSEL.service_speed_mps
EPS = 1e-9


def _own(psi: float = 0.0, u: float = U_REF, n: float | None = None, delta: float = 0.0,
         x: float = -2.8 * L, y: float = 0.0, r: float = 0.0) -> OwnShip:
    n_rps = 0.5 * (VESSEL.n_min_rps + VESSEL.n_max_rps) if n is None else n
    return OwnShip(0.0, x, y, psi, u, 0.0, r, n_rps, delta)


def _target(course: float = 0.0, speed: float = 0.8 * U_REF) -> TargetTrack:
    return TargetTrack(0.0, 0.0, 0.0, course, speed)


@pytest.fixture(scope="module")
def pid() -> AdaptivePid:
    """One PID for the module (the design is cached per vessel)."""
    return AdaptivePid(VESSEL, ZONE)


def test_design_from_the_model_is_sane() -> None:
    """The Nomoto fit and surge step give positive K, T, gains and a monotone feedforward."""
    d = design_pid(VESSEL)
    assert d.nomoto_k_per_s > 0 and d.nomoto_t_s > 0 and d.surge_time_constant_s > 0
    assert d.kp_heading > 0 and d.kd_heading_s >= 0 and d.ki_heading_per_s > 0
    assert d.kp_speed_rps_per_mps > 0 and d.ki_speed_rps_per_m > 0
    assert all(b >= a for a, b in zip(d.ff_n_rps, d.ff_n_rps[1:], strict=False))
    assert VESSEL.n_min_rps <= d.n_ref_rps <= VESSEL.n_max_rps


def test_rate_box_combines_box_and_rate() -> None:
    """The feasible set is [max(lo, prev − rate·T), min(hi, prev + rate·T)]."""
    assert rate_box(0.0, -1.0, 1.0, 0.2, 1.0) == (-0.2, 0.2)
    assert rate_box(0.9, -1.0, 1.0, 0.2, 1.0) == pytest.approx((0.7, 1.0))
    assert rate_box(3.0, -1.0, 1.0, 0.2, 1.0) == (1.0, 1.0)  # outside: the box wins


angles = st.floats(-math.pi, math.pi, allow_nan=False)


@given(
    psi=angles, u=st.floats(0.0, 1.6 * U_REF), r=st.floats(-0.05, 0.05),
    x=st.floats(-20 * L, 20 * L), y=st.floats(-20 * L, 20 * L),
    n0=st.floats(VESSEL.n_min_rps, VESSEL.n_max_rps),
    d0=st.floats(-VESSEL.rudder_max_rad, VESSEL.rudder_max_rad),
    course=angles, speed=st.floats(0.0, 1.5 * U_REF), steps=st.integers(1, 4),
)
def test_property_outputs_respect_box_and_rate(
    psi: float, u: float, r: float, x: float, y: float, n0: float, d0: float, course: float,
    speed: float, steps: int,
) -> None:
    """For random states the commands stay in the box and move at most one rate step."""
    ctrl = AdaptivePid(VESSEL, ZONE)
    own = _own(psi=psi, u=u, n=n0, delta=d0, x=x, y=y, r=r)
    ctrl.reset(own)
    n_prev, d_prev = n0, d0
    for k in range(steps):
        sp = ctrl.step(_own(psi=psi + 0.1 * k, u=u, n=n_prev, delta=d_prev, x=x, y=y, r=r),
                       _target(course, speed))
        assert sp.status is StepStatus.OK
        assert VESSEL.n_min_rps - EPS <= sp.n_rps <= VESSEL.n_max_rps + EPS
        assert abs(sp.delta_rad) <= VESSEL.rudder_max_rad + EPS
        assert abs(sp.n_rps - n_prev) <= VESSEL.n_rate_max_rps_s * ctrl.dt_s + EPS
        assert abs(sp.delta_rad - d_prev) <= VESSEL.rudder_rate_max_rad_s * ctrl.dt_s + EPS
        n_prev, d_prev = sp.n_rps, sp.delta_rad


def test_heading_error_is_wrapped(pid: AdaptivePid) -> None:
    """Heading 179° with the target bearing −179° is a 2° turn to starboard, not 358° to port."""
    psi = math.radians(179.0)
    bearing = math.radians(-179.0)
    own = _own(psi=psi, x=0.0, y=0.0)
    tgt = TargetTrack(0.0, 400.0 * math.cos(bearing), 400.0 * math.sin(bearing), bearing, 5.0)
    pid.reset(own)
    sp = pid.step(own, tgt)
    assert sp.detail["heading_error_rad"] == pytest.approx(math.radians(2.0), abs=1e-6)
    assert sp.delta_rad > 0.0  # positive rudder turns to starboard (heading increases)


def test_same_guidance_as_bompc(pid: AdaptivePid) -> None:
    """The PID reports the desired heading and speed of mpc.guidance for the same inputs."""
    own, tgt = _own(psi=0.3, y=50.0), _target(0.2)
    pid.reset(own)
    sp = pid.step(own, tgt)
    g = GuidanceParams()
    assert sp.desired_heading_rad == pytest.approx(
        float(desired_heading(g, own.x_m, own.y_m, tgt.x_m, tgt.y_m, tgt.course_rad)))
    u_h, rng, d_b = desired_speed(g, ZONE, own.x_m, own.y_m, own.psi_rad, tgt.x_m, tgt.y_m,
                                  tgt.course_rad, tgt.speed_mps)
    assert sp.desired_speed_mps == pytest.approx(float(u_h))
    assert sp.range_m == pytest.approx(float(rng)) and sp.d_opt_m == pytest.approx(float(d_b))


def test_schedule_is_inverse_square_of_speed(pid: AdaptivePid) -> None:
    """Gains scale as (U_ref/U)², clamped to [schedule_min, schedule_max]."""
    assert pid.schedule(U_REF) == pytest.approx(1.0)
    assert pid.schedule(2.0 * U_REF) == pytest.approx(0.25)
    assert pid.schedule(0.8 * U_REF) == pytest.approx(1.0 / 0.64)
    assert pid.schedule(0.0) == pid.gains.schedule_max


def test_anti_windup_releases_the_rudder_at_once() -> None:
    """After a long saturated turn, reversing the error brings the rudder off the stop."""
    ctrl = AdaptivePid(VESSEL, ZONE)
    own = _own(psi=0.0, x=0.0, y=0.0)
    ctrl.reset(own)
    b = math.radians(150.0)  # target on the starboard quarter: the rudder goes hard over
    starboard = TargetTrack(0.0, 400.0 * math.cos(b), 400.0 * math.sin(b), b, 5.0)
    delta = 0.0
    for _ in range(60):
        sp = ctrl.step(_own(psi=0.0, x=0.0, y=0.0, delta=delta), starboard)
        delta = sp.delta_rad
    assert delta == pytest.approx(VESSEL.rudder_max_rad)
    assert abs(sp.detail["i_delta_rad"]) < 0.5 * VESSEL.rudder_max_rad  # held, not wound up
    port = TargetTrack(0.0, 400.0 * math.cos(-b), 400.0 * math.sin(-b), -b, 5.0)
    sp = ctrl.step(_own(psi=0.0, x=0.0, y=0.0, delta=delta), port)
    assert sp.delta_rad == pytest.approx(delta - VESSEL.rudder_rate_max_rad_s * ctrl.dt_s)


def test_non_finite_input_holds_the_last_command(pid: AdaptivePid) -> None:
    """A NaN in the inputs gives the last command back, flagged HELD."""
    own = _own()
    pid.reset(own)
    first = pid.step(own, _target())
    held = pid.step(_own(psi=math.nan), _target())
    assert held.status is StepStatus.HELD
    assert (held.n_rps, held.delta_rad) == (first.n_rps, first.delta_rad)
    assert pid.failures == 1
    pid.step(_own(psi=math.nan), _target())
    assert pid.failures == 2
    assert pid.step(own, _target()).status is StepStatus.OK and pid.failures == 0


def test_non_finite_output_is_held_and_counted(pid: AdaptivePid) -> None:
    """A gain gone NaN never reaches the actuators: the step is HELD and counted a failure."""
    own = _own()
    pid.reset(own)
    first = pid.step(own, _target())
    pid.design = replace(pid.design, kp_heading=math.nan)
    for k in range(1, 4):
        held = pid.step(own, _target())
        assert held.status is StepStatus.HELD and pid.failures == k
        assert (held.n_rps, held.delta_rad) == (first.n_rps, first.delta_rad)


def test_build_controller_pid_and_errors() -> None:
    """The factory builds the PID with overrides; unknown names give one-line errors."""
    ctrl = build_controller(" PID", VESSEL, ZONE, speed_speedup=2.0, dt_s=1.0)
    assert isinstance(ctrl, AdaptivePid) and ctrl.gains == PidGains(speed_speedup=2.0)
    with pytest.raises(ValueError, match="unknown controller 'lqr'") as info:
        build_controller("lqr", VESSEL, ZONE)
    assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match="no parameter 'kp'"):
        build_controller("pid", VESSEL, ZONE, kp=1.0)
