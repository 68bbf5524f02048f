"""Perceivers for the loop: ``perceive(frame) -> StereoDetections``, the loop's pluggable perception stage.

Anything with that signature plugs in (an asynchronous detector with a tracker included); the loop times
the call as its ``perception`` stage. :func:`truth_perceiver` is the renderer's ground truth (simulated
frames only); :func:`model_perceiver` runs a trained checkpoint on both eyes in one batch.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from ravencam.errors import SourceError
from ravencam.geometry.detections import StereoDetections
from ravencam.pipeline.loop import Perceive

if TYPE_CHECKING:
    from ravencam.sources.frames import StereoFrame

__all__ = ["Perceive", "truth_perceiver", "model_perceiver", "TRUTH_LABEL"]

TRUTH_LABEL = "renderer ground truth"


def truth_perceiver(frame: StereoFrame) -> StereoDetections:
    """What a perfect detector reports for a simulated frame (:func:`ravencam.scene.truth_detections`).

    Raises:
        SourceError: the frame has no truth (it does not come from the ``sim`` source).
    """
    from ravencam.scene.truth import truth_detections

    if frame.truth is None:
        raise SourceError(f"camera '{frame.source}' has no ground truth; give --weights W (a trained model)")
    return truth_detections(frame.truth)


def model_perceiver(weights: str | Path, **kwargs: Any) -> Perceive:
    """A perceiver running the checkpoint ``weights`` on both eyes in one batch (torch loaded here)."""
    from ravencam.perception.detector import Detector  # torch only when a model is asked for

    detector = Detector.from_checkpoint(weights, **kwargs)

    def perceive(frame: StereoFrame) -> StereoDetections:
        left, right = detector.detect([frame.left, frame.right])
        return StereoDetections(tuple(left), tuple(right))

    return perceive
