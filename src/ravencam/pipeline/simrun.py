"""A whole closed-loop run with no hardware: the simulated arm on a pty, the rendered scene, a perceiver.

This is what ``ravencam demo`` and ``bench/closed_loop.py`` run. The arm simulator (our firmware's
personality) serves a pseudo-terminal; the real :class:`~ravencam.ibis.driver.ArmDriver` opens it as a
serial port; each step renders the scene from the arm's *actual* pose while the loop triangulates with
the pose the driver reported for the frame's time, as on the real system.
"""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np

from ravencam.config.settings import Settings
from ravencam.geometry.detections import StereoDetections
from ravencam.ibis import kinematics as kin
from ravencam.ibis.driver import ArmDriver
from ravencam.ibis.sim import ArmSimulator, PtyServer
from ravencam.pipeline.annotate import annotate_left
from ravencam.pipeline.loop import Captured, DriveLoop, StepRecord
from ravencam.pipeline.metrics import closed_loop_metrics
from ravencam.pipeline.world import DEFAULT_START, SimWorld, objects_in_view, truth_detections

__all__ = ["SimRun", "run_simulated"]

Detect = Callable[[Captured], StereoDetections]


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


def _truth(frame: Captured) -> StereoDetections:
    return truth_detections(frame.truth)


def run_simulated(
    scenario: str = "transfer",
    *,
    steps: int = 240,
    seed: int = 0,
    settings: Settings | None = None,
    detect: Detect | None = None,
    perception: str = "renderer ground truth",
    autonomy: str = "on",
    out_dir: Path | None = None,
    annotate_every: int = 20,
    start: str = DEFAULT_START,
    offset: str | None = None,
    on_step: Callable[[StepRecord, dict], None] | None = None,
) -> SimRun:
    """Run ``steps`` frames of ``scenario`` (see :meth:`SimWorld.scenario`) in closed loop.

    ``detect`` turns a frame into detections (default: the renderer's ground truth, labelled so).
    With ``out_dir``: ``run.jsonl`` (the run log), annotated PNGs every ``annotate_every`` steps, and
    ``run.avi`` (and ``run.gif`` where Pillow is installed) of the annotated left eye.
    """
    settings = settings or Settings()
    report = None
    if detect is not None:  # a model: measure it against the renderer's truth on every frame
        from ravencam.perception.metrics import PerceptionReport

        report = PerceptionReport(settings.classes)
    detect = detect or _truth
    world = SimWorld.scenario(scenario, seed=seed, frames=steps, camera=settings.camera, start=start, offset=offset,
                              geometry=settings.arm.geometry)
    files: list[Path] = []
    log = video = None
    gif_frames: list[np.ndarray] = []
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        log = (out_dir / "run.jsonl").open("w", encoding="utf-8")
        files.append(out_dir / "run.jsonl")
    records: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="ravencam-sim-") as tmp:
        sim = ArmSimulator("framed", geometry=settings.arm.geometry, reboot_delay_s=0.05)
        for letter in world.start:  # where the camera was left before autonomy starts
            sim.move(letter)
        with PtyServer(sim, Path(tmp) / "ibis") as server, ArmDriver(server.path, settings.arm) as driver:
            loop = DriveLoop(settings, driver, autonomy=autonomy)  # type: ignore[arg-type]
            for i in range(steps):
                t_capture = time.monotonic()
                true_pose = kin.pose_of_joints(sim.joints, settings.arm.geometry)
                render, truth = world.render(i, true_pose)
                frame = Captured(i, t_capture, render.left.image, render.right.image,
                                 time.monotonic() - t_capture, truth)
                record = loop.step(frame, detect)
                if report is not None:
                    true = truth_detections(truth)
                    report.add_detections(true.left, record.detections.left)
                    report.add_detections(true.right, record.detections.right)
                line = record.to_json(in_view=objects_in_view(truth))
                records.append(line)
                if log is not None:
                    log.write(json.dumps(line) + "\n")
                    log.flush()
                if on_step is not None:
                    on_step(record, line)
                if out_dir is not None:
                    prop = record.analysis.proposal if record.analysis else None
                    rules_line = (f"rules: zoom {prop.zoom}, tilt {prop.tilt}, pan {prop.pan} ({prop.n_objects} objects)"
                                  if prop else record.refused or "")
                    caption = (f"{world.name} step {i}  perception: {perception.split(' (')[0]}\n{rules_line}\n"
                               f"sent: {record.sent or '-'}")
                    img = annotate_left(render.left.image, record.analysis, settings, caption)
                    small = cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA)
                    if video is None:
                        video = cv2.VideoWriter(str(out_dir / "run.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10,
                                                (small.shape[1], small.shape[0]))
                        files.append(out_dir / "run.avi")
                    video.write(small)
                    if i % annotate_every == 0 or i == steps - 1:
                        path = out_dir / f"step_{i:04d}.png"
                        cv2.imwrite(str(path), small)
                        files.append(path)
                    if i % 3 == 0:
                        gif_frames.append(cv2.resize(small, (small.shape[1] // 2, small.shape[0] // 2))[:, :, ::-1])
            link = driver.link_counters()
    if log is not None:
        log.close()
    if video is not None:
        video.release()
    if out_dir is not None and gif_frames:
        gif = _write_gif(out_dir / "run.gif", gif_frames)
        if gif is not None:
            files.append(gif)
    perception_metrics = None
    if report is not None:
        full = report.summary()
        perception_metrics = {k: full[k] for k in ("images", "accuracy", "per_group", "rms_centre_error_px",
                                                   "tip_error_px", "group_confusion")}
    return SimRun(world.name, perception, records, closed_loop_metrics(records, settings), link, files,
                  perception_metrics)


def _write_gif(path: Path, frames_rgb: list[np.ndarray]) -> Path | None:
    try:
        from PIL import Image
    except ImportError:  # Pillow is optional; the AVI is always written
        return None
    images = [Image.fromarray(f) for f in frames_rgb]
    images[0].save(path, save_all=True, append_images=images[1:], duration=200, loop=0)
    return path
