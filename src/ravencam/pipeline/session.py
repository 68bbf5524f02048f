"""What ``ravencam drive`` and ``ravencam demo`` do once their options are parsed: pick the perceiver,
open the arm and the camera source, attach the run log and the live status line, run the one loop.

The CLI only parses and prints; every decision is here, so a script gets the same behaviour.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from ravencam.config.settings import Settings
from ravencam.errors import SourceError
from ravencam.pipeline.drive import DriveResult, LoopObserver, interrupt_on_sigterm, run_drive
from ravencam.pipeline.frame import camera_pose_of
from ravencam.pipeline.loop import Perceive
from ravencam.pipeline.perceive import TRUTH_LABEL, model_perceiver, truth_perceiver

__all__ = ["perceiver", "open_drive_source", "drive", "StatusLine", "SIM_FRAMES"]

SIM_FRAMES = 600  # frames of scripted motion of `drive --camera sim` without --steps (then it holds still)
SILENT_STALE_FACTOR = 4.0  # `drive` fails when the arm is silent this many arm.stale_after_s (2 s by default)


def perceiver(weights: Path | None) -> tuple[Perceive, str]:
    """A model's perceiver for ``weights``, or the renderer's ground truth for None; with its label."""
    if weights is None:
        return truth_perceiver, TRUTH_LABEL
    return model_perceiver(weights), f"model {Path(weights).name}"


def open_drive_source(
    camera: str,
    settings: Settings,
    driver: Any,
    *,
    scenario: str = "transfer",
    seed: int = 0,
    steps: int | None = None,
    calibration: Any = None,
    lockstep: bool = False,
):
    """The camera source of ``drive --camera``: ``sim`` is the simulated world rendered from the arm,
    its script on the clock (latency-faithful), or frame k at step k with ``lockstep``.

    The ``sim`` camera renders from the simulated arm's true joints when the simulator runs in this
    process (an ``ibissim://`` port); a simulator in another process (``ravencam arm sim``) shows its
    joints only through telemetry, so the camera renders from the latest state the driver has.
    """
    from ravencam.sources.spec import open_camera

    if camera.strip() != "sim":
        return open_camera(camera, camera=settings.camera, calibration=calibration)
    from ravencam.scene import PHASES
    from ravencam.sources.world import SimWorld

    world = SimWorld.scenario(
        scenario,
        seed=seed,
        frames=max(steps or SIM_FRAMES, len(PHASES)),  # a scripted transfer has one frame per phase at least
        camera=settings.camera,
        geometry=settings.arm.geometry,
        mount=settings.mount,
    )
    sim = _in_process_simulator(getattr(driver, "port", ""))
    if sim is not None:
        from ravencam.pipeline.demo import sim_pose

        pose = sim_pose(sim, settings)
    else:
        timeout_s = settings.arm.stale_after_s * 4

        def pose():
            state = driver.state or driver.wait_for_state(timeout_s=timeout_s)
            return camera_pose_of(state.pose, settings)

    from ravencam.sources.sim import timed_scenes

    scenes = None if lockstep else timed_scenes(world)
    return open_camera("sim", world=world, pose=pose, scene=scenes, calibration=calibration)


def _in_process_simulator(port: str):
    if not str(port).startswith("ibissim://"):
        return None
    from ravencam.errors import ArmConnectionError
    from ravencam.ibis.sim import lookup_url

    try:
        return lookup_url(port).sim
    except ArmConnectionError:
        return None


class StatusLine:
    """A loop observer printing a live one-line status to a terminal (rate, per-stage latency, proposal,
    what was sent, link health); silent where nobody watches (not a TTY)."""

    def __init__(self, driver: Any = None, stream: Any = None) -> None:
        self.driver = driver
        self.stream = stream or sys.stderr
        self.shown = False

    def on_start(self, info: dict[str, Any]) -> None:
        pass

    def on_step(self, step: Any, frame: Any) -> None:
        if not self.stream.isatty():
            return
        line = step.line
        lat = line.get("latency_ms", {})
        total = sum(lat.values())
        prop = (line.get("proposal") or {}).get("commands", "")
        health = ""
        if self.driver is not None:
            c = self.driver.link_counters()
            health = f"  link {'up' if self.driver.link_up else 'DOWN'} crc {c['crc_errors']} retries {c['retries']}"
        msg = (
            f"\rstep {step.index:5d}  {1000 / total if total else 0:5.1f} Hz  "
            f"capture {lat.get('capture', 0):5.1f} perception {lat.get('perception', 0):5.1f} "
            f"geometry {lat.get('geometry', 0):4.1f} ms  proposal {prop or '-':3s} sent {step.sent or '-':3s}"
            f"{health}{'  ' + step.refused[:50] if step.refused else ''}"
        )
        self.stream.write(msg.ljust(170)[:170])
        self.stream.flush()
        self.shown = True

    def on_end(self, summary: dict[str, Any]) -> None:
        if self.shown:
            self.stream.write("\n")


def drive(
    port: str,
    camera: str,
    settings: Settings,
    *,
    weights: Path | None,
    autonomy: str = "shadow",
    steps: int | None = None,
    record: Path | None = None,
    overwrite: bool = False,
    annotate_every: int = 0,
    scenario: str = "transfer",
    seed: int = 0,
    calibration: Any = None,
    observers: Iterable[LoopObserver] = (),
    controls: Any = None,
    status: bool = True,
    lockstep: bool = False,
) -> tuple[DriveResult, str]:
    """``ravencam drive``: the loop on the arm at ``port`` and the source ``camera``; the result and the
    perception label. SIGTERM ends the run as Ctrl-C does (the arm holds, the summary is made). An arm
    silent for more than :data:`SILENT_STALE_FACTOR` × ``arm.stale_after_s`` marks the result
    ``arm_silent``; a record that cannot be written ends the run with ``failure`` set.
    Without ``lockstep`` a model detects in a process of its own while the loop runs at camera rate
    (:func:`~ravencam.pipeline.perceiver.loop_perceiver`); ``result.timing`` says how it kept up.

    Raises:
        SourceError: ground truth asked for a camera that has none.
        ArmError, OutputError, …: the arm, the source or the record folder cannot be opened.
    """
    from ravencam.ibis.driver import ArmDriver
    from ravencam.pipeline.runlog import AnnotatedFrames, RunLog

    if weights is None and camera.strip() != "sim":
        raise SourceError(f"camera '{camera}' has no ground truth; give --weights W (a trained model)")
    from ravencam.pipeline.perceiver import loop_perceiver, timing_figures
    from ravencam.sources.spec import probe_camera

    # a video of the wrong size is refused in a moment, not after the model has loaded; the camera itself
    # opens after the model, so that a live one has no frames waiting from before the loop starts
    probe_camera(camera, camera=settings.camera, calibration=calibration)
    perceive, label = loop_perceiver(weights, settings, lockstep=lockstep)
    closing = contextlib.closing(perceive) if hasattr(perceive, "close") else contextlib.nullcontext()
    with interrupt_on_sigterm(), closing, ArmDriver(port, settings.arm) as driver:
        with open_drive_source(
            camera,
            settings,
            driver,
            scenario=scenario,
            seed=seed,
            steps=steps,
            calibration=calibration,
            lockstep=lockstep,
        ) as source:
            extra: list[Any] = []
            if record is not None:
                extra += [RunLog(record, overwrite=overwrite)]
                if annotate_every:
                    seen = settings.model_copy(update={"camera": source.camera})
                    extra.append(AnnotatedFrames(record, seen, annotate_every, overwrite=overwrite))
            if status:
                extra.append(StatusLine(driver))
            result = run_drive(
                source,
                driver,
                settings,
                perceive=perceive,
                controls=controls,
                autonomy=autonomy,
                steps=steps,
                observers=[*extra, *observers],
                perception=label,
                silent_limit_s=SILENT_STALE_FACTOR * settings.arm.stale_after_s,
            )
    result.timing = timing_figures(
        result.records,
        perceive,
        "lockstep" if lockstep else "latency-faithful",
        settings.policy.max_command_rate_hz,
    )
    return result, label
