"""The ground-station link: MAVLink 2 to QGroundControl, MAVProxy, MAVSDK and the like.

| module | what it holds |
|---|---|
| `link` | `GcsLink`: lifetime, routing, signing policy, active GCS, target filter, STATUSTEXT |
| `vehicle` | the `Vehicle` protocol the daemon implements, `Telemetry` and its parts |
| `transport` | `LinkEndpoint` strings, per-peer `Channel`s, UDP/TCP/serial endpoints |
| `streams` | the stream table, per-channel rates, SI → MAVLink scaling of every message |
| `params` | the parameter protocol over `autopilot.params.ParamStore` |
| `commands` | COMMAND_LONG/INT, SET_MODE, the (empty) mission protocol |
| `signing` | key file, signing timestamp, which unsigned messages pass |
| `tlog` | the `.tlog` writer |
| `dialect`, `dialect_gen` | mavgen's MAVLink module for the standard XML, and its generator |

Import from the modules (`from autopilot.gcs.link import GcsLink`); this file imports nothing,
so `autopilot.gcs.vehicle` can be used without pulling in the sockets.
"""
