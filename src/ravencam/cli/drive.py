"""``ravencam drive``, ``ravencam demo`` and ``ravencam replay``: the closed loop, live or recorded."""

from __future__ import annotations

import json
from enum import StrEnum
from pathlib import Path

import typer
from typer.core import TyperCommand

from ravencam.cli.app import app, fail
from ravencam.cli.config_cmd import CONFIG_OPTION_HELP, SET_OPTION_HELP

__all__ = ["drive", "demo", "replay"]


class Autonomy(StrEnum):
    on = "on"
    shadow = "shadow"
    off = "off"


class Perception(StrEnum):
    truth = "truth"
    model = "model"


_SCENARIO_HELP = "simulated scenario: displaced, transfer, leaving, one_grasper"
_VIEW_HELP = "serve the live view in the browser at [HOST:]PORT (alone: 127.0.0.1:8765; docs/view.md)"
_VIEW_TOKEN_HELP = "with --view: the control token (default: a new one, printed in the view's URL)"


class _ViewCommand(TyperCommand):
    """A command whose ``--view`` may come without its address (``demo --view``)."""

    def parse_args(self, ctx, args):
        from ravencam.view.address import with_default_view  # pure; no web framework imported

        return super().parse_args(ctx, with_default_view(list(args)))


def _view_options(view: str | None, token: str | None) -> None:
    if token is not None and view is None:
        fail("--view-token needs --view [HOST:]PORT")
    if view is not None:
        from ravencam.view.address import parse_address

        parse_address(view)  # a bad address fails before anything opens


def _live_view(view: str | None, token: str | None):
    """The view's hub as a loop observer while the block runs, or no observer without --view."""
    import contextlib

    if view is None:
        return contextlib.nullcontext(None)
    from ravencam.view.attach import live_view

    return live_view(view, token, lambda line: typer.echo(line, err=True))


@app.command(cls=_ViewCommand)
def drive(
    port: str | None = typer.Option(None, "--port", "-p", help="arm serial device (default: arm.port)"),
    camera: str = typer.Option(..., "--camera", help="zed:INDEX, video:FILE, pairs:DIR or sim"),
    weights: Path | None = typer.Option(
        None, "--weights", "-w", help="trained Mask R-CNN checkpoint (default: the shipped model)"
    ),
    perception: Perception = typer.Option(
        Perception.model,
        "--perception",
        help="model: --weights or the shipped model; truth: the renderer's ground truth (--camera sim only)",
    ),
    autonomy: Autonomy = typer.Option(
        Autonomy.shadow, "--autonomy", help="on: move; shadow: propose and log; off: log"
    ),
    record: Path | None = typer.Option(None, "--record", help="folder for the JSONL run log (and frames)"),
    overwrite: bool = typer.Option(False, "--overwrite", help="with --record: replace an existing run log"),
    annotate_every: int = typer.Option(
        0, "--annotate-every", min=0, help="with --record: an annotated frame every N steps"
    ),
    steps: int | None = typer.Option(
        None, "--steps", min=1, help="stop after N frames (default: until the source ends or Ctrl-C)"
    ),
    protocol: str | None = typer.Option(None, "--protocol", help="framed or legacy (default: arm.protocol)"),
    calibration: Path | None = typer.Option(
        None, "--calibration", help="ZED SN<serial>.conf to rectify raw frames"
    ),
    scenario: str = typer.Option("transfer", "--scenario", help=_SCENARIO_HELP),
    seed: int = typer.Option(0, "--seed", help="scene seed for --camera sim"),
    lockstep: bool = typer.Option(
        False,
        "--lockstep",
        help="detect every frame before the next (with --camera sim: the scene waits for perception); default: the detector runs in a process of its own on the newest frame and the loop tracks in between",
    ),
    view: str | None = typer.Option(None, "--view", metavar="[HOST:]PORT", help=_VIEW_HELP),
    view_token: str | None = typer.Option(None, "--view-token", help=_VIEW_TOKEN_HELP),
    config: Path | None = typer.Option(None, "--config", "-c", help=CONFIG_OPTION_HELP),
    set_: list[str] | None = typer.Option(None, "--set", "-s", help=SET_OPTION_HELP),
) -> None:
    """Run the closed loop on an arm and a camera (shadow mode by default: propose, log, never move)."""
    from ravencam.config.loader import settings_from_options

    _view_options(view, view_token)
    if weights is not None and perception is Perception.truth:
        fail("give either --weights W or --perception truth, not both")
    if perception is Perception.truth and camera.strip() != "sim":
        fail(
            f"--perception truth needs the renderer's ground truth, which only --camera sim has (got '{camera}')"
        )
    if weights is not None and not weights.is_file():
        fail(f"{weights}: weights file not found")
    settings, _ = settings_from_options(config, set_ or ())
    if perception is Perception.model and weights is None:
        weights = _shipped_model()
    if protocol is not None:
        if protocol not in ("framed", "legacy"):
            fail(f"--protocol {protocol!r}: expected framed or legacy")
        settings = settings.model_copy(update={"arm": settings.arm.model_copy(update={"protocol": protocol})})
    calib = None
    if calibration is not None:
        from ravencam.config.zed import load_zed_conf

        calib = load_zed_conf(calibration)
    if port is None:
        port = settings.arm.port
    if not port:
        fail("give the arm's serial port: --port PATH, or set arm.port in the configuration")
    from ravencam.pipeline.report import summary_lines
    from ravencam.pipeline.session import drive as run

    with _live_view(view, view_token) as hub:
        result, label = run(
            port,
            camera,
            settings,
            weights=weights,
            autonomy=autonomy.value,
            steps=steps,
            record=record,
            overwrite=overwrite,
            annotate_every=annotate_every,
            scenario=scenario,
            seed=seed,
            calibration=calib,
            lockstep=lockstep,
            observers=[hub] if hub else [],
        )
    if result.interrupted:
        typer.echo("interrupted: the arm holds and the port is closed", err=True)
    for line in summary_lines(result.metrics, label, health=result.health, timing=result.timing):
        typer.echo(line)
    if result.failure:
        fail(result.failure, code=1)
    if result.arm_silent:
        fail(
            f"the arm stayed silent for {result.health['longest_silence_s']:.1f} s (limit "
            f"{result.health['silent_limit_s']:g} s): is the arm or its simulator paused or unplugged?",
            code=1,
        )


def _shipped_model() -> Path:
    from ravencam.perception.default_model import default_model_path

    path = default_model_path()
    typer.echo(
        f"using the shipped model {path.name}, trained on synthetic scenes only (docs/model-card.md); "
        "give --weights W for yours",
        err=True,
    )
    return path


@app.command(cls=_ViewCommand)
def demo(
    steps: int = typer.Option(
        200,
        "--steps",
        min=10,
        help="script frames to run (10 a second on the clock; with --lockstep, one per loop step)",
    ),
    out: Path = typer.Option(Path("demo-out"), "--out", help="folder for the run log, frames and video"),
    scenario: str = typer.Option("transfer", "--scenario", help=_SCENARIO_HELP),
    seed: int = typer.Option(0, "--seed", help="scene seed"),
    perception: Perception = typer.Option(
        Perception.model,
        "--perception",
        help="model: --weights or the shipped model; truth: the renderer's ground truth",
    ),
    weights: Path | None = typer.Option(
        None, "--weights", "-w", help="checkpoint for --perception model (default: the shipped model)"
    ),
    displaced: bool = typer.Option(
        True,
        "--displaced/--composed",
        help="start from a poorly placed camera, or where the scene was composed for",
    ),
    lockstep: bool = typer.Option(
        False,
        "--lockstep",
        help="the scene waits for perception (reproducible figures); default: it runs on the clock while perception works",
    ),
    as_json: bool = typer.Option(False, "--json", help="print the figures as JSON"),
    view: str | None = typer.Option(None, "--view", metavar="[HOST:]PORT", help=_VIEW_HELP),
    view_token: str | None = typer.Option(None, "--view-token", help=_VIEW_TOKEN_HELP),
    config: Path | None = typer.Option(None, "--config", "-c", help=CONFIG_OPTION_HELP),
    set_: list[str] | None = typer.Option(None, "--set", "-s", help=SET_OPTION_HELP),
) -> None:
    """The whole system with no hardware: simulated arm on a pty, rendered scene, closed loop."""
    from ravencam.config.loader import settings_from_options
    from ravencam.sources.world import SCENARIOS, demo_offset

    _view_options(view, view_token)
    if scenario not in SCENARIOS:
        fail(f"--scenario {scenario!r}: expected one of {', '.join(SCENARIOS)}")
    if weights is not None and perception is Perception.truth:
        fail("give either --weights W or --perception truth, not both")
    if weights is not None and not weights.is_file():
        fail(f"{weights}: weights file not found")
    settings, sources = settings_from_options(config, set_ or ())
    if perception is Perception.model and weights is None:
        weights = _shipped_model()
    from ravencam.pipeline.demo import demo_settings, run_simulated
    from ravencam.pipeline.perceiver import loop_perceiver
    from ravencam.pipeline.report import summary_lines
    from ravencam.pipeline.session import StatusLine

    model = perception is Perception.model
    settings, note = demo_settings(settings, sources, model=model and lockstep)
    if note:
        typer.echo(note, err=True)
    perceive, label = loop_perceiver(weights if model else None, settings, lockstep=lockstep)
    mode = "lockstep" if lockstep else "latency-faithful"
    typer.echo(
        f"demo: scenario {scenario}, {steps} {'steps' if lockstep else 'script frames'}, mode {mode}, "
        f"perception: {label}",
        err=True,
    )
    offset = demo_offset(scenario, displaced)
    try:
        with _live_view(view, view_token) as hub:
            run = run_simulated(
                scenario,
                steps=steps,
                seed=seed,
                settings=settings,
                perceive=perceive if model else None,
                perception=label,
                out_dir=out,
                offset=offset,
                observers=[StatusLine(), *([hub] if hub else [])],
                lockstep=lockstep,
            )
    finally:
        getattr(perceive, "close", lambda: None)()
    if as_json:
        typer.echo(
            json.dumps(
                {
                    "mode": run.mode,
                    "metrics": run.metrics,
                    "timing": run.timing,
                    "perception": run.perception_metrics,
                    "link": run.link,
                    "files": [str(f) for f in run.files],
                },
                indent=2,
            )
        )
        return
    for line in summary_lines(run.metrics, label, run.perception_metrics, timing=run.timing):
        typer.echo(line)
    typer.echo(
        f"{'written':<33}  {out}/ (run.jsonl, run.avi{', run.gif' if any(f.suffix == '.gif' for f in run.files) else ''}, "
        f"{sum(f.suffix == '.png' for f in run.files)} annotated frames)"
    )


@app.command(cls=_ViewCommand)
def replay(
    log: Path = typer.Argument(..., help="run log (run.jsonl) written by drive --record or demo"),
    as_json: bool = typer.Option(False, "--json", help="print the figures as JSON"),
    view: str | None = typer.Option(
        None, "--view", metavar="[HOST:]PORT", help=f"{_VIEW_HELP}: scrub the run step by step until Ctrl-C"
    ),
    view_token: str | None = typer.Option(None, "--view-token", help=_VIEW_TOKEN_HELP),
    config: Path | None = typer.Option(None, "--config", "-c", help=CONFIG_OPTION_HELP),
    set_: list[str] | None = typer.Option(None, "--set", "-s", help=SET_OPTION_HELP),
) -> None:
    """Re-score a recorded run with the closed-loop figures, without hardware (--view: scrub it in the browser)."""
    from ravencam.config.loader import settings_from_options
    from ravencam.pipeline.report import summary_lines
    from ravencam.pipeline.runlog import replay_run

    _view_options(view, view_token)
    settings, _ = settings_from_options(config, set_ or ())
    if view is not None:
        from ravencam.view.attach import serve_replay

        serve_replay(log, settings, view, view_token, lambda line: typer.echo(line, err=True))
        return
    metrics, bad = replay_run(log, settings)
    if as_json:
        typer.echo(json.dumps({"metrics": metrics, "unreadable_lines": bad}, indent=2))
        return
    for line in summary_lines(metrics):
        typer.echo(line)
    if bad:
        typer.echo(f"{bad} unreadable line(s) skipped", err=True)
