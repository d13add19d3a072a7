"""One fault scheduled on the paper's 2 m case, run in virtual time, and its event log read back."""

from __future__ import annotations

import argparse
import asyncio
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

from autopilot.sim import simulate
from autopilot.vtime import VirtualTimeEventLoop
from sitl.scenario import FaultSpec, load_scenario

FAULT_T = 30.0
FAULT_D = 20.0
DURATION = 70.0


def _run(kind: str, params: dict[str, Any], tmp: Path,
         params_set: list[str] | None = None, **kw: Any) -> dict[str, Any]:
    sc = load_scenario("paper-sine")
    fault = FaultSpec(FAULT_T, kind, FAULT_D, tuple(sorted(params.items())))
    sc = replace(sc, faults=(fault,))
    args = argparse.Namespace(scenario=sc, controller="bompc", duration=DURATION, seed=None,
                              realtime=False, speed=1.0, gcs=[], out=None, json=False,
                              no_plots=True, gnss_protocol="nmea",
                              param=list(params_set or kw.get("params", []) or []))
    with asyncio.Runner(loop_factory=VirtualTimeEventLoop) as runner:
        return runner.run(simulate(args, tmp))


def _events(out: dict[str, Any]) -> list[dict[str, Any]]:
    path = out["daemon"].log_dir / "events.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()]


def _failsafes(events: list[dict[str, Any]]) -> list[tuple[float, str, bool]]:
    return [(e["t"], e["name"], e["raised"]) for e in events
            if e.get("event") == "announce" and e.get("kind") == "failsafe"]


def _modes(events: list[dict[str, Any]]) -> list[tuple[float, str]]:
    return [(e["t"], e["text"]) for e in events
            if e.get("event") == "announce" and e.get("kind") == "mode_change"]
