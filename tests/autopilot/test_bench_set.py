"""`autopilot bench --set FIELD=VALUE`: BompcParams fields, typed as their defaults."""

from __future__ import annotations

import pytest

from autopilot.bench import _overrides
from mpc.bompc import BompcParams


def test_set_values_take_their_fields_types() -> None:
    """Integers stay integers, floats floats, strings strings; they make valid params."""
    got = _overrides(["tail_steps=6", "tail_weight=0.5", "coupling=joint",
                      "zero_thrust_floor=false"])
    assert got == {"tail_steps": 6, "tail_weight": 0.5, "coupling": "joint",
                   "zero_thrust_floor": False}
    assert isinstance(got["tail_steps"], int)
    assert BompcParams(**got).tail_steps == 6


@pytest.mark.parametrize("item", ["no_such_field=1", "tail_steps", "=3"])
def test_set_rejects_what_is_not_a_field(item: str) -> None:
    """A name BompcParams does not have, or no '=', is a one-line error naming the item."""
    with pytest.raises(ValueError, match="--set"):
        _overrides([item])
