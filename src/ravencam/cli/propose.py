"""``ravencam propose``: one stereo pair (images, or their detections) and a pose in, the proposed move out."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from ravencam.cli.app import app, fail
from ravencam.cli.config_cmd import CONFIG_OPTION_HELP, SET_OPTION_HELP

__all__ = ["propose"]


def _read_image(path: Path):
    """``(H, W, 3)`` uint8 RGB of an image file (grayscale, alpha and 16-bit images are converted)."""
    import cv2
    import numpy as np

    from ravencam.errors import InputError
    from ravencam.perception.detector import bgr_to_rgb  # images are only read to run a model

    if not path.is_file():
        raise InputError(f"{path}: image file not found")
    data = np.fromfile(str(path), dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None or image.size == 0:
        raise InputError(f"{path}: not a readable image (empty or not PNG/JPEG/TIFF/BMP)")
    return bgr_to_rgb(image, str(path))


@app.command()
def propose(
    left: Optional[Path] = typer.Argument(None, help="Left image of a stereo pair (with RIGHT).", show_default=False),
    right: Optional[Path] = typer.Argument(None, help="Right image of the pair.", show_default=False),
    detections: Optional[Path] = typer.Option(
        None, "--detections", "-d", help="Detections JSON of one stereo pair (docs/formats.md), instead of images.",
        show_default=False,
    ),
    weights: Optional[Path] = typer.Option(None, "--weights", "-w", help="Mask R-CNN checkpoint for images; default: the shipped model (synthetic scenes)."),
    pose: Optional[Path] = typer.Option(
        None, "--pose", "-p", help="Camera pose JSON in the arm frame; default: the camera frame.", show_default=False
    ),
    calibration: Optional[Path] = typer.Option(None, "--calibration", help="ZED SN<serial>.conf: rectify the images first."),
    annotate: Optional[Path] = typer.Option(None, "--annotate", help="Write both eyes with detections, pairs and the image-plane figure (PNG)."),
    as_json: bool = typer.Option(False, "--json", help="Print every intermediate number as one JSON object."),
    config: Optional[Path] = typer.Option(None, "--config", "-c", help=CONFIG_OPTION_HELP),
    set_: Optional[list[str]] = typer.Option(None, "--set", "-s", help=SET_OPTION_HELP),
) -> None:
    """Propose a camera move (zoom, tilt, pan) for one stereo pair: its images, or its detections."""
    from ravencam.config.loader import settings_from_options
    from ravencam.formats import load_detections, load_pose
    from ravencam.pipeline.frame import analyze_frame

    if detections is not None and (left is not None or right is not None):
        fail("give either the LEFT RIGHT images or --detections DETS.json, not both")
    if detections is None and (left is None or right is None):
        fail("give the LEFT and RIGHT images of a stereo pair, or --detections DETS.json")
    if detections is not None and annotate is not None:
        fail("--annotate draws on the images: give LEFT RIGHT instead of --detections")
    settings, _ = settings_from_options(config, set_ or ())
    camera_pose = load_pose(pose) if pose is not None else None
    images = None
    if detections is not None:
        dets = load_detections(detections, settings.classes)
    else:
        if weights is None:
            from ravencam.perception.default_model import default_model_path

            weights = default_model_path()
            typer.echo(
                f"using the shipped model {weights.name}, trained on synthetic scenes only "
                "(docs/model-card.md); give --weights W for yours",
                err=True,
            )
        elif not weights.is_file():
            fail(f"{weights}: weights file not found")
        images = [_read_image(left), _read_image(right)]
        (h_l, w_l), (h_r, w_r) = images[0].shape[:2], images[1].shape[:2]
        if (w_l, h_l) != (w_r, h_r):
            fail(f"{left} is {w_l} × {h_l} px but {right} is {w_r} × {h_r} px; a stereo pair has one size")
        if calibration is not None:
            from ravencam.config.zed import load_zed_conf, zed_resolution_of
            from ravencam.errors import CalibrationError
            from ravencam.sources.rectify import Rectifier

            try:
                resolution = zed_resolution_of(w_l, h_l)
            except CalibrationError as err:
                raise CalibrationError(f"{calibration}: cannot rectify {left.name}: {err}") from err
            rectifier = Rectifier(load_zed_conf(calibration, resolution))
            images = list(rectifier.rectify(images[0], images[1]))
            settings = settings.model_copy(update={"camera": rectifier.camera})
        elif (w_l, h_l) != (settings.camera.width, settings.camera.height):
            cam = settings.camera
            typer.echo(
                f"warning: images are {w_l} × {h_l} px, the camera model {cam.width} × {cam.height}; "
                "intrinsics scaled to the images (give --calibration or set [camera] for exact ones)",
                err=True,
            )
            settings = settings.model_copy(update={"camera": cam.scaled(w_l, h_l)})
        from ravencam.geometry.detections import StereoDetections
        from ravencam.perception.detector import Detector

        detector = Detector.from_checkpoint(weights, classes=settings.classes)
        found = detector.detect(images)
        dets = StereoDetections(tuple(found[0]), tuple(found[1]))
    analysis = analyze_frame(dets, camera_pose, settings)
    if annotate is not None:
        import cv2

        from ravencam.pipeline.annotate import annotate_pair

        picture = annotate_pair(images[0], images[1], analysis, settings, analysis.proposal.summary()[:100])
        if not cv2.imwrite(str(annotate), picture):
            fail(f"{annotate}: cannot write the annotated image (folder missing, or not a .png/.jpg name)")
    if as_json:
        out = analysis.to_json()
        out["detections"] = dets.to_json()
        typer.echo(json.dumps(out, indent=2))
    else:
        typer.echo(analysis.proposal.summary())
