"""``open_camera(spec)``: a camera source from the text of ``--camera``.

=================  ==================================================================================
``zed:INDEX``      the ZED Mini as a UVC camera (index, or a device path ``zed:/dev/video0``)
``video:FILE``     a side-by-side video file, left eye in the left half
``pairs:DIR``      ``DIR/left/`` and ``DIR/right/`` images paired by file name
``sim``            the scene renderer, from a pose provider and a scene provider or a simulated world
=================  ==================================================================================
"""

from __future__ import annotations

import time
from pathlib import Path

from ravencam.config.camera import StereoCalibration, StereoCamera
from ravencam.errors import SourceError
from ravencam.sources.frames import Clock, SourceBase
from ravencam.sources.pairs import PairFolderSource
from ravencam.sources.sidebyside import open_video, open_zed
from ravencam.sources.sim import PoseProvider, SceneProvider, SimCamera
from ravencam.sources.world import SimWorld

__all__ = ["open_camera", "probe_camera", "SCHEMES"]

SCHEMES = ("zed:INDEX", "video:FILE", "pairs:DIR", "sim")


def open_camera(
    spec: str,
    *,
    camera: StereoCamera | None = None,
    calibration: StereoCalibration | None = None,
    pose: PoseProvider | None = None,
    scene: SceneProvider | None = None,
    world: SimWorld | None = None,
    clock: Clock = time.monotonic,
) -> SourceBase:
    """Open the source ``spec`` names (see the module's table).

    ``camera`` is the model of already rectified frames; ``calibration`` (zed, video, pairs) makes the
    source rectify raw frames and deliver the rectified model as its ``camera``. ``pose`` and ``scene``
    (or ``world``) drive ``sim`` (see :class:`~ravencam.sources.sim.SimCamera`). ``clock`` stamps every
    frame.

    Raises:
        SourceError: an unknown scheme, a malformed target, or a source that does not open; the message
            names ``spec`` and how to fix it.
    """
    scheme, sep, target = spec.strip().partition(":")
    if scheme == "sim" and not target:
        if calibration is not None:
            raise SourceError("camera 'sim' renders rectified pairs; drop the calibration for it")
        if pose is None or (scene is None and world is None):
            raise SourceError(
                "camera 'sim' needs the simulated arm's pose and a scene to render; use it with "
                "`ravencam demo`, or `ravencam drive --camera sim` on a simulated arm (`ravencam arm sim`)"
            )
        return SimCamera(pose, scene, world=world, camera=camera, clock=clock, spec="sim")
    if scheme not in ("zed", "video", "pairs") or not sep:
        raise SourceError(f"camera '{spec}' is not a known source; use one of {', '.join(SCHEMES)}")
    if not target:
        raise SourceError(f"camera '{spec}' names no {scheme} target; write it as {_scheme_form(scheme)}")
    if scheme == "zed":
        device: int | str
        if target.isdigit():
            device = int(target)
        elif target.startswith("/dev/"):
            device = target
        else:
            raise SourceError(
                f"camera '{spec}': {target!r} is not a camera index; write zed:0 (an index) or "
                "zed:/dev/video0"
            )
        return open_zed(spec, device, camera=camera, calibration=calibration, clock=clock)
    if scheme == "video":
        return open_video(spec, Path(target), camera=camera, calibration=calibration, clock=clock)
    return PairFolderSource(Path(target), spec, camera=camera, calibration=calibration, clock=clock)


def _scheme_form(scheme: str) -> str:
    return next(form for form in SCHEMES if form.startswith(scheme))


def probe_camera(
    spec: str, *, camera: StereoCamera | None = None, calibration: StereoCalibration | None = None
) -> None:
    """Open and close the source ``spec`` names, so that a bad spec, a missing file or a video of
    another frame size is refused before anything slow starts (a model's load). ``sim`` (it needs the
    arm) and live cameras (``zed``: opened twice, some drivers are slow; its frames are checked as they
    come) are not opened.

    Raises:
        SourceError: as :func:`open_camera`.
    """
    scheme = spec.strip().partition(":")[0]
    if scheme not in ("sim", "zed"):
        open_camera(spec, camera=camera, calibration=calibration).close()
