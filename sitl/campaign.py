"""Campaigns: scenarios × seeds × controllers × parameter sets × engine, run on Dask.

A campaign spec (TOML, docs/evaluation.md "Campaigns") expands into *cells*; a cell is one
closed-loop run, a pure function of its own description (the scenario document after the
parameter overrides, the controller, the seed, the engine), so it gives the same row
wherever it runs. Cells go to a dask.distributed cluster: a LocalCluster of worker
processes on 127.0.0.1 by default, or an existing scheduler (``tcp://HOST:PORT``).

Results are one Parquet part file per finished cell, ``RESULTS/parts/<cell_id>.parquet``,
written by the driver as each cell comes back (to a temporary name, then renamed), so an
interrupted campaign — Ctrl-C, kill -9 of the driver, a lost worker — loses at most the
cells in flight; run it again and only the missing cells run. A cell that raises is a
``failed`` row carrying its error. When every cell is in, the parts are gathered into
``RESULTS/results.parquet``.

Engines: ``sitl`` runs the evaluator (sitl.evaluate.run_scenario) inside the worker;
``daemon`` runs ``python -m autopilot sim`` as a subprocess of the worker on the
cell's scenario file, so the whole daemon is measured while sitl never imports autopilot.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import itertools
import json
import math
import os
import socket
import subprocess
import sys
import tempfile
import time
import tomllib
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sitl.metrics import METRIC_KEYS, is_wall_clock_key

ENGINES = ("sitl", "daemon")
CONTROLLERS = ("bompc", "pid")
SAMPLINGS = ("grid", "random", "lhs")
DAEMON_TIMEOUT_S = 3600.0
"""A daemon-engine cell that has not finished in this wall time is killed and fails."""

INT_METRICS = ("rudder_reversals", "held_steps")
ROW_KEYS = (
    "cell_id", "scenario", "scenario_ref", "scenario_hash", "params_hash", "params",
    "controller", "seed", "engine", "duration_s", "zone_d2_m", "status", "error",
    *METRIC_KEYS, "follow_engaged_s", "code_version", "host",
)
"""Columns of a result row, in order (``params`` is the overrides as JSON)."""

NONDETERMINISTIC_KEYS = frozenset({"host", *(k for k in METRIC_KEYS if is_wall_clock_key(k))})
"""Row columns that depend on where and how fast a cell ran, not on the cell."""


class CampaignError(ValueError):
    """A campaign spec or results folder that cannot be used: one line naming what is wrong."""


# --------------------------------------------------------------------------------------
# The spec
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ParameterSpace:
    """Parameter overrides: dotted paths into the scenario document and their values."""

    sampling: str = "grid"
    values: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    """grid: every combination of these value lists."""
    ranges: tuple[tuple[str, float, float, bool], ...] = ()
    """random / lhs: (path, low, high, integer) uniform over [low, high]."""
    samples: int = 0
    seed: int = 0

    def paths(self) -> list[str]:
        """The dotted paths the overrides set."""
        return [p for p, _ in self.values] + [r[0] for r in self.ranges]

    def sets(self) -> list[dict[str, Any]]:
        """The parameter sets, in a fixed order (one empty set when there is nothing)."""
        if self.sampling == "grid":
            if not self.values:
                return [{}]
            paths = [p for p, _ in self.values]
            return [dict(zip(paths, combo, strict=True))
                    for combo in itertools.product(*(v for _, v in self.values))]
        import numpy as np

        d = len(self.ranges)
        if self.sampling == "lhs":
            from scipy.stats import qmc

            unit = qmc.LatinHypercube(d=d, seed=self.seed).random(self.samples)
        else:
            unit = np.random.default_rng(self.seed).random((self.samples, d))
        out = []
        for row in unit:
            one: dict[str, Any] = {}
            for (path, lo, hi, integer), q in zip(self.ranges, row, strict=True):
                value = lo + float(q) * (hi - lo)
                one[path] = int(min(hi, math.floor(value + 0.5))) if integer else value
            out.append(one)
        return out


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign spec."""

    name: str
    scenarios: tuple[str, ...]
    seeds: tuple[int, ...]
    controllers: tuple[str, ...]
    engine: str
    duration_s: float | None
    parameters: ParameterSpace = field(default_factory=ParameterSpace)
    source: str = "<spec>"


def _fail(src: str, key: str, rule: str) -> CampaignError:
    return CampaignError(f"campaign {src}: {key}: {rule}")


def _str_list(src: str, data: Mapping[str, Any], key: str) -> list[str]:
    value = data.get(key, [])
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise _fail(src, key, f"expected a list of names, got {value!r}")
    return list(value)


def _seeds(src: str, value: Any) -> tuple[int, ...]:
    if isinstance(value, Mapping):
        unknown = set(value) - {"first", "count"}
        if unknown:
            raise _fail(src, f"seeds.{sorted(unknown)[0]}", "unknown key (use first, count)")
        first, count = value.get("first", 1), value.get("count")
        if not (isinstance(first, int) and not isinstance(first, bool) and first >= 0):
            raise _fail(src, "seeds.first", f"expected an integer >= 0, got {first!r}")
        if not (isinstance(count, int) and not isinstance(count, bool) and count >= 1):
            raise _fail(src, "seeds.count", f"expected an integer >= 1, got {count!r}")
        return tuple(range(first, first + count))
    if (not isinstance(value, list) or not value
            or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0
                       for v in value)):
        raise _fail(src, "seeds", f"expected a non-empty list of integers >= 0 or "
                                  f"{{ first, count }}, got {value!r}")
    if len(set(value)) != len(value):
        raise _fail(src, "seeds", "a seed is listed twice")
    return tuple(value)


def _parameters(src: str, data: Any) -> ParameterSpace:
    if not isinstance(data, Mapping):
        raise _fail(src, "parameters", "expected a table")
    unknown = set(data) - {"sampling", "values", "ranges", "samples", "seed"}
    if unknown:
        raise _fail(src, f"parameters.{sorted(unknown)[0]}", "unknown key")
    sampling = data.get("sampling", "grid")
    if sampling not in SAMPLINGS:
        raise _fail(src, "parameters.sampling",
                    f"must be one of {', '.join(SAMPLINGS)}, got {sampling!r}")
    values = _flatten(data.get("values", {}))
    ranges = _flatten(data.get("ranges", {}))
    if sampling == "grid":
        if ranges:
            raise _fail(src, "parameters.ranges", "only with sampling = random or lhs")
        out_v = []
        for path, v in values.items():
            if not isinstance(v, list) or not v:
                raise _fail(src, f"parameters.values.{path}", "expected a non-empty list")
            out_v.append((path, tuple(v)))
        return ParameterSpace("grid", values=tuple(out_v))
    if values:
        raise _fail(src, "parameters.values", "only with sampling = grid")
    samples = data.get("samples")
    if not (isinstance(samples, int) and not isinstance(samples, bool) and samples >= 1):
        raise _fail(src, "parameters.samples", f"expected an integer >= 1, got {samples!r}")
    seed = data.get("seed", 0)
    if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
        raise _fail(src, "parameters.seed", f"expected an integer >= 0, got {seed!r}")
    if not ranges:
        raise _fail(src, "parameters.ranges", f"sampling = {sampling} needs at least one range")
    out_r = []
    for path, v in ranges.items():
        ok = (isinstance(v, list) and len(v) == 2
              and all(isinstance(x, int | float) and not isinstance(x, bool)
                      and math.isfinite(x) for x in v) and v[0] < v[1])
        if not ok:
            raise _fail(src, f"parameters.ranges.{path}",
                        f"expected [low, high] with low < high, got {v!r}")
        integer = all(isinstance(x, int) for x in v)
        out_r.append((path, float(v[0]), float(v[1]), integer))
    return ParameterSpace(sampling, ranges=tuple(out_r), samples=samples, seed=seed)


def _flatten(table: Any, prefix: str = "") -> dict[str, Any]:
    """``{a = {b = 1}}`` and ``{"a.b" = 1}`` both as ``{"a.b": 1}``."""
    if not isinstance(table, Mapping):
        raise CampaignError(f"campaign: parameters{'.' + prefix if prefix else ''}: "
                            "expected a table of dotted paths")
    out: dict[str, Any] = {}
    for key, value in table.items():
        path = f"{prefix}.{key}" if prefix else key
        if isinstance(value, Mapping):
            out.update(_flatten(value, path))
        else:
            out[path] = value
    return out


def parse_spec(data: Mapping[str, Any], src: str = "<spec>") -> CampaignSpec:
    """Validate a campaign spec's tables into a :class:`CampaignSpec`."""
    from sitl.scenario import ScenarioError, suite_scenarios

    known = {"name", "scenarios", "suites", "seeds", "controllers", "engine", "duration_s",
             "parameters"}
    for key in data:
        if key not in known:
            raise _fail(src, key, f"unknown key (known: {', '.join(sorted(known))})")
    scenarios = _str_list(src, data, "scenarios")
    for suite in _str_list(src, data, "suites"):
        try:
            scenarios.extend(suite_scenarios(_near_spec(src, suite)))
        except ScenarioError as exc:
            raise _fail(src, "suites", str(exc)) from None
    if not scenarios:
        raise _fail(src, "scenarios", "no scenarios (give scenarios and/or suites)")
    scenarios = [_near_spec(src, ref) for ref in scenarios]
    controllers = _str_list(src, data, "controllers") or list(CONTROLLERS)
    for c in controllers:
        if c not in CONTROLLERS:
            raise _fail(src, "controllers", f"must be among {', '.join(CONTROLLERS)}, got {c!r}")
    engine = data.get("engine", "sitl")
    if engine not in ENGINES:
        raise _fail(src, "engine", f"must be one of {', '.join(ENGINES)}, got {engine!r}")
    duration = data.get("duration_s")
    if duration is not None and not (isinstance(duration, int | float)
                                     and not isinstance(duration, bool)
                                     and math.isfinite(duration) and duration > 0):
        raise _fail(src, "duration_s", f"must be a number > 0, got {duration!r}")
    name = data.get("name", Path(src).stem)
    if not isinstance(name, str):
        raise _fail(src, "name", f"expected a string, got {name!r}")
    parameters = _parameters(src, data.get("parameters", {}))
    for path in parameters.paths():
        _check_controller_path(src, path, controllers)
    return CampaignSpec(
        name=name, scenarios=tuple(dict.fromkeys(scenarios)),
        seeds=_seeds(src, data.get("seeds", [1])), controllers=tuple(controllers),
        engine=engine, duration_s=None if duration is None else float(duration),
        parameters=parameters, source=src,
    )


def _check_controller_path(src: str, path: str, controllers: Sequence[str]) -> None:
    """A ``controller.X.FIELD`` override names a controller the campaign runs and one of its
    settings: otherwise it would reach no cell, and the grid would quietly shrink."""
    from mpc.controllers import CONTROLLER_NAMES, setting_names

    parts = path.split(".")
    if parts[0] != "controller":
        return
    where = f"parameters.{path}"
    if len(parts) != 3:
        raise _fail(src, where, "expected controller.NAME.SETTING")
    if parts[1] not in CONTROLLER_NAMES:
        raise _fail(src, where, f"unknown controller (known: {', '.join(CONTROLLER_NAMES)})")
    if parts[1] not in controllers:
        raise _fail(src, where, f"reaches no cell: the controllers run are "
                                f"{', '.join(controllers)}")
    if parts[2] not in setting_names(parts[1]):
        raise _fail(src, where, f"controller {parts[1]!r} has no such setting")


def _near_spec(src: str, ref: str) -> str:
    """A scenario path relative to the spec file's folder, when it is not one from here."""
    from sitl.scenario import suite_member

    if Path(ref).exists() or suite_member(ref) is not None or Path(ref).is_absolute():
        return ref
    beside = Path(src).parent / ref
    return str(beside) if src != "<spec>" and beside.exists() else ref


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and validate a campaign spec file."""
    src = str(path)
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise CampaignError(f"campaign {src}: cannot read file ({exc.strerror})") from None
    except ValueError as exc:
        raise CampaignError(f"campaign {src}: not valid TOML: {str(exc).splitlines()[0]}"
                            ) from None
    return parse_spec(data, src)


# --------------------------------------------------------------------------------------
# Cells
# --------------------------------------------------------------------------------------


def canonical_hash(obj: Any) -> str:
    """SHA-256 (hex, 16 digits) of ``obj`` as canonical JSON (sorted keys, no spaces)."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def scenario_document(ref: str) -> tuple[dict[str, Any], str]:
    """A scenario's TOML document (vessel file paths made absolute) and its source label."""
    from importlib import resources

    from sitl.scenario import resolve_vessel_path, suite_member

    path = Path(ref)
    member = None if path.exists() else suite_member(ref)
    if member is not None:
        raw, src = member.read_bytes(), f"{ref}.toml"
    elif path.suffix == ".toml" or path.exists() or "/" in ref:
        raw, src = path.read_bytes(), str(path.resolve())
    else:
        res = resources.files("sitl") / "scenarios" / f"{ref}.toml"
        if not res.is_file():
            raise CampaignError(f"campaign: scenario {ref!r}: no such built-in or file")
        raw, src = res.read_bytes(), f"{ref}.toml"
    doc = tomllib.loads(raw.decode("utf-8"))
    vessel = doc.get("vessel")
    if isinstance(vessel, dict):
        for key in ("controller", "plant"):
            if isinstance(vessel.get(key), str):
                resolved = resolve_vessel_path(src, vessel[key])
                if resolved != vessel[key]:
                    vessel[key] = str(Path(resolved).resolve())
    doc.setdefault("name", Path(ref).stem)
    return doc, src


def apply_overrides(doc: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """A deep copy of a scenario document with ``a.b.c = value`` set for each override."""
    out = copy.deepcopy(dict(doc))
    for path, value in overrides.items():
        node = out
        parts = path.split(".")
        for part in parts[:-1]:
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise CampaignError(f"campaign: parameter {path}: {part} is not a table")
            node = nxt
        node[parts[-1]] = value
    return out


def reaches(path: str, controller: str) -> bool:
    """An override under ``controller.X`` reaches only controller X's cells."""
    parts = path.split(".")
    return not (parts[0] == "controller" and len(parts) > 1 and parts[1] != controller)


def expand(spec: CampaignSpec) -> list[dict[str, Any]]:
    """Every cell of the campaign, in a fixed order; duplicates (a PID cell under several
    BOMPC parameter sets) appear once."""
    sets = spec.parameters.sets()
    cells: dict[str, dict[str, Any]] = {}
    for ref in spec.scenarios:
        try:
            doc, src = scenario_document(ref)
        except (OSError, ValueError) as exc:
            raise CampaignError(f"campaign {spec.source}: scenario {ref}: "
                                f"{str(exc).splitlines()[0]}") from None
        scenario_hash = canonical_hash(doc)
        for params, controller, seed in itertools.product(sets, spec.controllers, spec.seeds):
            own = {k: v for k, v in sorted(params.items()) if reaches(k, controller)}
            params_hash = canonical_hash(own)
            key = {"scenario_hash": scenario_hash, "params_hash": params_hash,
                   "controller": controller, "seed": seed, "engine": spec.engine,
                   "duration_s": spec.duration_s}
            cell_id = canonical_hash(key)
            if cell_id in cells:
                continue
            cells[cell_id] = {**key, "cell_id": cell_id, "scenario_ref": ref,
                              "scenario": str(doc.get("name", Path(ref).stem)),
                              "params": own, "document": apply_overrides(doc, own),
                              "source": src}
    return list(cells.values())


# --------------------------------------------------------------------------------------
# Running one cell (on a worker)
# --------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """``git describe --always --dirty`` of the tree this package runs from, else the
    installed package's version."""
    here = Path(__file__).resolve().parent.parent
    try:
        if not (here / "pyproject.toml").is_file():  # an installed copy, not a source tree
            raise OSError("not a source tree")
        out = subprocess.run(["git", "describe", "--always", "--dirty", "--tags"], cwd=here,
                             capture_output=True, text=True, timeout=10, check=True)
        if out.stdout.strip():
            return f"git:{out.stdout.strip()}"
    except (OSError, subprocess.SubprocessError):
        pass
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"pkg:{version('bompc-autopilot')}"
    except PackageNotFoundError:
        return "unknown"


def _base_row(cell: Mapping[str, Any]) -> dict[str, Any]:
    doc_zone = cell["document"].get("zone", {})
    d2 = doc_zone.get("d2_m") if isinstance(doc_zone, dict) else None
    row: dict[str, Any] = dict.fromkeys(ROW_KEYS)
    row.update(
        cell_id=cell["cell_id"], scenario=cell["scenario"], scenario_ref=cell["scenario_ref"],
        scenario_hash=cell["scenario_hash"], params_hash=cell["params_hash"],
        params=json.dumps(cell["params"], sort_keys=True), controller=cell["controller"],
        seed=int(cell["seed"]), engine=cell["engine"], duration_s=cell["duration_s"],
        zone_d2_m=float(d2) if isinstance(d2, int | float) else None,
        code_version=code_version(), host=f"{socket.gethostname()}:{os.getpid()}",
    )
    return row


def failed_row(cell: Mapping[str, Any], error: str) -> dict[str, Any]:
    """The row of a cell that did not produce metrics."""
    row = _base_row(cell)
    row.update(status="failed", error=error.strip().splitlines()[-1][:2000] if error.strip()
               else "failed")
    return row


def run_cell(cell: Mapping[str, Any]) -> dict[str, Any]:
    """Run one cell and return its row; an exception becomes a ``failed`` row."""
    try:
        metrics = (_run_sitl(cell) if cell["engine"] == "sitl" else _run_daemon(cell))
    except Exception as exc:  # a cell that raises is a failed row, never a lost campaign
        tb = traceback.format_exception_only(type(exc), exc)
        return failed_row(cell, "".join(tb))
    row = _base_row(cell)
    row.update(status="ok", error=None)
    for key in (*METRIC_KEYS, "follow_engaged_s"):
        row[key] = metrics.get(key)
    return row


def _run_sitl(cell: Mapping[str, Any]) -> dict[str, Any]:
    from sitl.evaluate import run_scenario
    from sitl.scenario import parse_scenario

    sc = parse_scenario(cell["document"], cell["source"], cell["scenario"])
    result = run_scenario(sc, cell["controller"], seed=int(cell["seed"]),
                          duration_s=cell["duration_s"])
    return dict(result.metrics)


def _run_daemon(cell: Mapping[str, Any]) -> dict[str, Any]:
    """``autopilot sim`` on the cell's scenario file, in a subprocess (sitl never imports
    autopilot); its ``--json`` line is the metrics."""
    import tomli_w

    from sitl.scenario import parse_scenario

    parse_scenario(cell["document"], cell["source"], cell["scenario"])  # fail early, clearly
    with tempfile.TemporaryDirectory(prefix="campaign-cell-") as tmp:
        scen = Path(tmp) / f"{cell['scenario']}.toml"
        scen.write_text(tomli_w.dumps(cell["document"]))
        cmd = [sys.executable, "-m", "autopilot", "sim", "--scenario", str(scen),
               "--controller", cell["controller"], "--seed", str(int(cell["seed"])),
               "--json", "--no-plots", "--out", str(Path(tmp) / "run")]
        if cell["duration_s"] is not None:
            cmd += ["--duration", repr(float(cell["duration_s"]))]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=DAEMON_TIMEOUT_S,
                              stdin=subprocess.DEVNULL)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        err = (proc.stderr.strip().splitlines() or [f"exit status {proc.returncode}"])[-1]
        raise RuntimeError(f"autopilot sim exited {proc.returncode}: {err}")
    metrics = json.loads(lines[-1])
    if proc.returncode != 0:
        raise RuntimeError(f"autopilot sim exited {proc.returncode} (the daemon stopped "
                           "with an error)")
    return metrics


# --------------------------------------------------------------------------------------
# Results on disk
# --------------------------------------------------------------------------------------


def _schema() -> Any:
    import pyarrow as pa

    types: dict[str, Any] = {
        "seed": pa.int64(), "duration_s": pa.float64(), "zone_d2_m": pa.float64(),
        "follow_engaged_s": pa.float64(),
    }
    for key in METRIC_KEYS:
        types[key] = pa.int64() if key in INT_METRICS else pa.float64()
    return pa.schema([(k, types.get(k, pa.string())) for k in ROW_KEYS])


def write_part(parts_dir: Path, row: Mapping[str, Any]) -> Path:
    """Write one row as ``parts_dir/<cell_id>.parquet``, atomically (temp file, rename)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    schema = _schema()
    clean = {}
    for f in schema:
        v = row.get(f.name)
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        if v is not None and pa.types.is_int64(f.type):
            v = int(v)
        elif v is not None and pa.types.is_float64(f.type):
            v = float(v)
        clean[f.name] = [v]
    table = pa.table(clean, schema=schema)
    final = parts_dir / f"{row['cell_id']}.parquet"
    tmp = parts_dir / f".{row['cell_id']}.{os.getpid()}.tmp"
    pq.write_table(table, tmp)
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, final)
    return final


def read_rows(path: str | Path) -> list[dict[str, Any]]:
    """Rows of a results folder (its parts) or of one Parquet file."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    p = Path(path)
    if p.is_dir():
        files = sorted((p / "parts").glob("*.parquet")) if (p / "parts").is_dir() else []
        if not files and (p / "results.parquet").is_file():
            files = [p / "results.parquet"]
    elif p.is_file():
        files = [p]
    else:
        raise CampaignError(f"campaign results {path}: no such file or folder")
    if not files:
        raise CampaignError(f"campaign results {path}: no result rows (no parts/*.parquet)")
    try:
        tables = [pq.read_table(f) for f in files]
    except (OSError, pa.ArrowInvalid) as exc:
        raise CampaignError(f"campaign results {path}: unreadable Parquet: "
                            f"{str(exc).splitlines()[0]}") from None
    return pa.concat_tables(tables, promote_options="default").to_pylist()


def done_cells(parts_dir: Path) -> dict[str, str]:
    """cell_id -> status of every part already written."""
    import pyarrow.parquet as pq

    out = {}
    for f in parts_dir.glob("*.parquet"):
        try:
            t = pq.read_table(f, columns=["cell_id", "status"])
        except Exception:  # a torn file cannot be: parts are renamed into place whole
            continue
        for cid, status in zip(t.column("cell_id").to_pylist(), t.column("status").to_pylist(),
                               strict=True):
            out[cid] = status
    return out


def gather(out_dir: Path, cell_ids: Iterable[str]) -> Path:
    """``out_dir/results.parquet``: the rows of these cells, in campaign order."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    parts = out_dir / "parts"
    tables = [pq.read_table(parts / f"{cid}.parquet") for cid in cell_ids
              if (parts / f"{cid}.parquet").is_file()]
    final = out_dir / "results.parquet"
    tmp = out_dir / f".results.{os.getpid()}.tmp"
    table = pa.concat_tables(tables) if tables else _schema().empty_table()
    pq.write_table(table, tmp)
    os.replace(tmp, final)
    return final


# --------------------------------------------------------------------------------------
# The driver
# --------------------------------------------------------------------------------------


@dataclass
class CampaignOutcome:
    """What a campaign invocation did."""

    total: int
    already: int
    ran: int
    failed: int
    wall_s: float
    results: Path | None


class _Progress:
    """tqdm with ETA on a terminal; plain lines (with ETA) otherwise."""

    def __init__(self, total: int, initial: int, stream: Any) -> None:
        self.total, self.n, self.stream = total, initial, stream
        self.t0 = time.perf_counter()
        self.started = initial
        self.bar = None
        if getattr(stream, "isatty", lambda: False)():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, unit="run", file=stream,
                            dynamic_ncols=True)

    def update(self, row: Mapping[str, Any]) -> None:
        self.n += 1
        label = f"{row['scenario']} {row['controller']} seed {row['seed']}: {row['status']}"
        if self.bar is not None:
            self.bar.set_postfix_str(label, refresh=False)
            self.bar.update(1)
            return
        elapsed = time.perf_counter() - self.t0
        rate = (self.n - self.started) / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.n) / rate if rate > 0 else float("nan")
        print(f"[{self.n}/{self.total}] {label} (elapsed {elapsed:.0f} s, ETA {eta:.0f} s)",
              file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run_campaign(
    spec: CampaignSpec, out_dir: str | Path, *, scheduler: str | None = None,
    workers: int | None = None, retry_failed: bool = False, stream: Any = None,
    client_hook: Callable[[Any], None] | None = None,
) -> CampaignOutcome:
    """Run the cells of ``spec`` not yet in ``out_dir`` on a Dask cluster.

    ``scheduler``: the address of an existing scheduler; None starts a LocalCluster of
    ``workers`` processes (default: the CPU count) with one thread each on 127.0.0.1.
    """
    stream = sys.stderr if stream is None else stream
    out = Path(out_dir)
    parts = out / "parts"
    parts.mkdir(parents=True, exist_ok=True)
    cells = expand(spec)
    done = done_cells(parts)
    todo = [c for c in cells if c["cell_id"] not in done
            or (retry_failed and done[c["cell_id"]] != "ok")]
    already = len(cells) - len(todo)
    print(f"campaign {spec.name}: {len(cells)} cells, {already} already in {out}, "
          f"running {len(todo)}", file=stream, flush=True)
    t0 = time.perf_counter()
    failed = 0
    if todo:
        failed = _dispatch(todo, parts, scheduler, workers, len(cells), already, stream,
                           client_hook)
    wall = time.perf_counter() - t0
    statuses = done_cells(parts)
    complete = all(c["cell_id"] in statuses for c in cells)
    results = gather(out, [c["cell_id"] for c in cells]) if complete else None
    return CampaignOutcome(len(cells), already, len(todo), failed, wall, results)


def _dispatch(todo: Sequence[dict[str, Any]], parts: Path, scheduler: str | None,
              workers: int | None, total: int, already: int, stream: Any,
              client_hook: Callable[[Any], None] | None) -> int:
    """Submit the cells, write each row as it comes back; the number that failed."""
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                               processes=True, host="127.0.0.1", dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(scheduler, timeout=30)
    progress = _Progress(total, already, stream)
    failed = 0
    try:
        if client_hook is not None:
            client_hook(client)
        futures = {}
        for cell in todo:
            fut = client.submit(run_cell, cell, key=f"cell-{cell['cell_id']}", pure=False,
                                retries=0)
            futures[fut.key] = (fut, cell)
        for fut in as_completed([f for f, _ in futures.values()]):
            cell = futures[fut.key][1]
            try:
                row = fut.result()
            except Exception as exc:  # the worker died under it (KilledWorker) or similar
                row = failed_row(cell, f"{type(exc).__name__}: {exc}")
            failed += row["status"] != "ok"
            write_part(parts, row)
            progress.update(row)
            fut.release()
    finally:
        progress.close()
        client.close()
        if cluster is not None:
            cluster.close()
    return failed


def deterministic_row(row: Mapping[str, Any]) -> dict[str, Any]:
    """A row without the columns that depend on where and how fast it ran."""
    return {k: v for k, v in row.items() if k not in NONDETERMINISTIC_KEYS}
