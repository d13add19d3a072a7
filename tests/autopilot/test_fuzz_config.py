"""Hostile config.toml: whatever the file holds, the daemon gets a Config or one-line errors.

tests/autopilot/test_config.py checks hand-picked bad files; these are property/fuzz tests over
random values for every known key, random documents, random text and random bytes, and
the persisted-parameter file (`ParamStore`). The contract (docs/architecture.md,
"Configuration"): `parse_config`/`load_config` return a validated, frozen Config or raise
ConfigError whose problems are each one line naming a key; never another exception, and
never a NaN in the result.

The `test_fuzz_bug_*` tests at the end pin the exact inputs of bugs these tests found
(fixed since); they stay as regression tests.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import Any, get_type_hints

import pytest
import qpsolvers
import tomli_w
from hypothesis import given
from hypothesis import strategies as st

from autopilot.config import Config, ConfigError, load_config, parse_config
from autopilot.daemon import param_defaults
from autopilot.gcs.transport import LinkEndpoint
from autopilot.params import PARAMS, ParamStore
from mpc.vessel import list_vessels
from tests.helpers.fuzz import INT64_MAX, budget, one_line
from tests.helpers.paths import REPO

SHIPPED = REPO / "config.toml"
CROSS_KEYS = {"control.d2_m", "control.control_steps", "vehicle.vessel", "gcs.signing_key_file",
              "gcs.endpoints", "control.solver"}
"""Keys the cross-key rules name (they may name a key the document did not set)."""


def _known(cls: type = Config, prefix: str = "") -> Iterator[tuple[str, Any, dict[str, Any]]]:
    """(dotted key, type, rule) for every scalar key of the config, and each table as type dict."""
    hints = get_type_hints(cls)
    for f in fields(cls):
        if cls is Config and f.name == "source":
            continue
        dotted = f"{prefix}.{f.name}" if prefix else f.name
        typ = hints[f.name]
        if isinstance(typ, type) and is_dataclass(typ):
            yield dotted, dict, {}
            yield from _known(typ, dotted)
        elif typ in (int, float, str, bool, list[str]):
            yield dotted, typ, dict(f.metadata)
        else:  # a free-form table (e.g. [params]: parameter name -> default)
            yield dotted, dict, {}


KNOWN = {k: (t, m) for k, t, m in _known()}
SCALARS = {k: v for k, v in KNOWN.items() if v[0] is not dict}
TOP_TABLES = sorted(k for k, v in KNOWN.items() if v[0] is dict and "." not in k)
INNER_KEYS = sorted({k.split(".", 1)[1] for k in KNOWN if "." in k} | {p.name for p in PARAMS})
"""Keys one level down: scalars of each table, the nested tables (gnss: bow, stern) and
parameter names (for a [params] table, where the config has one)."""

printable = st.text(st.characters(blacklist_categories=("Cs",)), max_size=12) | st.sampled_from(
    ["~no_such_user_zz/x.toml", "a\nb", "a\u2028b", "x: y", "/", "../x.toml"])
"""Any string (control and line-break characters included), and a few that once broke it."""
ints = st.integers(-INT64_MAX - 1, INT64_MAX) | st.sampled_from([10**400, -(10**400), 2**64])
"""TOML's integer range, and the larger ones tomllib also reads."""
scalars = st.one_of(st.booleans(), ints, st.floats(), printable)
anything = st.recursive(scalars, lambda inner: st.lists(inner, max_size=3)
                        | st.dictionaries(printable, inner, max_size=3), max_leaves=6)


def _good(typ: Any, meta: dict[str, Any], key: str) -> st.SearchStrategy[Any]:
    """Values that obey (or sit right at the edge of) the key's declared rule."""
    if key == "vehicle.vessel":
        return st.sampled_from(list_vessels())
    if key == "control.solver":
        return st.sampled_from(sorted(qpsolvers.available_solvers))
    if key == "gcs.signing_key_file":
        return st.just("")
    if meta.get("choices"):
        return st.sampled_from(meta["choices"])
    if typ is bool:
        return st.booleans()
    if typ is str:
        return printable
    if typ == list[str]:
        return st.lists(st.sampled_from(["udpin:0.0.0.0:14550", "udpout:10.0.0.2:14550",
                                         "tcpin:0.0.0.0:5760", "serial:/dev/ttyUSB0:57600"]),
                        min_size=1, max_size=3)
    lo = meta.get("ge", meta.get("gt"))
    hi = meta.get("le")
    edges = [v for v in (lo, hi) if v is not None]
    if typ is int:
        return st.integers(int(lo) if lo is not None else -(2**31),
                           int(hi) if hi is not None else 2**31) | st.sampled_from(
            [int(e) + d for e in edges for d in (-1, 0, 1)] or [0])
    return st.floats(lo, hi) | st.sampled_from(
        [e + d for e in edges for d in (-1e-9, 0.0, 1e-9)] or [0.0])


def values_for(key: str) -> st.SearchStrategy[Any]:
    """A value for `key`: usually a plausible one, often a hostile one."""
    typ, meta = SCALARS[key]
    return st.one_of(_good(typ, meta, key), _good(typ, meta, key), anything)


def nest(flat: dict[str, Any]) -> dict[str, Any]:
    """{"a.b.c": v} → {"a": {"b": {"c": v}}}."""
    doc: dict[str, Any] = {}
    for dotted, value in flat.items():
        *heads, last = dotted.split(".")
        node = doc
        for h in heads:
            node = node.setdefault(h, {})
        node[last] = value
    return doc


def paths_of(doc: Any, prefix: str = "") -> set[str]:
    """Every dotted key path in a nested document."""
    out: set[str] = set()
    if isinstance(doc, dict):
        for k, v in doc.items():
            p = f"{prefix}.{k}" if prefix else str(k)
            out.add(p)
            out |= paths_of(v, p)
    return out


def check_outcome(run: Any, allowed_keys: set[str]) -> Config | ConfigError:
    """Run a parse; assert it gives a Config without NaN, or one-line problems naming keys."""
    try:
        cfg = run()
    except ConfigError as exc:
        assert exc.problems, "a ConfigError with no problem"
        for problem in exc.problems:
            assert one_line(problem), problem
            # startswith, not split: a quoted TOML key may itself contain ": ". A key holding
            # a line break is named by its table (or the file, "config", at top level).
            named = allowed_keys | CROSS_KEYS | {"config"}
            assert any(problem.startswith(f"{k}: ") for k in named), problem
        return exc
    assert isinstance(cfg, Config)
    for key, (typ, _meta) in SCALARS.items():
        section, name = key.rsplit(".", 1)
        value = getattr(_section(cfg, section), name)
        if typ is float:
            assert isinstance(value, float) and not math.isnan(value), (key, value)
        elif typ is int:
            assert isinstance(value, int) and not isinstance(value, bool), (key, value)
        elif typ is bool or typ is str:
            assert isinstance(value, typ), (key, value)
    return cfg


def _section(cfg: Config, dotted: str) -> Any:
    obj: Any = cfg
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj


def _problems_naming(outcome: Config | ConfigError, key: str) -> list[str]:
    if isinstance(outcome, Config):
        return []
    return [p for p in outcome.problems if p.startswith(f"{key}:")]


@budget(ci=150, cap=6000)
@given(st.data())
def test_property_fuzz_random_values_for_known_keys(data: st.DataObject) -> None:
    """Any mix of values for real keys gives a Config or one line per problem, naming the key."""
    keys = data.draw(st.lists(st.sampled_from(sorted(SCALARS)), max_size=8, unique=True))
    flat = {k: data.draw(values_for(k), label=k) for k in keys}
    outcome = check_outcome(lambda: parse_config(tomli_w.dumps(nest(flat))), set(flat))
    for key, value in flat.items():
        typ, _ = SCALARS[key]
        wrong_type = (
            (typ is float and (isinstance(value, bool) or not isinstance(value, int | float)))
            or (typ is int and (isinstance(value, bool) or not isinstance(value, int)))
            or (typ is bool and not isinstance(value, bool))
            or (typ is str and not isinstance(value, str))
            or (typ == list[str] and not (isinstance(value, list)
                                          and all(isinstance(v, str) for v in value)))
        )
        if wrong_type or (typ is float and isinstance(value, float) and math.isnan(value)):
            assert _problems_naming(outcome, key), (key, value, outcome)


@budget(ci=150, cap=6000)
@given(st.dictionaries(st.sampled_from(TOP_TABLES) | printable,
                       st.dictionaries(st.sampled_from(INNER_KEYS) | printable,
                                       anything, max_size=5) | anything,
                       max_size=5))
def test_property_fuzz_random_documents(doc: dict[str, Any]) -> None:
    """A TOML document of random tables and keys never raises anything but ConfigError."""
    check_outcome(lambda: parse_config(tomli_w.dumps(doc)), paths_of(doc))


@budget(ci=200, cap=20_000)
@given(st.text(max_size=300))
def test_property_fuzz_random_text(text: str) -> None:
    """Random text is a Config or ConfigError (one line each), never a traceback."""
    check_outcome(lambda: parse_config(text), {"config"} | set(KNOWN) | _top_keys(text))


def _top_keys(text: str) -> set[str]:
    """Key paths of `text` if it is TOML (random text that parses may name its own keys)."""
    import tomllib

    try:
        return paths_of(tomllib.loads(text))
    except tomllib.TOMLDecodeError:
        return set()


SHIPPED_LINES = SHIPPED.read_text().splitlines(keepends=True)


@budget(ci=100, cap=5000)
@given(st.lists(st.tuples(st.integers(0, len(SHIPPED_LINES) - 1),
                          st.sampled_from(["drop", "dup", "cut", "noise"]),
                          st.binary(max_size=8)), min_size=1, max_size=4))
def test_property_fuzz_mutated_shipped_file_through_load_config(
        tmp_path_factory: pytest.TempPathFactory, edits: list[tuple[int, str, bytes]]) -> None:
    """The shipped config.toml with lines dropped, doubled, cut or garbled loads or says why."""
    lines = list(SHIPPED_LINES)
    for at, op, noise in edits:
        at %= len(lines) if lines else 1
        if not lines:
            break
        if op == "drop":
            del lines[at]
        elif op == "dup":
            lines.insert(at, lines[at])
        elif op == "cut":
            lines[at] = lines[at][: len(lines[at]) // 2]
        else:
            lines[at] = noise.decode("latin-1") + lines[at]
    path = tmp_path_factory.mktemp("cfg") / "config.toml"
    data = "".join(lines).encode("utf-8")
    if edits[0][2][:1] == b"\xff":  # now and then the file is not UTF-8 at all
        data = b"\xff" + data
    path.write_bytes(data)
    text = data.decode("utf-8", "replace")
    check_outcome(lambda: load_config(path),
                  {str(path.resolve()), str(path)} | set(KNOWN) | _top_keys(text))


@budget(ci=100, cap=5000)
@given(st.dictionaries(st.sampled_from([s.name for s in PARAMS]) | printable,
                       st.one_of(ints, st.floats(), st.booleans(), printable,
                                 st.none(), st.lists(st.integers(), max_size=2)),
                       max_size=6),
       st.sampled_from(["params", "other"]))
def test_property_fuzz_persisted_parameter_file(
        tmp_path_factory: pytest.TempPathFactory, entries: dict[str, Any], top: str) -> None:
    """A hostile params.json is skipped entry by entry: every value stays finite and in range."""
    path = tmp_path_factory.mktemp("params") / "config.params.json"
    path.write_text(json.dumps({top: entries}))  # json writes NaN/Infinity too
    store = ParamStore(path=path)
    for spec in store:
        value = store.get(spec.name)
        assert math.isfinite(value) and spec.min <= value <= spec.max, (spec.name, value)
    assert store.get("TRK_D2") < store.get("TRK_D1")
    assert store.get("MPC_NC") <= store.get("MPC_NP")
    for problem in store.load_problems:
        assert one_line(problem) and str(path) in problem


@budget(ci=50, cap=2000)
@given(st.binary(max_size=200))
def test_property_fuzz_random_bytes_as_params_file(
        tmp_path_factory: pytest.TempPathFactory, raw: bytes) -> None:
    """Random bytes in place of params.json leave every parameter at its default."""
    path = tmp_path_factory.mktemp("params") / "config.params.json"
    path.write_bytes(raw)
    store = ParamStore(path=path)
    for spec in store:
        assert math.isfinite(store.get(spec.name))


# --- regressions: the exact inputs of bugs these tests found (all fixed) ------------------------


def test_fuzz_bug_huge_integer_for_a_number_key() -> None:
    """A float key given a 400-digit integer is a one-line error, not a traceback."""
    check_outcome(lambda: parse_config("[control]\nperiod_s = 1" + "0" * 400 + "\n"),
                  {"control.period_s"})


def test_fuzz_bug_invalid_utf8_config_file(tmp_path: Path) -> None:
    """A config file that is not UTF-8 is a one-line ConfigError naming the file."""
    path = tmp_path / "config.toml"
    path.write_bytes(b"\xff\xfe[vehicle]\nsystem_id = 1\n")
    check_outcome(lambda: load_config(path), {str(path)})


@pytest.mark.parametrize("doc", ['[vehicle]\nvessel = "~no_such_user_zz/boat.toml"\n',
                                 '[gcs]\nsigning_key_file = "~no_such_user_zz/key"\n'])
def test_fuzz_bug_tilde_of_an_unknown_user(doc: str) -> None:
    """A path starting with ~unknownuser is a one-line error naming the key."""
    check_outcome(lambda: parse_config(doc), {"vehicle.vessel", "gcs.signing_key_file"})


def test_fuzz_bug_absolute_vessel_path_is_refused(tmp_path: Path) -> None:
    """vehicle.vessel may be an absolute path to a vessel file ('a built-in name or a path')."""
    from mpc.vessel import VESSEL_DIR

    boat = tmp_path / "boat.toml"
    boat.write_bytes((VESSEL_DIR / "dtmb5415_2m.toml").read_bytes())
    cfg = parse_config(f'[vehicle]\nvessel = "{boat}"\n')
    assert cfg.vessel_ref() == str(boat)


def test_fuzz_bug_key_with_a_newline_stays_one_line() -> None:
    """An unknown key whose name holds a line break is still reported on one line."""
    check_outcome(lambda: parse_config('[vehicle]\n"sys\\ntem_id" = 1\n'), {"vehicle"})


ACCEPTED_BUT_UNUSABLE = [
    ("[control]\nd1_m = inf\n", "TRK_D1 must be finite"),
    ("[control]\nd1_m = 30000.0\nd2_m = 3.0\n", "TRK_D1 ≤ 20000"),
    ("[control]\nd_t_m_per_rad = 20000.0\n", "TRK_DT ≤ 10000"),
    ("[control]\nspeed_max_mps = 40.0\n", "SPD_MAX ≤ 30"),
    ("[failsafe]\ngnss_timeout_s = inf\n", "FS_GNSS_TMO must be finite"),
    ("[failsafe]\ngcs_timeout_s = 0.5\n", "FS_GCS_TMO ≥ 1"),
    ("[failsafe]\ntarget_timeout_s = 0.2\n", "FS_TGT_TMO ≥ 0.5"),
    ("[failsafe]\nactuator_timeout_s = 100.0\n", "FS_ACT_TMO ≤ 60"),
]


@pytest.mark.parametrize(("doc", "rule"), ACCEPTED_BUT_UNUSABLE,
                         ids=[r for _, r in ACCEPTED_BUT_UNUSABLE])
def test_fuzz_bug_accepted_config_seeds_valid_parameters(doc: str, rule: str) -> None:
    """A config that validates gives parameter defaults the parameter table accepts."""
    try:
        cfg = parse_config(doc)
    except ConfigError:
        return  # refused at validation, with a one-line reason: what the fix should do
    ParamStore(defaults=param_defaults(cfg))


def test_fuzz_bug_accepted_config_has_parseable_endpoints() -> None:
    """Every endpoint of a config that validates is one the link can open."""
    try:
        cfg = parse_config('[gcs]\nendpoints = ["udp:14550"]\n')
    except ConfigError:
        return
    for text in cfg.gcs.endpoints:
        LinkEndpoint.parse(text)


def test_fuzz_bug_huge_integer_in_params_file(tmp_path: Path) -> None:
    """A persisted 400-digit integer is skipped like any other bad entry."""
    path = tmp_path / "config.params.json"
    path.write_text('{"params": {"TRK_D1": 1' + "0" * 400 + "}}")
    store = ParamStore(path=path)
    assert store.get("TRK_D1") == 500.0 and store.load_problems


@pytest.mark.parametrize("name", ["a\\nb", "\\u0085", "k\\u2028ey"])
def test_fuzz_bug_key_file_path_with_a_line_break(name: str) -> None:
    """A signing_key_file naming a missing file with a line break in it is one problem line."""
    check_outcome(lambda: parse_config(f'[gcs]\nsigning_key_file = "{name}"\n'),
                  {"gcs.signing_key_file"})
