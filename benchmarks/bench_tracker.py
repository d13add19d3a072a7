"""The target tracker alone on scenario tracks: forecast error, consistency, track losses.

For each scenario and seed, the scenario's target sensor (sitl.target.TargetSensor: its
rate and noise; radar polar about own ship) observes the scenario's target track; own ship
follows the target's own path ``start.range_m`` behind it (as a tracker keeping station
astern). Reports inside the scenario's ``target_silent`` faults are dropped. Three trackers
take the same reports:

- ``old``: the single-model Singer filter (mpc.target_filter.TargetFilter) with the
  evaluator's former noise model, forecast by Eq. 4 (mpc.target_filter.predict_target): the
  filter before the tracker work, the baseline;
- ``singer``: the same filter as the daemon runs it by default (mpc.tracker.SingerTracker
  with mpc.tracker.singer_params: its radar rule, a restart keeps the velocity, restarts
  within half the Target timeout), forecast by its own model;
- ``imm``: mpc.tracker (CV + CT IMM, polar radar model), forecast by its own models;
- ``singer+weave``, ``imm+weave`` (``--weave``): the same filters, their forecasts turned
  along the weave fitted to their course history (mpc.weave, as `TargetFeed(weave=True)`
  does); the filters' states, and so their NEES, restarts and losses, are theirs.

With ``--bound``, two forecasts that no tracker can make, as yardsticks for what the reports
allow: ``truth-cv`` holds straight on from the target's true position and velocity at the
time of the newest report that came through (a tracker with no noise and no lag, which
knows of a turn only once it is in its reports), and ``truth-ct`` the same with the true
turn rate at that time. Inside a dropout both coast from the last report before it; what
separates them there is whether the turn was known before the target fell silent. They are
scored at every epoch after the first report, a filter's rows only at epochs where it has a
track (the old filter and the IMM have one at every scored epoch of radar-sparse and the
zig-zag, so there their ratios to the yardsticks are over the same epochs).

At every second from ``SKIP_S`` on it records the position error of the forecast 1, 5, 10
and 30 s ahead against the truth, and the NEES of the position-velocity estimate (4 dof).
It prints, per scenario and tracker: forecast RMS at each horizon, the NEES averaged over
the seeds and the run against its 95% band (chi-square, 4·M dof over M seeds), the share of
epochs whose M-seed average lies in that band, track restarts, restarts that reported a
speed under 0.5 m/s (a made-up stop), and seconds with no track outside the dropouts.

    .venv/bin/python -m benchmarks.bench_tracker [--seeds 10] [--scenario NAME ...]
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from mpc.target_filter import TargetFilter, TargetFilterParams, predict_target
from mpc.tracker import (
    STOPPED_SPEED_MPS,
    ImmTracker,
    Measurement,
    SingerTracker,
    SourceNoise,
    TrackerParams,
    ais_velocity_cov,
    singer_params,
)
from mpc.weave import WeaveForecaster
from sitl.scenario import Scenario, load_scenario
from sitl.target import TargetSensor, TargetTrajectory

HORIZONS_S = (1, 5, 10, 30)
SKIP_S = 20.0
"""Epochs before this are the tracks' start-up and are not scored."""
DEFAULT_SCENARIOS = ("zigzag", "radar-sparse", "paper-square", "straight")
DROPOUT_KINDS = ("target_silent", "target_outage")


@dataclass
class Score:
    """One tracker's record over the runs of one scenario."""

    err: dict[int, list[float]] = field(default_factory=lambda: {h: [] for h in HORIZONS_S})
    err_clear: list[float] = field(default_factory=list)
    """The 10 s-ahead errors of forecasts made outside the dropouts (and the sweep after)."""
    nees: list[NDArray[np.float64]] = field(default_factory=list)
    """Per seed: the NEES at each scored epoch (NaN where no track)."""
    restarts: int = 0
    zero_speed_restarts: int = 0
    lost_s: float = 0.0
    """Seconds with no track at a scored epoch, outside the dropouts."""

    def rms(self, h: int) -> float:
        e = np.asarray(self.err[h])
        return float(np.sqrt(np.mean(e**2))) if e.size else math.nan

    def rms_clear(self) -> float:
        """10 s-ahead RMS of the forecasts made outside the dropouts."""
        e = np.asarray(self.err_clear)
        return float(np.sqrt(np.mean(e**2))) if e.size else math.nan

    def nees_summary(self) -> tuple[float, float, float, float]:
        """(mean NEES, band low, band high, share of epochs in the band) over M seeds."""
        m = len(self.nees)
        arr = np.vstack(self.nees)
        with warnings.catch_warnings():  # an epoch with no track on any seed is NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            avg = np.nanmean(arr, axis=0)
        lo, hi = chi2.ppf(0.025, 4 * m) / m, chi2.ppf(0.975, 4 * m) / m
        ok = np.isfinite(avg)
        inside = float(np.mean((avg[ok] >= lo) & (avg[ok] <= hi))) if ok.any() else math.nan
        return float(np.nanmean(avg)), float(lo), float(hi), inside


def _dropouts(sc: Scenario) -> list[tuple[float, float]]:
    return [(f.time_s, f.time_s + f.duration_s) for f in sc.faults if f.kind in DROPOUT_KINDS]


def _own_xy(traj: TargetTrajectory, t: float, behind_m: float) -> tuple[float, float]:
    """Own ship on the target's own path, behind_m behind it (its position that long ago)."""
    st = traj.state(t)
    lag = behind_m / max(st.speed_mps, 0.5)
    back = traj.state(t - lag)
    return back.x_m, back.y_m


def _course(vn: float, ve: float) -> float | None:
    """A track's course, None below `STOPPED_SPEED_MPS` (as TargetFeed takes it)."""
    return math.atan2(ve, vn) if math.hypot(vn, ve) >= STOPPED_SPEED_MPS else None


def _weave_epoch(w: WeaveForecaster, score: Score, fc: object, course: float | None,
                 future: dict[int, object], in_drop: bool) -> None:
    """Score a filter's forecast turned along its weave (the filter's own where none)."""
    if course is not None:
        fc = w.apply(fc, course)  # type: ignore[arg-type]
    _score_forecast(score, fc, future, in_drop)


def _score_forecast(score: Score, fc: object, future: dict[int, object],
                    in_drop: bool) -> None:
    """A forecast's error at each horizon (and at 10 s outside the dropouts)."""
    for h, st in future.items():
        score.err[h].append(math.hypot(fc.x_m[h] - st.x_m,  # type: ignore[attr-defined]
                                       fc.y_m[h] - st.y_m))  # type: ignore[attr-defined]
        if h == 10 and not in_drop:
            score.err_clear.append(score.err[h][-1])


@dataclass
class _Path:
    """A forecast as `_score_forecast` reads it: positions at whole seconds ahead."""

    x_m: list[float]
    y_m: list[float]


def _truth_forecast(traj: TargetTrajectory, t_report: float, t_now: float, steps: int,
                    *, turn: bool) -> _Path:
    """The target's true state at ``t_report`` carried on at constant speed (and, with
    ``turn``, constant turn rate), sampled at ``t_now`` + 0..steps s."""
    st = traj.state(t_report)
    w = st.turn_rate_rad_s if turn else 0.0
    xs, ys = [], []
    for k in range(steps + 1):
        tau = t_now + k - t_report
        if abs(w) > 1e-9:
            r = st.speed_mps / w
            c = st.course_rad + w * tau
            xs.append(st.x_m + r * (math.sin(c) - math.sin(st.course_rad)))
            ys.append(st.y_m - r * (math.cos(c) - math.cos(st.course_rad)))
        else:
            xs.append(st.x_m + st.speed_mps * math.cos(st.course_rad) * tau)
            ys.append(st.y_m + st.speed_mps * math.sin(st.course_rad) * tau)
    return _Path(xs, ys)


def run_one(sc: Scenario, seed: int, old: Score, imm: Score,
            params: TrackerParams | None = None, *, forecasts: bool = True,
            singer: Score | None = None, weave: tuple[Score, Score] | None = None,
            bound: tuple[Score, Score] | None = None) -> None:
    """One seed of one scenario: the trackers on the same reports (``forecasts`` False:
    NEES, restarts and losses only; ``singer`` None: the old filter and the IMM only;
    ``weave``: (singer+weave, imm+weave) scores, which need ``singer`` and ``forecasts``;
    ``bound``: (truth-cv, truth-ct) scores, which need ``forecasts``)."""
    spec = sc.target_source
    traj = TargetTrajectory(sc.target, sc.duration_s + max(HORIZONS_S) + 60.0)
    rng = np.random.default_rng(seed)
    sensor = TargetSensor(spec, traj, rng)
    drops = _dropouts(sc)
    behind = sc.start.range_m
    noise = SourceNoise.for_source(spec.kind, position_std_m=spec.position_sigma_m,
                                   range_std_m=spec.range_sigma_m,
                                   bearing_std_rad=spec.bearing_sigma_rad,
                                   velocity_std_mps=spec.velocity_sigma_mps)
    f_old = TargetFilter(TargetFilterParams(
        pos_std_m=max(math.hypot(spec.position_sigma_m, spec.range_sigma_m), 0.01),
        vel_std_mps=max(spec.velocity_sigma_mps, 0.01)))
    f_imm = ImmTracker(params)
    f_sng = SingerTracker(singer_params(spec.kind, noise, sensor.period_s))
    sng_restarts = 0
    w_sng, w_imm = WeaveForecaster(), WeaveForecaster()
    nees_old: list[float] = []
    nees_imm: list[float] = []
    nees_sng: list[float] = []
    last_resets = 0
    last_restarts = 0
    t_report: float | None = None  # the newest report that came through
    t_end = sc.duration_s
    for t_int in range(int(t_end) + 1):
        t = float(t_int)
        for t_fix in sensor.due(t):
            if any(a <= t_fix < b for a, b in drops):
                continue
            ox, oy = _own_xy(traj, t_fix, behind)
            fix = sensor.observe(t_fix, ox, oy)
            t_report = t_fix
            _feed_old(f_old, fix, spec, ox, oy)
            meas = _measurement(fix, spec, noise, ox, oy)
            if f_imm.update(meas) and weave is not None:
                e = f_imm.estimate(t_fix)
                w_imm.follow(t_fix, None if e is None else _course(float(e.x[2]), float(e.x[3])),
                             f_imm.counts.restarts)
            if singer is not None and f_sng.update(meas) and weave is not None:
                tr_w = f_sng.target_track(t_fix)
                w_sng.follow(t_fix, None if tr_w is None or tr_w.speed_mps < STOPPED_SPEED_MPS
                             else tr_w.course_rad, f_sng.counts.restarts)
        if f_old.resets > last_resets:
            old.restarts += f_old.resets - last_resets
            last_resets = f_old.resets
            tr = f_old.track(t)
            if tr is not None and tr.speed_mps < 0.5:
                old.zero_speed_restarts += 1
        if f_imm.counts.restarts > last_restarts:
            imm.restarts += f_imm.counts.restarts - last_restarts
            last_restarts = f_imm.counts.restarts
            est = f_imm.estimate(t)
            if est is not None and est.speed_mps < 0.5:
                imm.zero_speed_restarts += 1
        if singer is not None and f_sng.counts.restarts > sng_restarts:
            singer.restarts += f_sng.counts.restarts - sng_restarts
            sng_restarts = f_sng.counts.restarts
            tr_s = f_sng.target_track(t)
            if tr_s is not None and tr_s.speed_mps < 0.5:
                singer.zero_speed_restarts += 1
        if t < SKIP_S or t + max(HORIZONS_S) > t_end + max(HORIZONS_S):
            continue
        truth = traj.state(t)
        tv = np.array([truth.x_m, truth.y_m, truth.speed_mps * math.cos(truth.course_rad),
                       truth.speed_mps * math.sin(truth.course_rad)])
        in_drop = any(a <= t < b + sensor.period_s for a, b in drops)
        future = {h: traj.state(t + h) for h in HORIZONS_S} if forecasts else {}
        # old
        tr = f_old.track(t)
        if tr is None:
            nees_old.append(math.nan)
            old.lost_s += 0.0 if in_drop else 1.0
        else:
            pred = predict_target(tr, max(HORIZONS_S), 1.0)
            for h in future:
                old.err[h].append(math.hypot(pred.x_m[h] - future[h].x_m,
                                             pred.y_m[h] - future[h].y_m))
                if h == 10 and not in_drop:
                    old.err_clear.append(old.err[h][-1])
            x_o, p_o = f_old._predict(max(0.0, t - f_old.last_update_s))
            d = tv - x_o[:4]
            nees_old.append(float(d @ np.linalg.solve(p_o[:4, :4], d)))
        # singer, as the daemon runs it
        if singer is not None:
            if f_sng.target_track(t) is None:
                _epoch(singer, nees_sng, in_drop)
            else:
                x_s, p_s = f_sng.filter.state_at(t)
                fc_s = f_sng.forecast(t, max(HORIZONS_S), 1.0) if forecasts else None
                _epoch(singer, nees_sng, in_drop, tv, x_s[:4], p_s[:4, :4], fc_s, future,
                       coasting=t - f_sng.last_update_s > 1.5 * sensor.period_s)
                if weave is not None:
                    _weave_epoch(w_sng, weave[0], fc_s, _course(float(x_s[2]), float(x_s[3])),
                                 future, in_drop)
        # imm
        est = f_imm.estimate(t)
        if est is None:
            _epoch(imm, nees_imm, in_drop)
        else:
            fc_i = f_imm.forecast(t, max(HORIZONS_S), 1.0) if forecasts else None
            _epoch(imm, nees_imm, in_drop, tv, est.x[:4], est.cov[:4, :4], fc_i, future,
                   coasting=est.coasting)
            if weave is not None:
                _weave_epoch(w_imm, weave[1], fc_i, _course(float(est.x[2]), float(est.x[3])),
                             future, in_drop)
        if bound is not None and t_report is not None:
            for b_score, turn in zip(bound, (False, True), strict=True):
                _score_forecast(b_score, _truth_forecast(traj, t_report, t, max(HORIZONS_S),
                                                         turn=turn), future, in_drop)
    old.nees.append(np.array(nees_old))
    imm.nees.append(np.array(nees_imm))
    if singer is not None:
        singer.nees.append(np.array(nees_sng))


def _epoch(score: Score, nees: list[float], in_drop: bool,
           truth: NDArray[np.float64] | None = None, x: NDArray[np.float64] | None = None,
           cov: NDArray[np.float64] | None = None, fc: object = None,
           future: dict[int, object] | None = None, *, coasting: bool = False) -> None:
    """One scored epoch of a tracker with its own forecast: no track (``x`` None) or the
    forecast's errors at each horizon, the NEES of [x, y, v_n, v_e], and a coast."""
    if x is None or truth is None or cov is None:
        nees.append(math.nan)
        score.lost_s += 0.0 if in_drop else 1.0
        return
    _score_forecast(score, fc, future or {}, in_drop)
    d = truth - x
    nees.append(float(d @ np.linalg.solve(cov, d)))
    if coasting and not in_drop:
        score.lost_s += 1.0


def _feed_old(f: TargetFilter, fix: object, spec: object, ox: float, oy: float) -> None:
    """A fix into the old filter exactly as the evaluator used to give it."""
    pos_std = None
    if spec.bearing_sigma_rad > 0.0:  # type: ignore[attr-defined]
        rng_fix = math.hypot(fix.x_m - ox, fix.y_m - oy)  # type: ignore[attr-defined]
        pos_std = math.hypot(spec.range_sigma_m,  # type: ignore[attr-defined]
                             rng_fix * spec.bearing_sigma_rad,  # type: ignore[attr-defined]
                             spec.position_sigma_m)  # type: ignore[attr-defined]
    f.update(fix.t_s, fix.x_m, fix.y_m, fix.vel_n_mps, fix.vel_e_mps,  # type: ignore[attr-defined]
             pos_std_m=pos_std)


def _measurement(fix: object, spec: object, noise: SourceNoise, ox: float,
                 oy: float) -> Measurement:
    """A fix as the tracker's measurement model for its source."""
    f: object = fix
    vn, ve = f.vel_n_mps, f.vel_e_mps  # type: ignore[attr-defined]
    vel: dict[str, object] = {}
    if vn is not None and ve is not None:
        if spec.kind == "ais":  # type: ignore[attr-defined]
            cov = ais_velocity_cov(math.hypot(vn, ve), math.atan2(ve, vn), noise.vel_std_mps)
        else:
            cov = ((noise.vel_std_mps**2, 0.0), (0.0, noise.vel_std_mps**2))
        vel = {"vel_n_mps": vn, "vel_e_mps": ve, "vel_cov": cov}
    if spec.kind == "radar":  # type: ignore[attr-defined]
        dx, dy = f.x_m - ox, f.y_m - oy  # type: ignore[attr-defined]
        return Measurement(f.t_s, range_m=math.hypot(dx, dy),  # type: ignore[attr-defined]
                           bearing_rad=math.atan2(dy, dx), own_x_m=ox, own_y_m=oy,
                           range_std_m=noise.range_std_m,
                           bearing_std_rad=noise.bearing_std_rad, **vel)  # type: ignore[arg-type]
    return Measurement(f.t_s, x_m=f.x_m, y_m=f.y_m,  # type: ignore[attr-defined]
                       pos_std_m=noise.position_std_m, **vel)  # type: ignore[arg-type]


def score(name: str, seeds: int | Sequence[int],
          params: TrackerParams | None = None) -> tuple[Score, Score]:
    """Both trackers over the runs of one scenario (``seeds``: a count from 0, or a list)."""
    sc = load_scenario(name)
    old, imm = Score(), Score()
    for seed in (range(seeds) if isinstance(seeds, int) else seeds):
        run_one(sc, seed, old, imm, params)
    return old, imm


def score3(name: str, seeds: int | Sequence[int],
           params: TrackerParams | None = None) -> tuple[Score, Score, Score]:
    """The old filter, the Singer filter as the daemon runs it, and the IMM."""
    old, singer, imm, _ = score_all(name, seeds, params)
    return old, singer, imm


def score_all(name: str, seeds: int | Sequence[int], params: TrackerParams | None = None,
              *, weave: bool = False, bound: tuple[Score, Score] | None = None
              ) -> tuple[Score, Score, Score, tuple[Score, Score] | None]:
    """`score3`, and with ``weave`` the (singer+weave, imm+weave) scores as well; with
    ``bound``, (truth-cv, truth-ct) scores filled in too."""
    sc = load_scenario(name)
    old, singer, imm = Score(), Score(), Score()
    woven = (Score(), Score()) if weave else None
    for seed in (range(seeds) if isinstance(seeds, int) else seeds):
        run_one(sc, seed, old, imm, params, singer=singer, weave=woven, bound=bound)
    return old, singer, imm, woven


def _rows(name: str, old: Score, singer: Score, imm: Score, n_seeds: int,
          woven: tuple[Score, Score] | None = None,
          bound: tuple[Score, Score] | None = None) -> list[str]:
    lines = []
    for label, s in (("old", old), ("singer", singer), ("imm", imm)):
        mean, lo, hi, inside = s.nees_summary()
        row = [name, label, *(f"{s.rms(h):.1f}" for h in HORIZONS_S), f"{s.rms_clear():.1f}",
               f"{mean:.2f}", f"{lo:.2f}-{hi:.2f}", f"{inside:.2f}", str(s.restarts),
               str(s.zero_speed_restarts), f"{s.lost_s / n_seeds:.0f}"]
        lines.append("  ".join(f"{c:>12}" for c in row))
    pairs = [("singer", singer), ("imm", imm)]
    if woven is not None:  # the filters' own NEES, restarts and losses: not repeated
        for label, s in (("singer+weave", woven[0]), ("imm+weave", woven[1])):
            row = [name, label, *(f"{s.rms(h):.1f}" for h in HORIZONS_S),
                   f"{s.rms_clear():.1f}"]
            lines.append("  ".join(f"{c:>12}" for c in row))
        pairs += [("singer+weave", woven[0]), ("imm+weave", woven[1])]
    if bound is not None:  # forecasts, not filters: no NEES, restarts or losses
        for label, s in (("truth-cv", bound[0]), ("truth-ct", bound[1])):
            row = [name, label, *(f"{s.rms(h):.1f}" for h in HORIZONS_S),
                   f"{s.rms_clear():.1f}"]
            lines.append("  ".join(f"{c:>12}" for c in row))
        pairs += [("truth-cv", bound[0]), ("truth-ct", bound[1])]
    for label, s in pairs:
        lines.append(f"{'':>12}  10 s-ahead RMS {label}/old = {s.rms(10) / old.rms(10):.2f} "
                     f"(outside dropouts {s.rms_clear() / old.rms_clear():.2f})")
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_tracker", description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1, pooled")
    p.add_argument("--seed", type=int, action="append", default=None,
                   help="one seed on its own row (repeatable); replaces --seeds")
    p.add_argument("--scenario", action="append", default=None)
    p.add_argument("--weave", action="store_true",
                   help="also score each filter's forecast turned along its weave (mpc.weave)")
    p.add_argument("--bound", action="store_true",
                   help="also score forecasts from the true state at the newest report "
                        "(truth-cv straight on, truth-ct with the true turn rate)")
    args = p.parse_args(argv)
    names = args.scenario or list(DEFAULT_SCENARIOS)
    head = ("scenario", "tracker", *(f"rms{h}s_m" for h in HORIZONS_S), "rms10s_clr",
            "nees", "band95", "in_band", "restarts", "zero_v", "lost_s")
    runs: list[tuple[str, list[int]]] = (
        [(f"seed {s}", [s]) for s in args.seed] if args.seed
        else [(f"{args.seeds} seeds pooled", list(range(args.seeds)))])
    for label, seeds in runs:
        print(f"{label}; NEES on [x, y, v_n, v_e] (4 dof), band for {len(seeds)} run(s); "
              "rms10s_clr: forecasts made outside dropouts")
        print("  ".join(f"{h:>12}" for h in head))
        for name in names:
            bound = (Score(), Score()) if args.bound else None
            old, singer, imm, woven = score_all(name, seeds, weave=args.weave, bound=bound)
            print("\n".join(_rows(name, old, singer, imm, len(seeds), woven, bound)),
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
