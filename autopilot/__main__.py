"""`python -m autopilot`: the same as the `autopilot` command (the systemd unit runs this)."""

import sys

from autopilot.console import main

sys.exit(main())
