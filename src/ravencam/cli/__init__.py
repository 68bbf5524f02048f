"""The ``ravencam`` command line: parses, delegates, reports. Heavy layers are imported lazily.

Each command group lives in its own module and registers itself on :data:`app` when imported below.
Keep their top-level imports light (no torch, cv2, serial): ``ravencam --help`` must start fast.
"""

from __future__ import annotations

from ravencam.cli import (
    arm,  # noqa: E402,F401
    config_cmd,  # noqa: E402,F401
    drive,  # noqa: E402,F401
    evaluate,  # noqa: E402,F401
    evaluate_control,  # noqa: E402,F401
    propose,  # noqa: E402,F401  (one line per command module)
    synth,  # noqa: E402,F401
    train,  # noqa: E402,F401
)
from ravencam.cli.app import app, main

__all__ = ["app", "main"]
