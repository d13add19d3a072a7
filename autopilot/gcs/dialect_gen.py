"""Generate `autopilot/gcs/dialect.py` from the standard MAVLink definitions with mavgen.

The link's encoder and decoder is pymavlink's own generator (mavgen, Python 3, MAVLink 2)
run over the standard message definitions of the MAVLink project (`common.xml`, which
includes `standard.xml` and `minimal.xml`), kept verbatim in `message_definitions/` and
listed with their source commit in docs/dependencies.md. pymavlink's bundled dialects are
built from ArduPilot's fork of those files, which lacks PROTOCOL_VERSION (300); QGroundControl
falls back to MAVLink 1, which cannot be signed, when that message never comes.

Run `python -m autopilot.gcs.dialect_gen` (or `make dialect`) after changing the XML;
tests/autopilot/gcs/test_dialect.py checks that the committed module is exactly this output.
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
XML = HERE / "message_definitions" / "common.xml"
OUTPUT = HERE / "dialect.py"
DEFINITIONS_COMMIT = "de1e078a3a7c53c9262a95b7417959a0f8bf4150"
"""The mavlink/mavlink commit the XML files were copied from (PROTOCOL_VERSION's spec hash)."""


def generate(output: Path = OUTPUT) -> Path:
    """Run mavgen over common.xml into `output` (a single Python module); return its path."""
    from pymavlink.generator import mavgen  # only when generating, not when the link runs

    opts = mavgen.Opts(str(output.with_suffix("")), wire_protocol=mavgen.mavparse.PROTOCOL_2_0,
                       language="Python3", validate=True, strict_units=False)
    if not mavgen.mavgen(opts, [str(XML)]):
        raise RuntimeError(f"mavgen failed on {XML}")
    return output


def main() -> int:
    """Regenerate the committed dialect module."""
    print(generate())
    return 0


if __name__ == "__main__":
    sys.exit(main())
