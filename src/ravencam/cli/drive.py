"""``ravencam drive``, ``ravencam demo`` and ``ravencam replay``: the closed loop, live or recorded."""

from __future__ import annotations

import json
import sys
from enum import Enum
from pathlib import Path
from typing import Optional

import typer

from ravencam.cli.app import app, fail
from ravencam.cli.config_cmd import CONFIG_OPTION_HELP, SET_OPTION_HELP

__all__ = ["drive", "demo", "replay"]


class Autonomy(str, Enum):
    on = "on"
    shadow = "shadow"
    off = "off"


DEMO_MODEL_STALE_S = 3.0  # the demo's hold-on-stale limit with a model (the default is 0.5 s)


class Perception(str, Enum):
    truth = "truth"
    model = "model"


_SCENARIO_HELP = "simulated scenario: displaced, transfer, leaving, one_grasper"


def _status_line(link=None):
    """A live one-line status (rate, per-stage latency, proposal, what was sent, link health)."""

    def show(rec, line) -> None:
        if not sys.stderr.isatty():  # a live line only where someone watches it
            return
        lat = line.get("latency_ms", {})
        total = sum(lat.values())
        prop = (line.get("proposal") or {}).get("commands", "")
        health = ""
        if link is not None:
            c = link.link_counters()
            health = f"  link {'up' if link.link_up else 'DOWN'} crc {c['crc_errors']} retries {c['retries']}"
        msg = (f"\rstep {rec.index:5d}  {1000 / total if total else 0:5.1f} Hz  "
               f"capture {lat.get('capture', 0):5.1f} perception {lat.get('perception', 0):5.1f} "
               f"geometry {lat.get('geometry', 0):4.1f} ms  proposal {prop or '-':3s} sent {rec.sent or '-':3s}"
               f"{health}{'  ' + rec.refused[:50] if rec.refused else ''}")
        sys.stderr.write(msg.ljust(170)[:170])
        sys.stderr.flush()

    return show


@app.command()
def drive(
    port: str = typer.Option(..., "--port", "-p", help="arm serial device or pyserial URL (ibissim://NAME)"),
    camera: str = typer.Option(..., "--camera", help="zed:INDEX, video:FILE, pairs:DIR or sim"),
    weights: Optional[Path] = typer.Option(
        None, "--weights", "-w", help="trained Mask R-CNN checkpoint (default: the shipped model)"
    ),
    perception: Perception = typer.Option(
        Perception.model, "--perception", help="model: --weights or the shipped model; truth: the renderer's ground truth (--camera sim only)"
    ),
    autonomy: Autonomy = typer.Option(Autonomy.shadow, "--autonomy", help="on: move; shadow: propose and log; off: log"),
    record: Optional[Path] = typer.Option(None, "--record", help="folder for the JSONL run log (and frames)"),
    annotate_every: int = typer.Option(0, "--annotate-every", min=0, help="with --record: an annotated frame every N steps"),
    steps: Optional[int] = typer.Option(None, "--steps", min=1, help="stop after N frames (default: until the source ends or Ctrl-C)"),
    protocol: Optional[str] = typer.Option(None, "--protocol", help="framed or legacy (default: arm.protocol)"),
    calibration: Optional[Path] = typer.Option(None, "--calibration", help="ZED SN<serial>.conf to rectify raw frames"),
    scenario: str = typer.Option("transfer", "--scenario", help=_SCENARIO_HELP),
    seed: int = typer.Option(0, "--seed", help="scene seed for --camera sim"),
    config: Optional[Path] = typer.Option(None, "--config", "-c", help=CONFIG_OPTION_HELP),
    set_: Optional[list[str]] = typer.Option(None, "--set", "-s", help=SET_OPTION_HELP),
) -> None:
    """Run the closed loop on an arm and a camera (shadow mode by default: propose, log, never move)."""
    from ravencam.config.loader import settings_from_options

    if weights is not None and perception is Perception.truth:
        fail("give either --weights W or --perception truth, not both")
    if perception is Perception.truth and camera.strip() != "sim":
        fail(f"--perception truth needs the renderer's ground truth, which only --camera sim has (got '{camera}')")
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
    from ravencam.ibis.driver import ArmDriver
    from ravencam.pipeline.drive import model_detector, run_drive
    from ravencam.pipeline.report import summary_lines

    detect = model_detector(weights) if weights is not None else None
    with ArmDriver(port, settings.arm) as driver:
        result = run_drive(driver, camera, settings, detect=detect, autonomy=autonomy.value, steps=steps,
                           record=record, annotate_every=annotate_every, scenario=scenario, seed=seed,
                           calibration=calib, on_step=_status_line(driver))
    sys.stderr.write("\n")
    if result.interrupted:
        typer.echo("interrupted: the arm holds and the port is closed", err=True)
    for line in summary_lines(result.metrics, f"model {weights.name}" if weights else "renderer ground truth"):
        typer.echo(line)


def _shipped_model() -> Path:
    from ravencam.perception.default_model import default_model_path

    path = default_model_path()
    typer.echo(
        f"using the shipped model {path.name}, trained on synthetic scenes only (docs/model-card.md); "
        "give --weights W for yours",
        err=True,
    )
    return path


@app.command()
def demo(
    steps: int = typer.Option(200, "--steps", min=10, help="frames to run"),
    out: Path = typer.Option(Path("demo-out"), "--out", help="folder for the run log, frames and video"),
    scenario: str = typer.Option("transfer", "--scenario", help=_SCENARIO_HELP),
    seed: int = typer.Option(0, "--seed", help="scene seed"),
    perception: Perception = typer.Option(
        Perception.model, "--perception", help="model: --weights or the shipped model; truth: the renderer's ground truth"
    ),
    weights: Optional[Path] = typer.Option(
        None, "--weights", "-w", help="checkpoint for --perception model (default: the shipped model)"
    ),
    displaced: bool = typer.Option(True, "--displaced/--composed", help="start from a poorly placed camera, or where the scene was composed for"),
    as_json: bool = typer.Option(False, "--json", help="print the figures as JSON"),
    config: Optional[Path] = typer.Option(None, "--config", "-c", help=CONFIG_OPTION_HELP),
    set_: Optional[list[str]] = typer.Option(None, "--set", "-s", help=SET_OPTION_HELP),
) -> None:
    """The whole system with no hardware: simulated arm on a pty, rendered scene, closed loop."""
    from ravencam.config.loader import settings_from_options
    from ravencam.pipeline.world import DEMO_OFFSET, SCENARIOS

    if scenario not in SCENARIOS:
        fail(f"--scenario {scenario!r}: expected one of {', '.join(SCENARIOS)}")
    if weights is not None and perception is Perception.truth:
        fail("give either --weights W or --perception truth, not both")
    if weights is not None and not weights.is_file():
        fail(f"{weights}: weights file not found")
    settings, sources = settings_from_options(config, set_ or ())
    if perception is Perception.model and weights is None:
        weights = _shipped_model()
    if perception is Perception.model and sources.get("policy.stale_after_s") == "default":
        # The simulated scene waits for perception, so a slow CPU model makes no frame truly stale.
        settings = settings.model_copy(
            update={"policy": settings.policy.model_copy(update={"stale_after_s": DEMO_MODEL_STALE_S})}
        )
        typer.echo(
            f"demo: the simulated scene waits for the model, so policy.stale_after_s is {DEMO_MODEL_STALE_S} s "
            "instead of 0.5 s (a CPU model takes longer than that per pair; --set policy.stale_after_s=S)",
            err=True,
        )
    from ravencam.pipeline.drive import model_detector
    from ravencam.pipeline.report import summary_lines
    from ravencam.pipeline.simrun import run_simulated

    label = "renderer ground truth" if perception is Perception.truth else f"model {weights.name}"
    detect = model_detector(weights) if perception is Perception.model else None
    typer.echo(f"demo: scenario {scenario}, {steps} steps, perception: {label}", err=True)
    offset = DEMO_OFFSET if displaced and scenario != "displaced" else None  # "displaced" has its own
    run = run_simulated(scenario, steps=steps, seed=seed, settings=settings, detect=detect, perception=label,
                        out_dir=out, offset=offset, on_step=_status_line())
    sys.stderr.write("\n")
    if as_json:
        typer.echo(json.dumps({"metrics": run.metrics, "perception": run.perception_metrics, "link": run.link,
                               "files": [str(f) for f in run.files]}, indent=2))
        return
    for line in summary_lines(run.metrics, label, run.perception_metrics):
        typer.echo(line)
    typer.echo(f"{'written':<33}  {out}/ (run.jsonl, run.avi{', run.gif' if any(f.suffix == '.gif' for f in run.files) else ''}, "
               f"{sum(f.suffix == '.png' for f in run.files)} annotated frames)")


@app.command()
def replay(
    log: Path = typer.Argument(..., help="run log (run.jsonl) written by drive --record or demo"),
    as_json: bool = typer.Option(False, "--json", help="print the figures as JSON"),
    config: Optional[Path] = typer.Option(None, "--config", "-c", help=CONFIG_OPTION_HELP),
    set_: Optional[list[str]] = typer.Option(None, "--set", "-s", help=SET_OPTION_HELP),
) -> None:
    """Re-score a recorded run with the closed-loop figures, without hardware."""
    from ravencam.config.loader import settings_from_options
    from ravencam.pipeline.metrics import closed_loop_metrics
    from ravencam.pipeline.report import read_run_log, summary_lines

    settings, _ = settings_from_options(config, set_ or ())
    records, bad = read_run_log(log)
    metrics = closed_loop_metrics(records, settings)
    if as_json:
        typer.echo(json.dumps({"metrics": metrics, "unreadable_lines": bad}, indent=2))
        return
    for line in summary_lines(metrics):
        typer.echo(line)
    if bad:
        typer.echo(f"{bad} unreadable line(s) skipped", err=True)
