"""Metrics of a closed-loop run, computed from its time series (docs/evaluation.md).

Each function takes plain arrays, so a test can hand it a series with a known answer.
``compute_metrics`` gathers them into a dict with a stable key order, JSON-serialisable,
rounded so that two runs with the same seed serialise byte-identically. Keys that measure
wall-clock time end in ``_ms`` or are ``wall_s``; :func:`metrics_deterministic` drops them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mpc.guidance import Zone, in_zone

SETTLE_BAND_FRACTION = 0.05
"""Settled: |range − d_opt| ≤ 5% of the zone's width (d1 − d2)."""

REVERSAL_DEADBAND_DEG = 0.5
"""A rudder reversal counts once the rudder has come back this far from its last extreme."""

METRIC_KEYS = (
    "settle_s",
    "in_zone_fraction",
    "range_rms_m",
    "range_min_m",
    "rudder_travel_deg",
    "rudder_reversals",
    "prop_travel_rps",
    "prop_energy_kj",
    "held_steps",
    "tail_range_rms_m",
    "tail_rudder_reversals_per_min",
    "tail_rudder_std_deg",
    "sim_s",
    "step_ms_median",
    "step_ms_p99",
    "wall_s",
)

_DECIMALS = {
    "settle_s": 2,
    "in_zone_fraction": 5,
    "range_rms_m": 4,
    "range_min_m": 4,
    "rudder_travel_deg": 3,
    "prop_travel_rps": 4,
    "prop_energy_kj": 5,
    "tail_range_rms_m": 4,
    "tail_rudder_reversals_per_min": 3,
    "tail_rudder_std_deg": 3,
    "sim_s": 3,
    "step_ms_median": 3,
    "step_ms_p99": 3,
    "wall_s": 3,
}


def is_wall_clock_key(key: str) -> bool:
    """True for metrics that measure wall-clock time (not reproducible run to run)."""
    return key.endswith("_ms") or key == "wall_s" or "_ms_" in key


def settle_time(t_s: ArrayLike, range_m: ArrayLike, d_opt_m: ArrayLike, zone: Zone) -> float | None:
    """First time |range − d_opt| ≤ 5% of (d1 − d2); None if never."""
    t = np.asarray(t_s, dtype=float)
    err = np.abs(np.asarray(range_m, dtype=float) - np.asarray(d_opt_m, dtype=float))
    band = SETTLE_BAND_FRACTION * (zone.d1_m - zone.d2_m)
    hits = np.flatnonzero(err <= band)
    return float(t[hits[0]]) if hits.size else None


def settle_index(t_s: ArrayLike, settle_s: float | None) -> int | None:
    """Index of the first sample at or after ``settle_s`` (None if never settled)."""
    if settle_s is None:
        return None
    return int(np.searchsorted(np.asarray(t_s, dtype=float), settle_s - 1e-9))


def in_zone_fraction(
    zone: Zone, own_x_m: ArrayLike, own_y_m: ArrayLike, tgt_x_m: ArrayLike, tgt_y_m: ArrayLike,
    tgt_course_rad: ArrayLike,
) -> float:
    """Share of the given samples with own ship inside the zone (mpc.guidance.in_zone)."""
    inside = in_zone(zone, own_x_m, own_y_m, tgt_x_m, tgt_y_m, tgt_course_rad)
    return float(np.mean(inside)) if inside.size else float("nan")


def range_rms(range_m: ArrayLike, d_opt_m: ArrayLike) -> float:
    """Root-mean-square of range − d_opt."""
    e = np.asarray(range_m, dtype=float) - np.asarray(d_opt_m, dtype=float)
    return float(np.sqrt(np.mean(e**2))) if e.size else float("nan")


def travel(values: ArrayLike) -> float:
    """Total variation Σ|Δx| of a sampled signal."""
    x = np.asarray(values, dtype=float)
    return float(np.sum(np.abs(np.diff(x)))) if x.size > 1 else 0.0


def reversals(values: ArrayLike, deadband: float) -> int:
    """Sign changes of the signal's rate, with a hysteresis deadband on the movement.

    The signal's turning points are tracked (a zig-zag filter): a reversal is counted when
    the signal has moved back from its last extreme by more than ``deadband``. Jitter
    smaller than the deadband never counts, whatever the sampling rate; a rudder that swings
    port, pauses and swings port again has not reversed.
    """
    x = np.asarray(values, dtype=float)
    if x.size < 2:
        return 0
    count = 0
    direction = 0  # +1 rising, -1 falling, 0 not yet moved beyond the deadband
    hi = lo = float(x[0])
    for xi in x[1:].tolist():
        if direction >= 0:
            if xi > hi:
                hi = xi
            elif hi - xi > deadband:
                count += direction == 1
                direction, lo = -1, xi
        if direction <= 0:
            if xi < lo:
                lo = xi
            elif xi - lo > deadband:
                count += direction == -1
                direction, hi = 1, xi
    return count


TAIL_FRACTION = 1.0 / 3.0
"""The steady-state metrics (``tail_*``) are taken over the last third of the run."""


def tail_slice(n_samples: int) -> slice:
    """The last TAIL_FRACTION of a run's samples."""
    return slice(round(n_samples * (1.0 - TAIL_FRACTION)), None)


def reversals_per_min(t_s: ArrayLike, values: ArrayLike, deadband: float) -> float:
    """Reversals (``reversals``) per minute of the span the samples cover.

    The steady-state limit-cycle figure: a rudder that holds a standing angle against a
    steady set makes no reversals, a rudder hunting between two angles makes one per
    half-period (a 190 s cycle: 0.63 per minute). A slow cycle makes few reversals, so its
    amplitude is the other figure: ``tail_rudder_std_deg``, the rudder's standard deviation
    over the last third (a standing rudder with sensor noise: a few tenths of a degree).
    """
    t = np.asarray(t_s, dtype=float)
    span_min = float(t[-1] - t[0]) / 60.0 if t.size > 1 else 0.0
    return reversals(values, deadband) / span_min if span_min > 0.0 else 0.0


def energy_kj(t_s: ArrayLike, power_w: ArrayLike) -> float:
    """∫ P dt by the trapezoid rule, in kJ."""
    t = np.asarray(t_s, dtype=float)
    p = np.asarray(power_w, dtype=float)
    return float(np.trapezoid(p, t)) / 1000.0 if t.size > 1 else 0.0


def _round(key: str, value: float | int | None) -> float | int | None:
    if value is None or isinstance(value, int):
        return value
    if not math.isfinite(value):
        return None
    return round(float(value), _DECIMALS.get(key, 6))


def compute_metrics(
    series: Mapping[str, NDArray[Any]], zone: Zone, *, step_ms: ArrayLike = (),
    wall_s: float = 0.0, held_steps: int = 0,
) -> dict[str, float | int | None]:
    """All metrics of a run from its plant-rate series (keys t_s, x_m, y_m, tgt_*, ...)."""
    t = series["t_s"]
    rng = series["range_m"]
    d_opt = series["d_opt_m"]
    settle = settle_time(t, rng, d_opt, zone)
    i0 = settle_index(t, settle)
    if i0 is None:
        frac = rms = None
    else:
        sl = slice(i0, None)
        frac = in_zone_fraction(zone, series["x_m"][sl], series["y_m"][sl],
                                series["tgt_x_m"][sl], series["tgt_y_m"][sl],
                                series["tgt_course_rad"][sl])
        rms = range_rms(rng[sl], d_opt[sl])
    steps = np.asarray(step_ms, dtype=float)
    tail = tail_slice(t.size)
    out: dict[str, float | int | None] = {
        "settle_s": settle,
        "in_zone_fraction": frac,
        "range_rms_m": rms,
        "range_min_m": float(np.min(rng)) if rng.size else None,
        "rudder_travel_deg": math.degrees(travel(series["delta_rad"])),
        "rudder_reversals": reversals(np.degrees(series["delta_rad"]), REVERSAL_DEADBAND_DEG),
        "prop_travel_rps": travel(series["n_rps"]),
        "prop_energy_kj": energy_kj(t, series["shaft_power_w"]),
        "held_steps": int(held_steps),
        "tail_range_rms_m": range_rms(rng[tail], d_opt[tail]) if rng.size else None,
        "tail_rudder_reversals_per_min": reversals_per_min(
            t[tail], np.degrees(series["delta_rad"][tail]), REVERSAL_DEADBAND_DEG),
        "tail_rudder_std_deg": float(np.std(np.degrees(series["delta_rad"][tail])))
        if rng.size else None,
        "sim_s": float(t[-1] - t[0]) if t.size else 0.0,
        "step_ms_median": float(np.median(steps)) if steps.size else None,
        "step_ms_p99": float(np.percentile(steps, 99)) if steps.size else None,
        "wall_s": float(wall_s),
    }
    assert tuple(out) == METRIC_KEYS
    return {k: _round(k, v) for k, v in out.items()}


def metrics_deterministic(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """The metrics without the wall-clock keys (for determinism checks)."""
    return {k: v for k, v in metrics.items() if not is_wall_clock_key(k)}


def metrics_json(metrics: Mapping[str, Any]) -> str:
    """Metrics as JSON text with a stable layout."""
    return json.dumps(dict(metrics), indent=2, allow_nan=False) + "\n"
