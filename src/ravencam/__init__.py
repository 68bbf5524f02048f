"""ravencam: autonomous stereo endoscope camera control for surgical robots.

Layers (docs/design.md): ``config`` → ``geometry`` → ``control``, with ``perception``,
``scene``, ``sources`` and ``ibis`` at the edges and ``pipeline``/``cli`` wiring them together.
Importing ``ravencam`` imports no heavy dependency.
"""

from __future__ import annotations

from ravencam.errors import RavencamError

__all__ = ["__version__", "RavencamError"]


def __getattr__(name: str) -> str:
    # Resolved on first use: reading package metadata costs tens of ms that every start-up would pay.
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            value = version("ravencam")
        except PackageNotFoundError:  # running from a source tree that is not installed
            value = "0.0.0+unknown"
        globals()["__version__"] = value
        return value
    raise AttributeError(f"module 'ravencam' has no attribute {name!r}")
