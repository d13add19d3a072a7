"""autopilot package.

``__version__`` is the installed distribution's version (pyproject.toml is its one source);
`autopilot --version` prints it and AUTOPILOT_VERSION reports it to ground stations.
"""

import re
from importlib import metadata

DISTRIBUTION = "bompc-autopilot"

try:
    __version__ = metadata.version(DISTRIBUTION)
except metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"


def version_triple(text: str = __version__) -> tuple[int, int, int]:
    """(major, minor, patch): the leading release numbers of a PEP 440 version, 0 if absent."""
    m = re.match(r"(\d+)(?:\.(\d+))?(?:\.(\d+))?", text)
    if m is None:
        return (0, 0, 0)
    major, minor, patch = (int(g) if g else 0 for g in m.groups())
    return (major, minor, patch)
