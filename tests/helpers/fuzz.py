"""Shared pieces of the hostile-input tests: example budgets, TOML mutation, result checks.

No tests live here. The budgets scale with the hypothesis profile (tests/conftest.py): the
"ci" profile's 200 examples give each test its bounded count, the "long" profile (`make
fuzz`) multiplies it, capped so that one test stays well inside pytest's 300 s timeout.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from typing import Any

from hypothesis import settings
from hypothesis import strategies as st

CI_EXAMPLES = 200
"""max_examples of the "ci" profile, the unit the budgets below are expressed in."""

Path_ = tuple[str | int, ...]


def budget(ci: int, cap: int) -> settings:
    """Hypothesis settings: `ci` examples under the ci profile, scaled with the profile, ≤ cap."""
    scale = settings.default.max_examples / CI_EXAMPLES
    return settings(max_examples=max(1, min(cap, round(ci * scale))))


def one_line(text: str) -> bool:
    """True if `text` is a single line by every line-break rule Python knows."""
    return len(text.splitlines()) == 1


def render(path: Path_) -> str:
    """A document path as the loaders print it: `a.b[0].c`."""
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else part
    return out


def leaves(doc: Any, prefix: Path_ = ()) -> Iterator[Path_]:
    """Every path in a parsed TOML document: tables, arrays, their items and scalars."""
    if isinstance(doc, dict):
        for key, value in doc.items():
            yield (*prefix, key)
            yield from leaves(value, (*prefix, key))
    elif isinstance(doc, list):
        for i, value in enumerate(doc):
            yield (*prefix, i)
            yield from leaves(value, (*prefix, i))


def tables(doc: Any, prefix: Path_ = ()) -> Iterator[Path_]:
    """Every table path (the document itself is `()`)."""
    if isinstance(doc, dict):
        yield prefix
        for key, value in doc.items():
            yield from tables(value, (*prefix, key))
    elif isinstance(doc, list):
        for i, value in enumerate(doc):
            yield from tables(value, (*prefix, i))


def get(doc: Any, path: Path_) -> Any:
    """The value at `path`."""
    for part in path:
        doc = doc[part]
    return doc


HUGE = 1.0e308
INT64_MAX = 2**63 - 1
BAD_VALUES: dict[str, Any] = {
    "string": "not a number",
    "empty string": "",
    "nan": math.nan,
    "inf": math.inf,
    "-inf": -math.inf,
    "huge": HUGE,
    "-huge": -HUGE,
    "huge int": INT64_MAX,
    "-huge int": -INT64_MAX - 1,
    "giant int": 10**400,
    "line break": "a\nb",
    "zero": 0,
    "bool": True,
    "list": [1.0, 2.0],
    "table": {"value": 1.0},
}
"""Replacement values a hostile or careless file may carry (a giant integer too: tomllib
reads integers beyond TOML's 64-bit range)."""
NOT_FINITE = ("nan", "inf", "-inf")


@dataclasses.dataclass(frozen=True)
class Mutation:
    """One change to a document: drop a key, replace a value, or add an unknown key."""

    op: str
    """"drop", "set", "negate" or "add"."""
    path: Path_
    kind: str = ""
    """For "set": a key of BAD_VALUES."""

    def apply(self, doc: Any) -> Any:
        """A mutated deep copy of `doc`."""
        import copy

        doc = copy.deepcopy(doc)
        if self.op == "add":
            get(doc, self.path)["zz_unknown_key"] = 1.0
            return doc
        parent, last = get(doc, self.path[:-1]), self.path[-1]
        if self.op == "drop":
            del parent[last]
        elif self.op == "negate":
            value = parent[last]
            parent[last] = -abs(value) - 1 if isinstance(value, int | float) else -1.0
        else:
            parent[last] = BAD_VALUES[self.kind]
        return doc

    @property
    def named(self) -> str:
        """The key the loader's error should name."""
        return render((*self.path, "zz_unknown_key") if self.op == "add" else self.path)


def mutations(doc: Any) -> st.SearchStrategy[Mutation]:
    """Single mutations of a document: any path dropped/replaced/negated, any table extended."""
    paths = [p for p in leaves(doc) if p]
    value_paths = [p for p in paths if not isinstance(get(doc, p), dict | list)]
    return st.one_of(
        st.builds(Mutation, st.just("drop"), st.sampled_from(paths)),
        st.builds(Mutation, st.just("set"), st.sampled_from(paths),
                  st.sampled_from(sorted(BAD_VALUES))),
        st.builds(Mutation, st.just("negate"), st.sampled_from(value_paths)),
        st.builds(Mutation, st.just("add"), st.sampled_from(list(tables(doc)))),
    )


def non_finite_floats(obj: Any, where: str = "") -> list[str]:
    """Where a (nested) dataclass, tuple, list or dict holds a NaN or an infinity."""
    found: list[str] = []
    if isinstance(obj, float):
        if not math.isfinite(obj):
            found.append(f"{where}={obj}")
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            found += non_finite_floats(getattr(obj, f.name), f"{where}.{f.name}")
    elif isinstance(obj, tuple | list):
        for i, v in enumerate(obj):
            found += non_finite_floats(v, f"{where}[{i}]")
    elif isinstance(obj, dict):
        for k, v in obj.items():
            found += non_finite_floats(v, f"{where}.{k}")
    return found
