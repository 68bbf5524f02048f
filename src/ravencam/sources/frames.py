"""What every camera source delivers: :class:`StereoFrame` (the one frame type of ravencam, from the
sources through the closed loop), and the :class:`CameraSource` protocol."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ravencam.config.camera import StereoCamera
from ravencam.errors import SourceError

__all__ = ["StereoFrame", "CameraSource", "SourceBase", "Clock", "check_eye_size"]

Clock = Callable[[], float]


@dataclass(frozen=True)
class StereoFrame:
    """One rectified stereo pair as a source delivered it.

    ``left``, ``right``: ``(H, W, 3)`` uint8 **RGB** (the order of :mod:`ravencam.scene`'s renderer and of
    the detector's input; OpenCV's BGR is converted at the source). ``t_s``: capture time on the source's
    injected clock, s (taken when the frame was grabbed, or for a rendered frame when its pose was
    sampled). ``index``: 0, 1, 2, … in delivery order. ``source``: what delivered it, for logs and
    messages (the camera spec; for an image folder, the left image's path). ``truth``: the renderer's
    :class:`~ravencam.scene.truth.PairTruth` (positions in the arm frame) for a simulated frame, else None.
    """

    left: np.ndarray
    right: np.ndarray
    t_s: float
    index: int
    source: str
    truth: Any = None

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` px of one eye."""
        return self.left.shape[1], self.left.shape[0]


@runtime_checkable
class CameraSource(Protocol):
    """A stream of :class:`StereoFrame`; ``read()`` returns None at the end of a finite stream.

    ``camera`` is the rectified camera model of the frames it delivers (after rectification where a
    calibration was given), the one geometry must use for them. Use it as a context manager, or call
    ``close()``; a closed source reads None.
    """

    camera: StereoCamera

    def read(self) -> StereoFrame | None: ...

    def close(self) -> None: ...

    def __enter__(self) -> CameraSource: ...

    def __exit__(self, *exc: object) -> None: ...


class SourceBase:
    """Context manager, iteration and the frame counter shared by the sources."""

    camera: StereoCamera

    def __init__(self, spec: str, clock: Clock) -> None:
        self.spec = spec
        self.clock = clock
        self.closed = False
        self._next_index = 0

    def read(self) -> StereoFrame | None:  # pragma: no cover - every source overrides it
        raise NotImplementedError

    def close(self) -> None:
        self.closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __iter__(self) -> Iterator[StereoFrame]:
        while (frame := self.read()) is not None:
            yield frame

    def _frame(
        self, left: np.ndarray, right: np.ndarray, t_s: float, source: str | None = None, truth: Any = None
    ) -> StereoFrame:
        frame = StereoFrame(left, right, float(t_s), self._next_index, source or self.spec, truth)
        self._next_index += 1
        return frame


def check_eye_size(spec: str, what: str, image: np.ndarray, camera: StereoCamera, fix: str) -> None:
    """Raise a SourceError naming ``spec`` when one eye's ``image`` is not ``camera``'s size."""
    height, width = image.shape[:2]
    if (width, height) != (camera.width, camera.height):
        raise SourceError(
            f"camera '{spec}': {what} is {width}×{height} px per eye, but the camera model is "
            f"{camera.width}×{camera.height} px per eye; {fix}"
        )
