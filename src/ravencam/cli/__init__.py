"""The ``ravencam`` command line: parses, delegates, reports. Heavy layers are imported lazily.

Each command group lives in its own module and registers itself on :data:`app` when imported below.
"""

from __future__ import annotations

from ravencam.cli.app import app, main

# Command modules, one line each: importing a module registers its commands on `app`.
# Keep their top-level imports light (no torch, cv2, serial): `ravencam --help` must start fast.
from ravencam.cli import propose  # noqa: F401,E402

__all__ = ["app", "main"]
from ravencam.cli import config_cmd  # noqa: F401,E402
from ravencam.cli import train  # noqa: F401,E402
from ravencam.cli import evaluate  # noqa: F401,E402
from ravencam.cli import synth  # noqa: F401,E402
from ravencam.cli import arm  # noqa: F401,E402
from ravencam.cli import evaluate_control  # noqa: F401,E402
from ravencam.cli import drive  # noqa: F401,E402
