"""MAVLink 2 for every test, and the hypothesis profiles (`make test` bounded, `make fuzz` long)."""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

# Every test speaks MAVLink 2: pymavlink picks its protocol when mavutil is first imported,
# so this must be set before any test module imports it.
os.environ.setdefault("MAVLINK20", "1")

settings.register_profile(
    "ci", max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile(
    "long", max_examples=20_000, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
