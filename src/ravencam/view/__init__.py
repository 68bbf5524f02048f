"""The live view in the browser: ``drive``/``demo --view`` and ``replay --view`` (docs/view.md).

:class:`ViewHub` is the loop's observer (it never blocks the loop); :class:`ViewServer` serves the page,
the frames and the two controls (autonomy and STOP) over aiohttp; :class:`ReplayRun` serves a recorded run.
"""

from ravencam.view.address import DEFAULT_HOST, DEFAULT_PORT, is_loopback, parse_address
from ravencam.view.hub import Snapshot, ViewHub
from ravencam.view.replay import ReplayRun
from ravencam.view.server import TOKEN_HEADER, ViewServer

__all__ = [
    "DEFAULT_HOST",
    "DEFAULT_PORT",
    "TOKEN_HEADER",
    "ReplayRun",
    "Snapshot",
    "ViewHub",
    "ViewServer",
    "is_loopback",
    "parse_address",
]
