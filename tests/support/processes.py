"""Child processes that answer Ctrl-C even when the test run itself ignores it."""

from __future__ import annotations

import signal
import subprocess
from typing import Any


def _default_sigint() -> None:
    # A job started in the background (nohup, `&`, some CI runners) inherits SIGINT ignored, and Python
    # then installs no KeyboardInterrupt handler: give the child the default back before it execs.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def popen_interruptible(args: list[str], **kwargs: Any) -> subprocess.Popen:
    """:class:`subprocess.Popen` whose child takes SIGINT as Ctrl-C, whatever the parent ignores."""
    return subprocess.Popen(args, preexec_fn=_default_sigint, **kwargs)
