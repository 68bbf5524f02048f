"""``ravencam propose``: one stereo pair (images, or their detections) and a pose in, the proposed move out."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from ravencam.cli.app import app, fail
from ravencam.cli.config_cmd import CONFIG_OPTION_HELP, SET_OPTION_HELP

__all__ = ["propose"]


@app.command()
def propose(
    left: Path | None = typer.Argument(
        None, help="Left image of a stereo pair (with RIGHT).", show_default=False
    ),
    right: Path | None = typer.Argument(None, help="Right image of the pair.", show_default=False),
    detections: Path | None = typer.Option(
        None,
        "--detections",
        "-d",
        help="Detections JSON of one stereo pair (docs/formats.md), instead of images.",
        show_default=False,
    ),
    weights: Path | None = typer.Option(
        None,
        "--weights",
        "-w",
        help="Mask R-CNN checkpoint for images; default: the shipped model (synthetic scenes).",
    ),
    pose: Path | None = typer.Option(
        None,
        "--pose",
        "-p",
        help="Camera pose JSON in the arm frame; default: the camera frame.",
        show_default=False,
    ),
    calibration: Path | None = typer.Option(
        None, "--calibration", help="ZED SN<serial>.conf: rectify the images first."
    ),
    annotate: Path | None = typer.Option(
        None, "--annotate", help="Write both eyes with detections, pairs and the image-plane figure (PNG)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print every intermediate number as one JSON object."),
    config: Path | None = typer.Option(None, "--config", "-c", help=CONFIG_OPTION_HELP),
    set_: list[str] | None = typer.Option(None, "--set", "-s", help=SET_OPTION_HELP),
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
    images, grey = None, None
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
        from ravencam.pipeline.propose import detect_pair, fit_camera, read_pair

        images, grey = read_pair(left, right, settings.limits)
        images, settings, note = fit_camera(images, settings, calibration, left.name)
        if note:
            typer.echo(note, err=True)
        if grey and not as_json:  # with --json it is in the output's "warnings"
            typer.echo(grey, err=True)
        dets = detect_pair(images, weights, settings)
    analysis = analyze_frame(dets, camera_pose, settings)
    if annotate is not None:
        from ravencam.pipeline.propose import write_annotation

        write_annotation(annotate, images, analysis, settings)
    if as_json:
        out = analysis.to_json()
        out["detections"] = dets.to_json()
        if grey:
            out["warnings"] = [grey]
        typer.echo(json.dumps(out, indent=2))
    else:
        typer.echo(analysis.proposal.summary())
