"""The live view in the browser: ``drive``/``demo --view`` and ``replay --view`` (docs/view.md).

:class:`ViewHub` is the loop's observer (it never blocks the loop); :class:`ViewServer` serves the page,
the frames and the two controls (autonomy and STOP) over aiohttp; :class:`ReplayRun` serves a recorded run.
The names are imported on first use, so the CLI's option parsing (``ravencam.view.address``) loads
neither the web framework nor OpenCV.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "ViewHub",
    "ViewServer",
    "ReplayRun",
    "Snapshot",
    "parse_address",
    "is_loopback",
    "DEFAULT_HOST",
    "DEFAULT_PORT",
    "TOKEN_HEADER",
]

_HOME = {
    "ViewHub": "hub",
    "Snapshot": "hub",
    "ViewServer": "server",
    "TOKEN_HEADER": "server",
    "ReplayRun": "replay",
    "parse_address": "address",
    "is_loopback": "address",
    "DEFAULT_HOST": "address",
    "DEFAULT_PORT": "address",
}


def __getattr__(name: str) -> Any:
    if name not in _HOME:
        raise AttributeError(f"module 'ravencam.view' has no attribute {name!r}")
    return getattr(importlib.import_module(f"ravencam.view.{_HOME[name]}"), name)
