"""What to install when a dependency cannot be imported (torch installed ``--no-deps``, or broken).

torch, torchvision and pycocotools are core dependencies of ravencam (``pip install ravencam`` brings
them); this turns the ``ImportError`` of an environment that lacks one anyway into one sentence saying
what to install, for the CLI to print.
"""

from __future__ import annotations

import os

__all__ = ["PERCEPTION_PACKAGES", "missing_dependency"]

PERCEPTION_PACKAGES = ("torch", "torchvision", "pycocotools")


def _package_of(err: ImportError) -> str | None:
    name = (err.name or "").split(".")[0]
    if name in PERCEPTION_PACKAGES:
        return name
    # a package that is present but broken fails inside itself, often without a module name
    tb = err.__traceback__
    last = None
    while tb is not None:
        last = tb.tb_frame.f_code.co_filename
        tb = tb.tb_next
    if last is not None:
        parts = last.split(os.sep)
        for package in PERCEPTION_PACKAGES:
            if package in parts:
                return package
    return None


def missing_dependency(err: ImportError) -> str | None:
    """One sentence for an ``ImportError`` of torch, torchvision or pycocotools; None for any other."""
    package = _package_of(err)
    if package is None:
        return None
    why = str(err).splitlines()[0] if str(err) else type(err).__name__
    return (
        f"this command needs {package}, which cannot be imported here ({why}); install ravencam's "
        "perception dependencies with `pip install torch torchvision pycocotools`"
    )
