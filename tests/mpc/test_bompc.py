"""BOMPC: limits at every step, failures held, and the paper's simulation case reproduced."""

from __future__ import annotations

import math

import numpy as np
import pytest
import qpsolvers
from hypothesis import given, settings
from hypothesis import strategies as st

from mpc.bompc import Bompc, BompcParams
from mpc.bompc_qp import limits, solve_travel
from mpc.guidance import Zone
from mpc.types import OwnShip, StepStatus, TargetTrack
from mpc.vessel import load_vessel
from sitl.evaluate import run_many

VESSEL = load_vessel("dtmb5415")
ZONE = Zone(500.0, 300.0, 20.0)


def _own(u: float = 7.0, n: float = 1.3, delta: float = 0.0, psi: float = 0.0) -> OwnShip:
    return OwnShip(0.0, 0.0, 0.0, psi, u, 0.0, 0.0, n, delta)


def _target(x: float = 450.0, course: float = 0.0) -> TargetTrack:
    return TargetTrack(0.0, x, 0.0, course, 7.0)


@settings(max_examples=60)
@given(
    u=st.floats(0.0, 12.0), v=st.floats(-1.0, 1.0), r=st.floats(-0.03, 0.03),
    psi=st.floats(-math.pi, math.pi), n=st.floats(VESSEL.n_min_rps, 1.99),
    delta=st.floats(-math.radians(35), math.radians(35)),
    tx=st.floats(-1500.0, 1500.0), ty=st.floats(-1500.0, 1500.0),
    course=st.floats(-math.pi, math.pi), speed=st.floats(0.0, 12.0),
    coupling=st.sampled_from(["decoupled", "joint"]), n_c=st.sampled_from([1, 3]),
)
def test_property_limits_hold_for_random_states(
    u: float, v: float, r: float, psi: float, n: float, delta: float, tx: float, ty: float,
    course: float, speed: float, coupling: str, n_c: int,
) -> None:
    """Over random states, n and δ stay in their boxes and within one step of their rates.

    Seven steps, so that the ahead/astern choice (every 3 steps) is made along the way.
    """
    ctrl = Bompc(VESSEL, ZONE, BompcParams(coupling=coupling, n_c=n_c))
    own = OwnShip(0.0, 0.0, 0.0, psi, u, v, r, n, delta)
    ctrl.reset(own)
    tgt = TargetTrack(0.0, tx, ty, course, speed)
    for k in range(7):
        prev_n, prev_d = ctrl._mem.n_cmd, ctrl._mem.d_cmd  # type: ignore[union-attr]
        sp = ctrl.step(own, tgt)
        assert VESSEL.n_min_rps - 1e-9 <= sp.n_rps <= VESSEL.n_max_rps + 1e-9
        assert abs(sp.delta_rad) <= VESSEL.rudder_max_rad + 1e-9
        assert abs(sp.n_rps - prev_n) <= VESSEL.n_rate_max_rps_s * 1.0 + 1e-9
        assert abs(sp.delta_rad - prev_d) <= VESSEL.rudder_rate_max_rad_s * 1.0 + 1e-9
        own = OwnShip(float(k + 1), own.x_m, own.y_m, own.psi_rad, own.u_mps, own.v_mps,
                      own.r_rad_s, sp.n_rps, sp.delta_rad)


def _travel_objective(p: np.ndarray, c: np.ndarray, blocks: list[tuple[float, float, float]],
                      z: np.ndarray) -> float:
    nc = z.size // len(blocks)
    l1 = sum(lam * float(np.sum(np.abs(np.diff(z[i * nc:(i + 1) * nc], prepend=prev))))
             for i, (prev, _, lam) in enumerate(blocks))
    return float(0.5 * z @ p @ z + c @ z) + l1


@settings(max_examples=80, deadline=None)
@given(
    nb=st.sampled_from([1, 2]), nc=st.sampled_from([1, 2, 3]), seed=st.integers(0, 2**32 - 1),
    lam=st.lists(st.floats(0.0, 5.0), min_size=2, max_size=2),
    prev=st.lists(st.floats(-1.0, 1.0), min_size=2, max_size=2),
    rate=st.lists(st.floats(0.05, 1.0), min_size=2, max_size=2),
)
def test_property_travel_qp_is_optimal_and_feasible(nb: int, nc: int, seed: int,
                                                    lam: list[float], prev: list[float],
                                                    rate: list[float]) -> None:
    """The L1 travel term's split QP (D22) solves min ½zᵀPz + cᵀz + Σ λ Σ|Δz| exactly.

    One block (decoupled) or two (joint: n and δ). Checked against the same objective at
    random feasible points: none is better, and the answer keeps the box (±1, the first
    move also within the rate of prev) and the rates.
    """
    rng = np.random.default_rng(seed)
    k = nb * nc
    a = rng.normal(size=(k, k))
    p = a @ a.T + 0.1 * np.eye(k)
    c = rng.normal(size=k) * 2.0
    blocks = [(prev[i], rate[i], lam[i]) for i in range(nb)]
    lb, ub = np.full(k, -1.0), np.full(k, 1.0)
    for i, (pv, rt, _) in enumerate(blocks):
        lb[i * nc], ub[i * nc] = max(-1.0, pv - rt), min(1.0, pv + rt)
    g = h = None
    if nc > 1:  # the rate rows the controller passes (used as given when every λ is 0)
        diff = np.zeros((nc - 1, nc))
        diff[np.arange(nc - 1), np.arange(1, nc)] = 1.0
        diff[np.arange(nc - 1), np.arange(nc - 1)] = -1.0
        one = np.vstack([diff, -diff])
        g = np.kron(np.eye(nb), one)
        h = np.concatenate([np.full(2 * (nc - 1), rt) for _, rt, _ in blocks])
    ctrl = Bompc(VESSEL, ZONE)
    z = solve_travel(p, c, lb, ub, g, h, blocks, ctrl._qp_solve({"qp_ms": 0.0}))
    assert np.all(z >= lb - 1e-6) and np.all(z <= ub + 1e-6)
    for i, (_, rt, _) in enumerate(blocks):
        assert np.all(np.abs(np.diff(z[i * nc:(i + 1) * nc])) <= rt + 1e-6)
    best = _travel_objective(p, c, blocks, z)
    # Random feasible points: walk from prev with moves inside the rate, clipped to the box.
    for _ in range(400):
        w = np.empty(k)
        for i, (pv, rt, _) in enumerate(blocks):
            last = pv
            for j in range(i * nc, (i + 1) * nc):
                w[j] = min(ub[j], max(lb[j], last + rng.uniform(-rt, rt)))
                last = w[j]
        assert best <= _travel_objective(p, c, blocks, w) + 1e-6
    # Staying put is always a candidate (prev is inside each block's box).
    stay = np.concatenate([np.full(nc, pv) for pv, _, _ in blocks])
    assert best <= _travel_objective(p, c, blocks, stay) + 1e-6


def test_failed_solve_holds_the_last_command() -> None:
    """A solver failure never reaches the actuators: the last command is held and flagged."""
    ctrl = Bompc(VESSEL, ZONE, BompcParams(solver="no-such-solver"))
    own = _own()
    ctrl.reset(own)
    sp = ctrl.step(own, _target())
    assert sp.status is StepStatus.HELD
    assert (sp.n_rps, sp.delta_rad) == (own.n_rps, own.delta_rad)
    assert "no-such-solver" in ctrl.last_error


def test_nan_input_holds_then_recovers() -> None:
    """A NaN in the own-ship state is held; the next good step solves again."""
    ctrl = Bompc(VESSEL, ZONE)
    own = _own()
    ctrl.reset(own)
    bad = OwnShip(0.0, 0.0, 0.0, 0.0, math.nan, 0.0, 0.0, 1.3, 0.0)
    assert ctrl.step(bad, _target()).status is StepStatus.HELD
    assert ctrl.step(own, _target()).status is StepStatus.OK


def test_far_behind_speeds_up_and_too_close_slows_down() -> None:
    """The speed QP raises n when the range is long and lowers it when inside d_opt."""
    far, near = Bompc(VESSEL, ZONE), Bompc(VESSEL, ZONE)
    own = _own(n=1.35)
    far.reset(own)
    near.reset(own)
    assert far.step(own, _target(x=700.0)).n_rps > 1.35
    assert near.step(own, _target(x=320.0)).n_rps < 1.35


def test_target_to_starboard_gives_starboard_rudder() -> None:
    """A target bearing to starboard makes the heading QP put the rudder to starboard."""
    ctrl = Bompc(VESSEL, ZONE)
    own = _own()
    ctrl.reset(own)
    sp = ctrl.step(own, TargetTrack(0.0, 400.0, 150.0, 0.0, 7.0))
    assert sp.delta_rad > 0.0


@pytest.mark.parametrize("solver", [s for s in ("daqp", "clarabel", "osqp", "proxqp", "piqp",
                                                 "quadprog")
                                    if s in qpsolvers.available_solvers])
def test_solvers_agree(solver: str) -> None:
    """Any installed qpsolvers backend gives the same first move (to solver tolerance)."""
    ref = Bompc(VESSEL, ZONE, BompcParams(solver="daqp"))
    other = Bompc(VESSEL, ZONE, BompcParams(solver=solver))
    own = _own()
    ref.reset(own)
    other.reset(own)
    a, b = ref.step(own, _target(x=600.0)), other.step(own, _target(x=600.0))
    assert b.n_rps == pytest.approx(a.n_rps, abs=2e-3)
    assert b.delta_rad == pytest.approx(a.delta_rad, abs=2e-3)


@pytest.fixture(scope="module")
def paper_square() -> dict[str, dict[str, float]]:
    """BOMPC and the PID on the paper's case, same seed and noise."""
    res = run_many("paper-square", ["bompc", "pid"])
    return {name: r.metrics for name, r in res.items()}


def test_paper_square_acceptance(paper_square: dict[str, dict[str, float]]) -> None:
    """Paper's case: settle ≤ 74 s, ≥ 99% in zone, never inside d2, no held steps."""
    b = paper_square["bompc"]
    assert b["settle_s"] <= 74.0
    assert b["in_zone_fraction"] >= 0.99
    assert b["range_min_m"] >= 300.0
    assert b["held_steps"] == 0
    assert np.isfinite(b["prop_energy_kj"])


def test_paper_square_propeller_travel_against_pid(
    paper_square: dict[str, dict[str, float]]
) -> None:
    """At most 70% of the PID's propeller travel (Σ|Δn|) on the same run."""
    b, p = paper_square["bompc"], paper_square["pid"]
    assert b["prop_travel_rps"] <= 0.7 * p["prop_travel_rps"]


def test_paper_square_range_rms_against_pid(paper_square: dict[str, dict[str, float]]) -> None:
    """A range RMS no worse than the PID's on the same run."""
    b, p = paper_square["bompc"], paper_square["pid"]
    assert b["range_rms_m"] <= p["range_rms_m"]


def test_paper_square_rudder_travel_against_pid(
    paper_square: dict[str, dict[str, float]]
) -> None:
    """At most 70% of the PID's rudder travel (Σ|Δδ|) on the same run."""
    b, p = paper_square["bompc"], paper_square["pid"]
    assert b["rudder_travel_deg"] <= 0.7 * p["rudder_travel_deg"]


def test_paper_sine_holds_the_band() -> None:
    """The paper's 2 m experiment: in the 3-7 m band ≥ 95% of the time after settling."""
    m = run_many("paper-sine", ["bompc"])["bompc"].metrics
    assert m["in_zone_fraction"] >= 0.95
    assert m["range_min_m"] >= 3.0


def test_u_turn_never_closer_than_half_d2() -> None:
    """A target reversing towards the tracker never gets closer than d2/2."""
    res = run_many("u-turn", ["bompc"])["bompc"]
    assert res.metrics["range_min_m"] >= 0.5 * res.scenario.zone.d2_m


@pytest.mark.parametrize("scenario", ["paper-square", "paper-sine", "u-turn"])
def test_limits_hold_at_every_step_of_a_scenario(scenario: str) -> None:
    """In closed loop, every command is inside the box and within the rate of the last one."""
    res = run_many(scenario, ["bompc"])["bompc"]
    s = res.series
    vessel = load_vessel(res.scenario.vessel.controller)
    per = round(res.scenario.control_period_s / res.scenario.dt_s)
    n_cmd, d_cmd = s["n_cmd_rps"][::per], s["delta_cmd_rad"][::per]
    t_c = res.scenario.control_period_s
    assert np.all(n_cmd >= vessel.n_min_rps - 1e-9) and np.all(n_cmd <= vessel.n_max_rps + 1e-9)
    assert np.all(np.abs(d_cmd) <= vessel.rudder_max_rad + 1e-9)
    assert np.all(np.abs(np.diff(n_cmd)) <= vessel.n_rate_max_rps_s * t_c + 1e-9)
    assert np.all(np.abs(np.diff(d_cmd)) <= vessel.rudder_rate_max_rad_s * t_c + 1e-9)


def test_stop_and_go_goes_astern_without_circling() -> None:
    """Behind a target that stops for two minutes: astern thrust, no circling, no collision."""
    res = run_many("stop-and-go", ["bompc"])["bompc"]
    s = res.series
    assert np.min(s["n_rps"]) < 0.0  # it used astern
    assert res.metrics["rudder_reversals"] <= 10
    assert res.metrics["range_min_m"] >= 0.5 * res.scenario.zone.d2_m


def test_stop_and_go_holds_the_range() -> None:
    """Behind a target that stops for two minutes, the range stays inside the zone."""
    res = run_many("stop-and-go", ["bompc"])["bompc"]
    assert res.metrics["in_zone_fraction"] >= 0.99


def test_one_sided_n_sensitivity_matches_the_exact_one_inside_the_ahead_box() -> None:
    """Away from the box's edges the default one-sided ∂u/∂n agrees with the complex step's
    (D29); at n_min it reads the clipped side, downwards, as the actuator does."""
    own = _own(u=7.0, n=1.3)
    moves_d = np.zeros(1)
    got = {}
    for how in ("one_sided", "exact"):
        ctrl = Bompc(VESSEL, ZONE, BompcParams(n_sensitivity=how))
        lim = limits(VESSEL, ctrl.params, own.u_mps)
        _, s_un, _, _, _ = ctrl._sensitivities(own, np.full(1, 1.3), moves_d, 10, lim)
        got[how] = s_un[:10, 0]
        if how == "one_sided":
            _, at_min, _, _, _ = ctrl._sensitivities(own, np.full(1, lim.n_min), moves_d, 10,
                                                     lim)
    assert np.all(got["exact"] > 0.0)
    np.testing.assert_allclose(got["one_sided"], got["exact"], rtol=0.02)
    assert np.allclose(at_min[:10, 0], 0.0)


def test_n_sensitivity_setting_is_checked() -> None:
    """A misspelt n_sensitivity is a one-line error naming it."""
    with pytest.raises(ValueError, match="n_sensitivity"):
        BompcParams(n_sensitivity="central")
