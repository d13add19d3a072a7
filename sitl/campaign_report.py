"""``sitl campaign report``: BOMPC/PID ratios per scenario, Pareto plots, bound checks.

Pairs: a BOMPC row and the PID row of the same scenario (hash), seed, engine and duration,
run under the same overrides of those that reach the PID (all but ``controller.bompc.*``).
For each scenario and BOMPC parameter set the ratios BOMPC/PID of range RMS, rudder travel,
propeller travel and propeller energy are taken seed by seed and summarised by their mean,
standard deviation, minimum and maximum over the seeds.

The bounds checked (each a flag in the summary):
  - mean range RMS over the seeds: BOMPC ≤ PID;
  - rudder travel: mean over the seeds BOMPC ≤ 60 % of the PID's mean;
  - propeller energy: mean BOMPC ≤ 100 % of the PID's mean;
  - minimum range ≥ d2 on every seed where the PID's minimum range is ≥ d2;
  - no held steps on any seed;
  - no failed cells.
"""

from __future__ import annotations

import json
import math
import re
import statistics
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sitl.campaign import reaches

RATIO_KEYS = ("range_rms_m", "rudder_travel_deg", "prop_travel_rps", "prop_energy_kj")
RUDDER_BOUND = 0.60
ENERGY_BOUND = 1.00


@dataclass
class Cell:
    """One scenario × BOMPC parameter set: its paired rows and what they show."""

    scenario: str
    scenario_hash: str
    params: str
    engine: str
    bompc: list[dict[str, Any]] = field(default_factory=list)
    pid: list[dict[str, Any]] = field(default_factory=list)
    ratios: dict[str, list[float]] = field(default_factory=dict)
    pairs: int = 0
    """Seeds with an ok row of both controllers."""
    flags: list[str] = field(default_factory=list)


def _mean(values: Sequence[float]) -> float:
    return statistics.fmean(values) if values else math.nan


def _sd(values: Sequence[float]) -> float:
    return statistics.stdev(values) if len(values) > 1 else 0.0


def _num(row: Mapping[str, Any], key: str) -> float | None:
    v = row.get(key)
    return float(v) if isinstance(v, int | float) and math.isfinite(v) else None


def _reaching_pid(params: str) -> str:
    """The part of a row's overrides (JSON) that reaches the PID's cells too, as the PID's
    rows store theirs: a BOMPC row pairs with the PID run under the same scenario overrides
    (an environment or a tracker), not with whichever PID row of the scenario came last."""
    own = json.loads(params) if params else {}
    return json.dumps({k: v for k, v in own.items() if reaches(k, "pid")}, sort_keys=True)


def scenario_labels(rows: Sequence[Mapping[str, Any]]) -> dict[str, str]:
    """Each scenario's label by its hash: its name, or, where two different scenario files
    share a name (a built-in and a suite's copy that differs), the reference it was given by
    (``standard/radar-sparse`` against ``radar-sparse``), so their rows and plots stay apart."""
    hashes_of: dict[str, set[str]] = defaultdict(set)
    ref_of: dict[str, str] = {}
    for r in rows:
        hashes_of[r["scenario"]].add(r["scenario_hash"])
        ref_of.setdefault(r["scenario_hash"], str(r["scenario_ref"]))
    return {h: (name if len(hs) == 1 else ref_of[h])
            for name, hs in hashes_of.items() for h in hs}


def analyse(rows: Sequence[Mapping[str, Any]]) -> list[Cell]:
    """Pair the rows and check the bounds (see the module docstring)."""
    label = scenario_labels(rows)
    pid: dict[tuple[Any, ...], dict[str, Any]] = {}
    for r in rows:
        if r["controller"] == "pid":
            pid[(r["scenario_hash"], _reaching_pid(r["params"]), r["seed"], r["engine"],
                 r["duration_s"])] = dict(r)
    cells: dict[tuple[Any, ...], Cell] = {}
    for r in rows:
        if r["controller"] != "bompc":
            continue
        key = (r["scenario_hash"], r["params"], r["engine"], r["duration_s"])
        cell = cells.setdefault(key, Cell(label[r["scenario_hash"]], r["scenario_hash"],
                                          r["params"], r["engine"]))
        p = pid.get((r["scenario_hash"], _reaching_pid(r["params"]), r["seed"], r["engine"],
                     r["duration_s"]))
        cell.bompc.append(dict(r))
        if p is not None:
            cell.pid.append(p)
    for cell in cells.values():
        _check(cell)
    return sorted(cells.values(), key=lambda c: (c.scenario, c.params))


def _check(cell: Cell) -> None:
    pid_by_seed = {p["seed"]: p for p in cell.pid}
    for key in RATIO_KEYS:
        cell.ratios[key] = []
    failed = [r for r in cell.bompc + cell.pid if r["status"] != "ok"]
    for r in failed:
        cell.flags.append(f"{r['controller']} seed {r['seed']} failed: {r['error']}")
    ok_b = [r for r in cell.bompc if r["status"] == "ok"
            and pid_by_seed.get(r["seed"], {}).get("status") == "ok"]
    cell.pairs = len(ok_b)
    if not ok_b:
        cell.flags.append("no seed with both controllers' results")
        return
    for b in ok_b:
        p = pid_by_seed[b["seed"]]
        for key in RATIO_KEYS:
            vb, vp = _num(b, key), _num(p, key)
            if vb is not None and vp is not None and vp > 0:
                cell.ratios[key].append(vb / vp)
    means = {}
    for key in RATIO_KEYS:
        vb = [v for v in (_num(b, key) for b in ok_b) if v is not None]
        vp = [v for v in (_num(pid_by_seed[b["seed"]], key) for b in ok_b) if v is not None]
        means[key] = (_mean(vb), _mean(vp), len(vb), len(vp))
    b_rms, p_rms, nb, np_ = means["range_rms_m"]
    if nb < len(ok_b) or np_ < len(ok_b):
        cell.flags.append("range RMS undefined on some seed (never settled)")
    if nb and np_ and b_rms > p_rms:
        cell.flags.append(f"mean range RMS {b_rms:.3g} m > PID's {p_rms:.3g} m")
    b_rud, p_rud, _, _ = means["rudder_travel_deg"]
    if p_rud > 0 and b_rud > RUDDER_BOUND * p_rud:
        cell.flags.append(f"rudder travel {b_rud / p_rud:.0%} of PID's (> 60%)")
    b_e, p_e, _, _ = means["prop_energy_kj"]
    if p_e > 0 and b_e > ENERGY_BOUND * p_e:
        cell.flags.append(f"propeller energy {b_e / p_e:.0%} of PID's (> 100%)")
    for b in ok_b:
        p = pid_by_seed[b["seed"]]
        d2 = _num(b, "zone_d2_m")
        bmin, pmin = _num(b, "range_min_m"), _num(p, "range_min_m")
        if d2 is not None and bmin is not None and pmin is not None and pmin >= d2 > bmin:
            cell.flags.append(f"seed {b['seed']}: min range {bmin:.4g} m < d2 {d2:g} m "
                              f"(PID's {pmin:.4g} m)")
        if (b.get("held_steps") or 0) > 0:
            cell.flags.append(f"seed {b['seed']}: {b['held_steps']} held steps")


def _fmt_ratio(values: Sequence[float]) -> str:
    if not values:
        return "-"
    return (f"{_mean(values):.0%} ± {_sd(values):.0%} "
            f"({min(values):.0%}–{max(values):.0%})")


def _params_label(params: str) -> str:
    d = json.loads(params) if params else {}
    if not d:
        return "defaults"
    return ", ".join(f"{k.split('.')[-1]}={v:.4g}" if isinstance(v, float) else
                     f"{k.split('.')[-1]}={v}" for k, v in d.items())


def markdown(cells: Sequence[Cell], source: str) -> str:
    """The summary: one table row per scenario × parameter set, then the flags."""
    lines = [f"# Campaign report: {source}", "",
             "BOMPC/PID per seed: mean ± sd (min–max) over the seeds.", "",
             "| scenario | BOMPC parameters | seeds | range RMS | rudder travel | "
             "prop travel | prop energy | bounds |",
             "|---|---|---|---|---|---|---|---|"]
    for c in cells:
        seeds = c.pairs
        verdict = "ok" if not c.flags else f"**{len(c.flags)} broken**"
        lines.append(f"| {c.scenario} | {_params_label(c.params)} | {seeds} | "
                     + " | ".join(_fmt_ratio(c.ratios.get(k, [])) for k in RATIO_KEYS)
                     + f" | {verdict} |")
    sets: dict[str, list[Cell]] = defaultdict(list)
    for c in cells:
        sets[c.params].append(c)
    if len(sets) > 1:  # which parameter set holds the most: the count a comparison needs
        lines += ["", "## Bounds broken per BOMPC parameter set", "",
                  "| BOMPC parameters | scenarios | bounds broken | scenarios with none |",
                  "|---|---|---|---|"]
        for params, cs in sorted(sets.items(), key=lambda kv: (
                sum(len(c.flags) for c in kv[1]), _params_label(kv[0]))):
            lines.append(f"| {_params_label(params)} | {len(cs)} | "
                         f"{sum(len(c.flags) for c in cs)} | "
                         f"{sum(1 for c in cs if not c.flags)} |")
    flagged = [c for c in cells if c.flags]
    lines += ["", f"## Bounds broken ({len(flagged)} of {len(cells)} cells)", ""]
    if not flagged:
        lines.append("None.")
    for c in flagged:
        for f in c.flags:
            lines.append(f"- {c.scenario} ({_params_label(c.params)}): {f}")
    lines += ["", "Bounds: mean range RMS ≤ PID's; rudder travel ≤ 60 % and propeller energy "
              "≤ 100 % of PID's (means over the seeds); min range ≥ d2 on every seed where "
              "PID's is; no held steps; no failed cell.", ""]
    return "\n".join(lines)


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point beats on both axes (lower is better)."""
    out = []
    for i, (x, y) in enumerate(points):
        if not any((x2 <= x and y2 <= y) and (x2 < x or y2 < y) for x2, y2 in points):
            out.append(i)
    return out


def plot_pareto(scenario: str, rows: Sequence[Mapping[str, Any]], path: Path) -> Path:
    """Range RMS against rudder travel and against energy: one point per controller and
    parameter set (mean over the seeds, bars one sd), the Pareto front drawn through."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = defaultdict(list)
    for r in rows:
        if r["status"] == "ok" and _num(r, "range_rms_m") is not None:
            groups[(r["controller"], r["params"])].append(r)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, xkey, xlabel in ((axes[0], "rudder_travel_deg", "rudder travel (°)"),
                             (axes[1], "prop_energy_kj", "propeller energy (MJ)")):
        pts, labels = [], []
        scale = 1e-3 if xkey == "prop_energy_kj" else 1.0
        for (ctrl, params), rs in sorted(groups.items()):
            xs = [_num(r, xkey) * scale for r in rs]  # type: ignore[operator]
            ys = [_num(r, "range_rms_m") for r in rs]
            mx, my = _mean(xs), _mean(ys)  # type: ignore[arg-type]
            pts.append((mx, my))
            labels.append(ctrl if params in ("", "{}") else f"{ctrl} {_params_label(params)}")
            ax.errorbar(mx, my, xerr=_sd(xs), yerr=_sd(ys),  # type: ignore[arg-type]
                        fmt="o" if ctrl == "bompc" else "s",
                        color="tab:blue" if ctrl == "bompc" else "tab:red",
                        alpha=0.8, capsize=2)
        front = sorted(pts[i] for i in pareto_front(pts))
        if len(front) > 1:
            ax.plot(*zip(*front, strict=True), "k--", lw=0.8, label="Pareto front")
        if len(pts) <= 12:
            for (x, y), lab in zip(pts, labels, strict=True):
                ax.annotate(lab, (x, y), fontsize=7, xytext=(3, 3), textcoords="offset points")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("range RMS (m)")
        ax.grid(alpha=0.3)
    axes[0].plot([], [], "o", color="tab:blue", label="BOMPC")
    axes[0].plot([], [], "s", color="tab:red", label="PID")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{scenario}: range RMS against actuator use (mean ± sd over seeds)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_report(results: str | Path, out_dir: str | Path | None = None) -> tuple[Path, str]:
    """Read the rows, write ``report.md`` and ``pareto_<scenario>.png``; the md path and
    text."""
    from sitl.campaign import read_rows

    rows = read_rows(results)
    res = Path(results)
    out = Path(out_dir) if out_dir else (res if res.is_dir() else res.parent) / "report"
    out.mkdir(parents=True, exist_ok=True)
    cells = analyse(rows)
    text = markdown(cells, str(results))
    label = scenario_labels(rows)
    by_scenario: dict[str, list[Mapping[str, Any]]] = defaultdict(list)
    for r in rows:
        by_scenario[label[r["scenario_hash"]]].append(r)
    for scenario, rs in sorted(by_scenario.items()):
        stem = re.sub(r"[^A-Za-z0-9._-]+", "_", scenario).strip("_")
        plot_pareto(scenario, rs, out / f"pareto_{stem}.png")
    md = out / "report.md"
    md.write_text(text)
    return md, text
