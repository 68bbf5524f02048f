"""ravencam: autonomous stereo endoscope camera control for surgical robots.

Layers (see docs/ and DESIGN): ``config`` → ``geometry`` → ``control``, with ``perception``,
``scene``, ``sources`` and ``ibis`` at the edges and ``pipeline``/``cli`` wiring them together.
Importing ``ravencam`` imports no heavy dependency.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from ravencam.errors import RavencamError

try:
    __version__ = version("ravencam")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__", "RavencamError"]
