"""config.toml validation: the shipped file passes, every kind of bad file gets one clear line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from autopilot.config import ConfigError, load_config, parse_config
from tests.helpers.paths import REPO

SHIPPED = REPO / "config.toml"


def _check(path: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "autopilot.cli", "config", "check", str(path)],
        capture_output=True, text=True, cwd=REPO, check=False,
    )


def _variant(tmp_path: Path, old: str, new: str) -> Path:
    text = SHIPPED.read_text()
    assert old in text, old
    path = tmp_path / "config.toml"
    path.write_text(text.replace(old, new, 1))
    return path


def test_shipped_config_is_ok() -> None:
    """The documented config.toml validates and the command prints exactly 'config OK'."""
    result = _check(SHIPPED)
    assert result.returncode == 0, result.stderr
    assert result.stdout == "config OK\n"


def test_shipped_config_values() -> None:
    """Values in the file reach the frozen object with their types."""
    cfg = load_config(SHIPPED)
    assert cfg.vehicle.system_id == 1
    assert cfg.control.d1_m == 7.0 and cfg.control.d2_m == 3.0
    assert cfg.gnss.bow.antenna_x_m == pytest.approx(0.8)
    assert cfg.gcs.endpoints == ["udpin:0.0.0.0:14550"]
    with pytest.raises(AttributeError):
        cfg.control.d1_m = 9.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ("gcs_timeout_s = 10.0", "gcs_timout_s = 10.0",
         "failsafe.gcs_timout_s: unknown key (did you mean 'gcs_timeout_s'?)"),
        ("d1_m = 7.0", 'd1_m = "seven"', "control.d1_m: must be a number (got 'seven')"),
        ("target_timeout_s = 10.0", "target_timeout_s = -1.0",
         "failsafe.target_timeout_s: -1 outside [0.5, 600] s (parameter FS_TGT_TMO)"),
        ("system_id = 1 ", "system_id = 300 ", "vehicle.system_id: must be ≤ 254 (got 300)"),
        ('controller = "bompc"', 'controller = "lqr"',
         "control.controller: must be one of bompc, pid (got 'lqr')"),
        ("d2_m = 3.0", "d2_m = 9.0",
         "control.d2_m: TRK_D2 must be less than TRK_D1 (got TRK_D1=7, TRK_D2=9)"),
        ('vessel = "dtmb5415_2m"', 'vessel = "no_such_hull.toml"',
         "vehicle.vessel: no such vessel name or file"),
        ('signing_key_file = ""', 'signing_key_file = "missing.key"',
         "gcs.signing_key_file: file not found"),
        ("tlog = true", "tlog = 1", "gcs.tlog: must be true or false (got 1)"),
    ],
    ids=["typo-key", "string-for-number", "negative-timeout", "out-of-range", "bad-choice",
         "d2-not-below-d1", "missing-vessel-file", "missing-key-file", "int-for-bool"],
)
def test_bad_config_gives_one_line_and_exit_2(
    tmp_path: Path, old: str, new: str, expected: str
) -> None:
    """Each bad value is reported on one stderr line naming the key and the rule; exit 2."""
    result = _check(_variant(tmp_path, old, new))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert expected in lines[0]
    assert result.stdout == ""


def test_every_problem_is_listed(tmp_path: Path) -> None:
    """Two independent faults give two lines, not just the first."""
    text = SHIPPED.read_text().replace("d1_m = 7.0", 'd1_m = "x"').replace(
        "keep = 10", "keep = 0")
    with pytest.raises(ConfigError) as exc:
        parse_config(text)
    assert len(exc.value.problems) == 2


def test_missing_config_file(tmp_path: Path) -> None:
    """A config path that does not exist is one line naming the file."""
    result = _check(tmp_path / "nope.toml")
    assert result.returncode == 2
    assert result.stderr.strip().endswith("nope.toml: config file not found")


def test_not_toml(tmp_path: Path) -> None:
    """A file that is not TOML at all is one line, not a traceback."""
    path = tmp_path / "config.toml"
    path.write_text("[vehicle\nsystem_id = 1\n")
    result = _check(path)
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1
    assert "not valid TOML" in result.stderr


def test_empty_config_uses_defaults() -> None:
    """An empty file is valid: every key has a documented default."""
    cfg = parse_config("")
    assert cfg.control.horizon_steps == 10
    assert cfg.failsafe.gcs_action == "hold"


def test_params_table_sets_defaults_and_is_checked() -> None:
    """[params] takes parameter defaults by name, refusing unknown names and out-of-range values."""
    cfg = parse_config("[params]\nMPC_R1_MOVE = 50.0\nFS_RESUME = 1\n")
    assert cfg.params == {"MPC_R1_MOVE": 50.0, "FS_RESUME": 1}
    with pytest.raises(ConfigError) as exc:
        parse_config("[params]\nMPC_NP = 500\nMPC_R1MOVE = 1.0\n")
    assert exc.value.problems == [
        "params.MPC_NP: 500 outside [1, 100] steps",
        "params.MPC_R1MOVE: unknown parameter (did you mean 'MPC_R1_MOVE'?)",
    ]


@pytest.mark.parametrize(
    ("doc", "expected"),
    [
        ("[control]\nd_t_m_per_rad = 20000.0\n",
         "control.d_t_m_per_rad: 20000 outside [0, 10000] m/rad (parameter TRK_DT)"),
        ("[failsafe]\ngcs_timeout_s = 0.5\n",
         "failsafe.gcs_timeout_s: 0.5 outside [1, 600] s (parameter FS_GCS_TMO)"),
        ("[control]\nd1_m = inf\n", "control.d1_m: must be finite (got inf) (parameter TRK_D1)"),
        ("[params]\nTRK_D1 = 2.0\n",
         "params.TRK_D1: TRK_D2 must be less than TRK_D1 (got TRK_D1=2, TRK_D2=300)"),
        ("[control]\nhorizon_steps = 2\ncontrol_steps = 3\n",
         "control.control_steps: MPC_NC must not exceed MPC_NP (got MPC_NP=2, MPC_NC=3)"),
    ],
    ids=["above-param-max", "below-param-min", "not-finite", "params-break-a-cross-rule",
         "keys-break-a-cross-rule"],
)
def test_values_seeding_parameters_obey_the_parameter_table(doc: str, expected: str) -> None:
    """A [control]/[failsafe] value the parameter table would refuse is refused here, by key."""
    with pytest.raises(ConfigError) as exc:
        parse_config(doc)
    assert exc.value.problems == [expected]


def test_endpoints_and_device_urls_are_parsed() -> None:
    """Each malformed endpoint or device URL is one line naming its key; the good ones pass."""
    doc = ('[gcs]\nendpoints = ["udpin:0.0.0.0:14550", "udp:14550"]\n'
           '[gnss.bow]\nurl = "serial:/dev/ttyUSB0:115200"\n[gnss.stern]\nurl = "ttyUSB1"\n'
           '[actuators]\nurl = "tcp::5760"\n[target]\nurl = ""\n')
    with pytest.raises(ConfigError) as exc:
        parse_config(doc)
    assert [p.split(": ", 1)[0] for p in exc.value.problems] == [
        "gnss.stern.url", "actuators.url", "gcs.endpoints"]
    assert "'udp:14550'" in exc.value.problems[-1]


def test_unknown_users_home_and_huge_integers_are_one_line_errors() -> None:
    """~nosuchuser in a path and a 400-digit number are reported by key, not raised."""
    with pytest.raises(ConfigError) as exc:
        parse_config('[logging]\ndir = "~no_such_user_zz/logs"\n'
                     '[target]\nmmsi = 1' + "0" * 400 + "\n")
    assert [p.split(": ", 1)[0] for p in exc.value.problems] == ["target.mmsi"]
    with pytest.raises(ConfigError) as exc:
        parse_config('[logging]\ndir = "~no_such_user_zz/logs"\n')
    assert exc.value.problems == [
        "logging.dir: cannot expand '~no_such_user_zz/logs' (no such user, or no home folder)"]
