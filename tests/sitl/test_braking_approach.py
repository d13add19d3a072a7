"""A hull without astern thrust closes on d_opt without running through it.

The scenario is the CasADi NMPC comparison's (../shared/bench/peer-kvlcc2-sine.toml): the
KVLCC2 L7 model, which can only coast to slow down (~0.007 m/s² at 0.8 m/s), starts 50 m
behind a target weaving ±20° on a 120 s sinusoid, d_opt 35 m. Without a closing speed held
to what the hull can shed, BOMPC reached d_opt at 1.03 m/s behind the 0.85 m/s target and
closed to 32 m: range RMS after 60 s 1.09 m, the NMPC's 0.66 m.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sitl.evaluate import run_scenario

SCENARIO = """
name = "kvlcc2-l7-sine"
duration_s = 300.0
dt_s = 0.1
control_period_s = 1.0
seed = 1

[vessel]
controller = "kvlcc2_l7"
plant = "kvlcc2_l7"

[start]
range_m = 50.0
angle_off_stern_deg = 0.0
heading_deg = 0.0
speed_mps = 0.8

[target]
track = "sine"
course_deg = 0.0
speed_mps = 0.8

[target.sine]
amplitude_m = 5.56
period_s = 120.0
peak_time_s = 30.0

[guidance]
range_time_constant_s = 4.4
closing_speed_max_mps = 0.45
speed_max_mps = 1.6
turn_speed_mps = 0.45

[zone]
d1_m = 45.0
d2_m = 25.0
d_t_m_per_rad = 0.0

[sensors.target]
kind = "mavlink"
rate_hz = 5.0
position_sigma_m = 0.02
velocity_sigma_mps = 0.03
"""


@pytest.mark.parametrize("controller", ["bompc", "pid"])
def test_a_coasting_hull_arrives_at_d_opt_without_running_through_it(
        tmp_path: Path, controller: str) -> None:
    """After 60 s the range stays within 2 m of d_opt (it came 2.9 m inside), its RMS
    under 0.6 m."""
    path = tmp_path / "kvlcc2-l7-sine.toml"
    path.write_text(SCENARIO)
    res = run_scenario(str(path), controller)
    t, rng = res.series["t_s"], res.series["range_m"]
    late = t >= 60.0
    err = rng[late] - 35.0
    assert float(np.sqrt(np.mean(err**2))) < 0.6
    assert float(np.abs(err).max()) < 2.0
