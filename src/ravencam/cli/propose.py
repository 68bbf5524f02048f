"""``ravencam propose``: one stereo pair's detections (and a pose) in, the proposed camera move out."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from ravencam.cli.app import app, fail
from ravencam.cli.config_cmd import CONFIG_OPTION_HELP, SET_OPTION_HELP

__all__ = ["propose"]


@app.command()
def propose(
    detections: Optional[Path] = typer.Option(
        None, "--detections", "-d", help="Detections JSON of one stereo pair (docs/formats.md).", show_default=False
    ),
    pose: Optional[Path] = typer.Option(
        None, "--pose", "-p", help="Camera pose JSON in the arm frame; default: the camera frame.", show_default=False
    ),
    as_json: bool = typer.Option(False, "--json", help="Print every intermediate number as one JSON object."),
    config: Optional[Path] = typer.Option(None, "--config", "-c", help=CONFIG_OPTION_HELP),
    set_: Optional[list[str]] = typer.Option(None, "--set", "-s", help=SET_OPTION_HELP),
) -> None:
    """Propose a camera move (zoom, tilt, pan) for one stereo pair's detections."""
    from ravencam.config.loader import settings_from_options
    from ravencam.formats import load_detections, load_pose
    from ravencam.pipeline.frame import analyze_frame

    if detections is None:
        fail("give the detections of one stereo pair with --detections DETS.json")
    settings, _ = settings_from_options(config, set_ or ())
    dets = load_detections(detections, settings.classes)
    camera_pose = load_pose(pose) if pose is not None else None
    analysis = analyze_frame(dets, camera_pose, settings)
    if as_json:
        typer.echo(json.dumps(analysis.to_json(), indent=2))
    else:
        typer.echo(analysis.proposal.summary())
