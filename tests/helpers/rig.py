"""A VehicleCore on a simulated clock with scripted inputs, for failsafe tests."""

from __future__ import annotations

from collections.abc import Iterator

import pymap3d

from autopilot.config import parse_config
from autopilot.modes import ModeNumber
from autopilot.params import ParamStore
from autopilot.vehicle import VehicleCore
from drivers.messages import ActuatorFeedback, TargetObservation
from mpc.vessel import load_vessel
from tests.helpers.nav import ORIGIN, Truth, _cfg, _stream

CONFIG = """
[vehicle]
vessel = "dtmb5415_2m"
[gnss.bow]
antenna_x_m = 0.8
rate_hz = 5.0
[gnss.stern]
antenna_x_m = -0.8
rate_hz = 5.0
[target]
source = "ais"
rate_hz = 1.0
[control]
d1_m = 7.0
d2_m = 3.0
"""


class Rig:
    """VehicleCore with scripted inputs: GNSS, AIS target, board feedback, GCS heartbeat."""

    def __init__(self, resume: bool = False, gcs_action: int = 1,
                 controller: str = "bompc") -> None:
        cfg = parse_config(CONFIG + f'controller = "{controller}"\n')
        self.params = ParamStore(defaults={"TRK_D1": 7.0, "TRK_D2": 3.0,
                                           "FS_RESUME": int(resume), "FS_GCS_ACT": gcs_action})
        self.texts: list[str] = []
        self.core = VehicleCore(cfg, load_vessel("dtmb5415_2m"), self.params,
                                announce=lambda sev, text: self.texts.append(text),
                                origin=ORIGIN)
        self.truth = Truth(u=0.8, v=0.0, r=0.0, psi0=0.0, x0=0.0, y0=0.0)
        self.gnss: Iterator = _stream(self.truth, _cfg(), 10_000.0, seed=3)
        self.pending = next(self.gnss)
        self.t = 0.0
        self.inputs = {"gnss": True, "target": True, "board": True, "gcs": True}

    def run(self, seconds: float) -> None:
        """Advance the clock in 0.2 s ticks, feeding every enabled input, stepping at 1 Hz."""
        end = self.t + seconds
        while self.t < end - 1e-9:
            self.t = round(self.t + 0.2, 6)
            while self.pending.t <= self.t:
                if self.inputs["gnss"]:
                    self.core.on_gnss(self.pending)
                self.pending = next(self.gnss)
            sp = self.core.setpoint(self.t)
            if self.inputs["board"]:
                self.core.on_actuator_feedback(ActuatorFeedback(
                    t=self.t, n_rps=sp.n_rps, rudder_rad=sp.rudder_rad, supply_v=12.0,
                    faults=0, armed=sp.armed))
            if self.inputs["target"] and abs(self.t - round(self.t)) < 1e-6:
                x, y = self.truth.xy(self.t)
                lat, lon, _ = pymap3d.ned2geodetic(x + 5.0, y, 0.0, *ORIGIN)
                self.core.on_target_observation(TargetObservation(
                    t=self.t, source="ais", target_id="235000001", lat_deg=lat, lon_deg=lon,
                    sog_mps=0.8, cog_rad=0.0))
            if self.inputs["gcs"]:
                self.core.on_gcs_heartbeat(255, self.t)
            if abs(self.t - round(self.t)) < 1e-6:
                self.core.control_step(self.t)

    def engage(self) -> None:
        """Arm and select FOLLOW, as the operator would."""
        self.run(5.0)
        ok, why = self.core.request_arm(True, force=False)
        assert ok, why
        ok, why = self.core.request_mode(int(ModeNumber.FOLLOW))
        assert ok, why
        self.run(3.0)
        assert self.core.mode.number is ModeNumber.FOLLOW
