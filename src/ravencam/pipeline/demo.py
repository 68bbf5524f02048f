"""A whole closed-loop run with no hardware: the simulated arm on a pty, the ``sim`` camera, a perceiver.

This is what ``ravencam demo`` and ``bench/closed_loop.py`` run: :func:`run_drive` on the simulated
source, in one of two modes (docs/closed-loop.md, Modes): ``lockstep`` (the scene shows script frame k at
loop step k, waiting for perception: reproducible figures) or latency-faithful (``lockstep=False``: the
script runs on the clock, so the grasper moves on while a slow detector works, as with a real camera). The arm simulator (our firmware's personality) serves a pseudo-terminal; the real
:class:`~ravencam.ibis.driver.ArmDriver` opens it as a serial port; each frame is rendered from the
simulated arm's *true* joints (with the configured camera mount) while the loop triangulates with the
pose the driver reported for the frame's time, as on the real system.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ravencam.config.settings import Settings
from ravencam.pipeline.controls import LoopControls
from ravencam.pipeline.drive import LoopObserver, run_drive
from ravencam.pipeline.frame import camera_pose_of
from ravencam.pipeline.loop import Perceive, StepRecord
from ravencam.pipeline.perceive import TRUTH_LABEL, truth_perceiver

__all__ = [
    "SimRun",
    "run_simulated",
    "scenario_world",
    "PerceptionScore",
    "sim_pose",
    "demo_settings",
    "DEMO_MODEL_STALE_S",
]

DEMO_MODEL_STALE_S = 3.0  # the demo's hold-on-stale limit with a model (the default is 0.5 s)


def demo_settings(settings: Settings, sources: dict[str, str], model: bool) -> tuple[Settings, str | None]:
    """The demo's settings: with a model and ``policy.stale_after_s`` at its default, the limit is
    :data:`DEMO_MODEL_STALE_S` (the simulated scene waits for the model, so no frame is truly stale).
    Returns the settings and the note to show, or None."""
    if not model or sources.get("policy.stale_after_s") != "default":
        return settings, None
    settings = settings.model_copy(
        update={"policy": settings.policy.model_copy(update={"stale_after_s": DEMO_MODEL_STALE_S})}
    )
    return settings, (
        f"demo: the simulated scene waits for the model, so policy.stale_after_s is {DEMO_MODEL_STALE_S} s "
        "instead of 0.5 s (a CPU model takes longer than that per pair; --set policy.stale_after_s=S)"
    )


def sim_pose(sim: Any, settings: Settings) -> Callable[[], Any]:
    """The pose provider of the ``sim`` camera: the simulated arm's true joints, with the camera mount."""
    from ravencam.ibis import kinematics as kin

    geometry = settings.arm.geometry
    return lambda: camera_pose_of(kin.pose_of_joints(sim.joints, geometry), settings)


@dataclass
class SimRun:
    """The outcome of :func:`run_simulated`."""

    scenario: str
    perception: str
    records: list[dict[str, Any]]
    metrics: dict[str, Any]
    link: dict[str, Any]
    files: list[Path] = field(default_factory=list)
    perception_metrics: dict[str, Any] | None = None  # a model's accuracy on the run's frames
    interrupted: bool = False
    failure: str | None = None
    mode: str = "lockstep"
    timing: dict[str, Any] = field(default_factory=dict)  # rates and ages (pipeline.perceiver.timing_figures)


class PerceptionScore:
    """A loop observer measuring perception against the frames' truth (both eyes, every frame)."""

    def __init__(self, settings: Settings) -> None:
        from ravencam.perception.metrics import PerceptionReport

        self.report = PerceptionReport(settings.classes)

    def on_start(self, info: dict[str, Any]) -> None:
        pass

    def on_step(self, step: StepRecord, frame: Any) -> None:
        from ravencam.scene.truth import truth_detections

        if frame.truth is None:
            return
        true = truth_detections(frame.truth)
        self.report.add_detections(true.left, step.detections.left)
        self.report.add_detections(true.right, step.detections.right)

    def on_end(self, summary: dict[str, Any]) -> None:
        pass

    def summary(self) -> dict[str, Any]:
        full = self.report.summary()
        return {
            k: full[k]
            for k in (
                "images",
                "accuracy",
                "per_group",
                "rms_centre_error_px",
                "tip_error_px",
                "group_confusion",
            )
        }


def scenario_world(
    scenario: str,
    *,
    steps: int,
    seed: int,
    settings: Settings,
    start: str | None = None,
    offset: str | None = None,
) -> Any:
    """The :class:`~ravencam.sources.world.SimWorld` that :func:`run_simulated` runs ``scenario`` in
    (``steps`` frames of the scene of ``seed``, seen by ``settings``' camera on its mount and arm), to
    render its views again from recorded poses."""
    from ravencam.sources.world import DEFAULT_START, SimWorld

    return SimWorld.scenario(
        scenario,
        seed=seed,
        frames=steps,
        camera=settings.camera,
        start=DEFAULT_START if start is None else start,
        offset=offset,
        geometry=settings.arm.geometry,
        mount=settings.mount,
    )


def run_simulated(
    scenario: str = "transfer",
    *,
    steps: int = 240,
    seed: int = 0,
    settings: Settings | None = None,
    perceive: Perceive | None = None,
    perception: str = TRUTH_LABEL,
    autonomy: str = "on",
    controls: LoopControls | None = None,
    out_dir: Path | None = None,
    annotate_every: int = 20,
    start: str | None = None,
    offset: str | None = None,
    observers: Iterable[LoopObserver] = (),
    clock: Callable[[], float] = time.monotonic,
    lockstep: bool = True,
    fps: float | None = None,
) -> SimRun:
    """Run ``steps`` frames of ``scenario`` (see :meth:`~ravencam.sources.world.SimWorld.scenario`) in
    closed loop.

    ``perceive`` turns a frame into detections (default: the renderer's ground truth, labelled so); a
    model's accuracy on the run's frames is measured too. With ``out_dir``: ``run.jsonl`` (the run log),
    annotated PNGs every ``annotate_every`` steps, and ``run.avi`` (and ``run.gif`` where Pillow is
    installed) of the annotated left eye; the demo's own files there are replaced.

    ``lockstep=False``: the scenario's ``steps`` script frames play at ``fps`` (default
    :data:`~ravencam.sources.sim.SIM_FPS`) on ``clock`` and the run lasts as long, however many loop steps
    that makes; give an :class:`~ravencam.pipeline.perceiver.AsyncPerceiver` to detect without waiting.
    """
    from ravencam.ibis.driver import ArmDriver
    from ravencam.ibis.sim import ArmSimulator, PtyServer
    from ravencam.pipeline.perceiver import timing_figures
    from ravencam.pipeline.runlog import AnnotatedFrames, RunLog
    from ravencam.sources.sim import SIM_FPS, timed_scenes
    from ravencam.sources.spec import open_camera

    settings = settings or Settings()
    score = PerceptionScore(settings) if perceive is not None else None
    world = scenario_world(scenario, steps=steps, seed=seed, settings=settings, start=start, offset=offset)
    observers = list(observers)
    if score is not None:
        observers.append(score)
    if out_dir is not None:

        def caption(step: StepRecord) -> str:
            prop = step.analysis.proposal if step.analysis else None
            rules = (
                f"rules: zoom {prop.zoom}, tilt {prop.tilt}, pan {prop.pan} ({prop.n_objects} objects)"
                if prop
                else step.refused or ""
            )
            return (
                f"{world.name} step {step.index}  perception: {perception.split(' (')[0]}\n{rules}\n"
                f"sent: {step.sent or '-'}"
            )

        observers += [
            RunLog(out_dir, overwrite=True),
            AnnotatedFrames(
                out_dir,
                settings,
                annotate_every,
                name="step_{:04d}.png",
                scale=0.5,
                video=True,
                last=steps - 1 if lockstep else None,
                caption=caption,
                overwrite=True,
            ),
        ]
    scenes = None if lockstep else timed_scenes(world, clock, fps or SIM_FPS)
    with tempfile.TemporaryDirectory(prefix="ravencam-sim-") as tmp:
        sim = ArmSimulator("framed", geometry=settings.arm.geometry, reboot_delay_s=0.05)
        for letter in world.start:  # where the camera was left before autonomy starts
            sim.move(letter)
        with (
            PtyServer(sim, Path(tmp) / "ibis") as server,
            ArmDriver(server.path, settings.arm) as driver,
            open_camera(
                "sim", world=world, pose=sim_pose(sim, settings), scene=scenes, clock=clock
            ) as source,
        ):
            driver.wait_for_state(timeout_s=settings.arm.open_timeout_s)  # the first frame has the arm's pose
            perceive = perceive or truth_perceiver
            result = run_drive(
                source,
                driver,
                settings,
                perceive=perceive,
                controls=controls,
                autonomy=autonomy,
                steps=steps if lockstep else None,
                observers=observers,
                clock=clock,
                perception=perception,
            )
    mode = "lockstep" if lockstep else "latency-faithful"
    return SimRun(
        world.name,
        perception,
        result.records,
        result.metrics,
        result.link,
        result.files,
        score.summary() if score is not None else None,
        result.interrupted,
        result.failure,
        mode,
        timing_figures(result.records, perceive, mode, settings.policy.max_command_rate_hz),
    )
