"""What ``--view`` does in ``drive``, ``demo`` and ``replay``: start the server, print the URL, clean up."""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from ravencam.view.address import is_loopback, parse_address
from ravencam.view.hub import ViewHub
from ravencam.view.server import ViewServer

__all__ = ["live_view", "serve_replay"]

Echo = Callable[[str], None]


def _announce(server: ViewServer, echo: Echo) -> None:
    echo(f"view: {server.url_with_token}")
    if not is_loopback(server.host):
        echo(
            f"view: listening on {server.host}, reachable from other machines: watching and the controls "
            "need the token in this URL"
        )


@contextlib.contextmanager
def live_view(address: str | None, token: str | None, echo: Echo, settings: Any = None) -> Iterator[ViewHub]:
    """A :class:`ViewHub` to add to the loop's observers, served at ``address`` (``[HOST:]PORT``) while
    the block runs; the URL (with the token) goes to ``echo``."""
    host, port = parse_address(address)
    hub = ViewHub(settings)
    with ViewServer(hub, host=host, port=port, token=token) as server:
        _announce(server, echo)
        yield hub


def serve_replay(
    log: str | Path,
    settings: Any,
    address: str | None,
    token: str | None,
    echo: Echo,
    until: threading.Event | None = None,
) -> None:
    """Serve the recorded run ``log`` until Ctrl-C (or ``until`` is set)."""
    from ravencam.pipeline.runlog import read_run_log
    from ravencam.view.replay import ReplayRun

    records, bad = read_run_log(log)
    host, port = parse_address(address)
    run = ReplayRun(Path(log), records, settings)
    with ViewServer(run, host=host, port=port, token=token) as server:
        _announce(server, echo)
        echo(
            f"view: {len(records)} steps, left eye from {run.images}"
            + (f"; {bad} unreadable line(s) skipped" if bad else "")
            + "; Ctrl-C to quit"
        )
        until = until or threading.Event()
        try:
            while not until.wait(0.5):  # Event.wait with a timeout keeps Ctrl-C deliverable
                pass
        except KeyboardInterrupt:
            pass
