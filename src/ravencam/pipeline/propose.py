"""``ravencam propose`` on images: a stereo pair from files → (rectified) images → detections → analysis.

The CLI parses; this module reads the pair (:func:`ravencam.sources.images.read_image`; one size; a grey,
or mixed grey and colour, pair is warned about), rectifies it with a calibration or scales the camera
model to it, runs the model and writes the annotated picture.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ravencam.config.limits import InputLimits
from ravencam.config.settings import Settings
from ravencam.errors import CalibrationError, InputError
from ravencam.geometry.detections import StereoDetections

__all__ = ["read_pair", "fit_camera", "detect_pair", "write_annotation"]


def read_pair(
    left: Path, right: Path, limits: InputLimits = InputLimits()
) -> tuple[tuple[np.ndarray, np.ndarray], str | None]:
    """Both images ``(H, W, 3)`` uint8 RGB, and a warning to show for a grey or mixed pair (or None).

    Raises:
        InputError: a file is missing or no image, larger than ``limits`` allow (checked from its header,
            before decoding), or the sizes differ.
    """
    from ravencam.sources.images import check_pair_colour, read_image

    images = read_image(left, limits=limits), read_image(right, limits=limits)
    (h_l, w_l), (h_r, w_r) = images[0].shape[:2], images[1].shape[:2]
    if (w_l, h_l) != (w_r, h_r):
        raise InputError(
            f"{left} is {w_l} × {h_l} px but {right} is {w_r} × {h_r} px; a stereo pair has one size"
        )
    return images, check_pair_colour(images[0], images[1], str(left), str(right))


def fit_camera(
    images: tuple[np.ndarray, np.ndarray], settings: Settings, calibration: Path | None, name: str
) -> tuple[tuple[np.ndarray, np.ndarray], Settings, str | None]:
    """Rectify the raw pair with the ZED ``calibration``, or scale the camera model to the images' size.

    Returns the images, the settings with the camera they need, and a warning to show (or None).
    """
    h, w = images[0].shape[:2]
    if calibration is not None:
        from ravencam.config.zed import load_zed_conf, zed_resolution_of
        from ravencam.sources.rectify import Rectifier

        try:
            resolution = zed_resolution_of(w, h)
        except CalibrationError as err:
            raise CalibrationError(f"{calibration}: cannot rectify {name}: {err}") from err
        rectifier = Rectifier(load_zed_conf(calibration, resolution))
        return rectifier.rectify(*images), settings.model_copy(update={"camera": rectifier.camera}), None
    cam = settings.camera
    if (w, h) == (cam.width, cam.height):
        return images, settings, None
    note = (
        f"warning: images are {w} × {h} px, the camera model {cam.width} × {cam.height}; "
        "intrinsics scaled to the images (give --calibration or set [camera] for exact ones)"
    )
    return images, settings.model_copy(update={"camera": cam.scaled(w, h)}), note


def detect_pair(images: tuple[np.ndarray, np.ndarray], weights: Path, settings: Settings) -> StereoDetections:
    """The checkpoint ``weights`` run on a pair as the lockstep loop runs it (no clock to keep up with):
    the loop's detector (:func:`~ravencam.pipeline.perceiver.detector_for_loop`: ``perception.proposals``,
    ``min_score``, in ``left+match`` the one look's thresholds, float32 under ``precision = auto``) in the
    ``perception.stereo`` mode (``auto`` is ``both`` here), so an object that pairing leaves seen in one
    eye only is found in the other by stereo matching (torch loaded here)."""
    from ravencam.pipeline.perceiver import detector_for_loop, stereo_detect
    from ravencam.sources.frames import StereoFrame

    detector = detector_for_loop(weights, settings, lockstep=True)
    detect = stereo_detect(detector, settings, lockstep=True)
    return detect(StereoFrame(images[0], images[1], 0.0, 0, "pair"))


def write_annotation(path: Path, images: Any, analysis: Any, settings: Settings) -> Path:
    """Both eyes with detections, pairs and the image-plane figure, to ``path`` (.png, .jpg, …).

    Raises:
        OutputError: ``path`` is no image name, exists, is a link, or cannot be written (one sentence).
    """
    from ravencam.pipeline.annotate import annotate_pair
    from ravencam.sources.images import write_image

    picture = annotate_pair(images[0], images[1], analysis, settings, analysis.proposal.summary()[:100])
    return write_image(path, picture, what="annotated image", overwrite=True)
