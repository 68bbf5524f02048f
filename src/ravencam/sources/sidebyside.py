"""Side-by-side stereo through OpenCV ``VideoCapture``: the ZED Mini over UVC, and video files.

The ZED Mini is a plain UVC camera: at HD720 it delivers 2560×720 frames, the left eye in the left
half. No vendor SDK is needed; rectification comes from its calibration file
(:class:`~ravencam.sources.rectify.Rectifier`). A side-by-side video goes through the same
:class:`SideBySideSource` once its capture is open, which is how the ZED path is tested.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np

from ravencam.config.camera import StereoCalibration, StereoCamera
from ravencam.errors import SourceError
from ravencam.sources.frames import Clock, SourceBase, StereoFrame
from ravencam.sources.rectify import Rectifier

__all__ = ["SideBySideSource", "Capture", "open_zed", "open_video", "split_side_by_side"]


class Capture(Protocol):
    """What :class:`SideBySideSource` needs of a ``cv2.VideoCapture``."""

    def read(self) -> tuple[bool, Any]: ...

    def release(self) -> None: ...


def split_side_by_side(frame_bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A side-by-side OpenCV frame ``(H, 2W, 3)`` BGR as ``(left, right)``, each ``(H, W, 3)`` RGB."""
    half = frame_bgr.shape[1] // 2
    return (
        cv2.cvtColor(frame_bgr[:, :half], cv2.COLOR_BGR2RGB),
        cv2.cvtColor(frame_bgr[:, half:], cv2.COLOR_BGR2RGB),
    )


class SideBySideSource(SourceBase):
    """Stereo frames from an open side-by-side capture, rectified when a calibration is given.

    Args:
        capture: an opened ``cv2.VideoCapture`` (camera or file); released by :meth:`close`.
        spec: the camera spec, for frames' ``source`` and messages.
        camera: the camera model of the (already rectified) eyes; ignored with ``calibration``.
        calibration: raw calibration of the eyes; frames are rectified and ``camera`` becomes the
            rectified model.
        live: a camera (a failed read is an error) rather than a file (a failed read is the end).
        clock: gives each frame's ``t_s``, read right after the frame is grabbed.
    """

    def __init__(
        self,
        capture: Capture,
        spec: str,
        *,
        camera: StereoCamera | None = None,
        calibration: StereoCalibration | None = None,
        live: bool = False,
        clock: Clock = time.monotonic,
    ) -> None:
        super().__init__(spec, clock)
        self._capture = capture
        self.live = live
        self.rectifier = Rectifier(calibration) if calibration is not None else None
        if self.rectifier is not None:
            self.camera = self.rectifier.camera
            self.raw_size = self.rectifier.size
        else:
            self.camera = camera if camera is not None else StereoCamera()
            self.raw_size = (self.camera.width, self.camera.height)

    def read(self) -> StereoFrame | None:
        if self.closed:
            return None
        ok, frame = self._capture.read()
        t_s = self.clock()
        if not ok or frame is None:
            if self.live:
                raise SourceError(
                    f"camera '{self.spec}' stopped delivering frames; check its cable and that no other "
                    "program holds it"
                )
            return None
        eye_w, eye_h = self.raw_size
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.shape[:2] != (eye_h, 2 * eye_w):
            height, width = frame.shape[:2]
            raise self._size_error(f"delivered a {width}×{height} px frame")
        left, right = split_side_by_side(frame)
        if self.rectifier is not None:
            left, right = self.rectifier.rectify(left, right)
        return self._frame(left, right, t_s)

    def _size_error(self, what: str) -> SourceError:
        eye_w, eye_h = self.raw_size
        return SourceError(
            f"camera '{self.spec}' {what}, but a side-by-side frame of this camera is {2 * eye_w}×{eye_h} px "
            f"(two {eye_w}×{eye_h} eyes, colour); give the camera model or calibration of this stream "
            "(ravencam config camera)"
        )

    def close(self) -> None:
        if not self.closed:
            self._capture.release()
        super().close()


def open_zed(
    spec: str,
    device: int | str,
    *,
    camera: StereoCamera | None = None,
    calibration: StereoCalibration | None = None,
    clock: Clock = time.monotonic,
) -> SideBySideSource:
    """The ZED Mini at ``device`` (an index, or a path such as ``/dev/video0``), asked for side-by-side
    frames of the calibration's (else the camera's) eye size."""
    capture = cv2.VideoCapture(device)
    if not capture.isOpened():
        capture.release()
        raise SourceError(
            f"camera '{spec}' did not open: no camera at {device!r}; plug the ZED Mini in, list the devices "
            "with `ls /dev/video*`, or try another index"
        )
    eye = calibration if calibration is not None else (camera or StereoCamera())
    # UVC picks the ZED's resolution from the requested frame size (2560×720 is HD720).
    capture.set(cv2.CAP_PROP_FRAME_WIDTH, 2 * eye.width)
    capture.set(cv2.CAP_PROP_FRAME_HEIGHT, eye.height)
    return SideBySideSource(capture, spec, camera=camera, calibration=calibration, live=True, clock=clock)


def open_video(
    spec: str,
    path: str | Path,
    *,
    camera: StereoCamera | None = None,
    calibration: StereoCalibration | None = None,
    clock: Clock = time.monotonic,
) -> SideBySideSource:
    """A side-by-side video file; it ends (``read()`` → None) after its last frame."""
    path = Path(path)
    if not path.is_file():
        what = "is a folder, not a video file" if path.is_dir() else "not found"
        raise SourceError(f"camera '{spec}': {path} {what}; give a side-by-side video file as video:FILE")
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        capture.release()
        raise SourceError(
            f"camera '{spec}': OpenCV cannot read {path} as a video; convert it to MJPG .avi or H.264 .mp4"
        )
    source = SideBySideSource(capture, spec, camera=camera, calibration=calibration, live=False, clock=clock)
    # the file says its frame size: a wrong one is refused now, not at the first frame
    width, height = (round(capture.get(p)) for p in (cv2.CAP_PROP_FRAME_WIDTH, cv2.CAP_PROP_FRAME_HEIGHT))
    eye_w, eye_h = source.raw_size
    if width > 0 and height > 0 and (width, height) != (2 * eye_w, eye_h):
        source.close()
        raise source._size_error(f"is a video of {width}×{height} px frames")
    return source
