"""The ``ravencam`` command line: parses, delegates, reports. Heavy layers are imported lazily.

Each command group lives in its own module and registers itself on :data:`app` when imported below.
Keep their top-level imports light (no torch, cv2, serial): ``ravencam --help`` must start fast.
"""

from __future__ import annotations

from ravencam.cli.app import app, main
from ravencam.cli import propose  # noqa: E402,F401  (one line per command module)
from ravencam.cli import config_cmd  # noqa: E402,F401
from ravencam.cli import arm  # noqa: E402,F401
from ravencam.cli import synth  # noqa: E402,F401
from ravencam.cli import train  # noqa: E402,F401
from ravencam.cli import evaluate  # noqa: E402,F401
from ravencam.cli import evaluate_control  # noqa: E402,F401
from ravencam.cli import drive  # noqa: E402,F401

__all__ = ["app", "main"]
