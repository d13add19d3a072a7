"""`python -m autopilot`: the same as the `autopilot` command (the systemd unit runs this)."""

import sys

from autopilot.cli import main

sys.exit(main())
