"""``ravencam drive``: the closed loop on an arm port and a camera source, until the source ends, a step
count is reached or the user presses Ctrl-C (the arm then holds and the port is closed)."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import cv2

from ravencam.config.settings import Settings
from ravencam.errors import SourceError
from ravencam.geometry.detections import StereoDetections
from ravencam.pipeline.annotate import annotate_left
from ravencam.pipeline.loop import Captured, DriveLoop, StepRecord
from ravencam.pipeline.metrics import closed_loop_metrics
from ravencam.pipeline.world import SimWorld, objects_in_view, truth_detections

__all__ = ["DriveResult", "run_drive", "model_detector"]

Detect = Callable[[Captured], StereoDetections]


@dataclass
class DriveResult:
    records: list[dict[str, Any]]
    metrics: dict[str, Any]
    link: dict[str, Any]
    interrupted: bool = False
    files: list[Path] = field(default_factory=list)


def model_detector(weights: str | Path, **kwargs: Any) -> Detect:
    """A ``detect`` function running a trained checkpoint on both eyes in one batch."""
    from ravencam.perception.detector import Detector  # torch only when a model is asked for

    detector = Detector.from_checkpoint(weights, **kwargs)

    def detect(frame: Captured) -> StereoDetections:
        left, right = detector.detect([frame.left, frame.right])
        return StereoDetections(tuple(left), tuple(right))

    return detect


def _truth(frame: Captured) -> StereoDetections:
    return truth_detections(frame.truth)


def run_drive(
    driver: Any,
    camera: str,
    settings: Settings,
    *,
    detect: Detect | None,
    autonomy: str = "on",
    steps: int | None = None,
    record: Path | None = None,
    annotate_every: int = 0,
    scenario: str = "transfer",
    seed: int = 0,
    calibration: Any = None,
    on_step: Callable[[StepRecord, dict], None] | None = None,
) -> DriveResult:
    """Drive the arm behind ``driver`` (open) from camera ``camera`` (``sim`` or an ``open_camera`` spec).

    ``detect`` None means the renderer's ground truth, which only ``camera = "sim"`` has.
    """
    if camera.strip() == "sim":
        world = SimWorld.scenario(scenario, seed=seed, frames=steps or 600, camera=settings.camera)
        source = None
    else:
        if detect is None:
            raise SourceError(f"camera '{camera}' has no ground truth; give --weights W (a trained model)")
        from ravencam.sources.spec import open_camera

        world = None
        source = open_camera(camera, camera=settings.camera, calibration=calibration)
        if source.camera != settings.camera:
            settings = settings.model_copy(update={"camera": source.camera})
    detect = detect or _truth
    loop = DriveLoop(settings, driver, autonomy=autonomy)  # type: ignore[arg-type]
    records: list[dict[str, Any]] = []
    files: list[Path] = []
    log = None
    if record is not None:
        record.mkdir(parents=True, exist_ok=True)
        log = (record / "run.jsonl").open("w", encoding="utf-8")
        files.append(record / "run.jsonl")
    interrupted = False
    try:
        i = 0
        while steps is None or i < steps:
            t0 = time.monotonic()
            if world is not None:
                state = driver.state
                if state is None:
                    state = driver.wait_for_state(timeout_s=settings.arm.stale_after_s * 4)
                render, truth = world.render(i, state.pose)
                frame = Captured(i, t0, render.left.image, render.right.image, time.monotonic() - t0, truth)
            else:
                got = source.read()
                if got is None:
                    break
                w, h = got.size
                if (w, h) != (settings.camera.width, settings.camera.height):
                    raise SourceError(
                        f"camera '{camera}' delivered {w} × {h} px frames, but the camera model is "
                        f"{settings.camera.width} × {settings.camera.height}; set camera.width/height "
                        "or give the calibration of this camera"
                    )
                frame = Captured(i, got.t_s, got.left, got.right, time.monotonic() - t0)
            rec = loop.step(frame, detect)
            line = rec.to_json(in_view=objects_in_view(frame.truth) if frame.truth is not None else None)
            records.append(line)
            if log is not None:
                log.write(json.dumps(line) + "\n")
                log.flush()  # a killed run loses at most the line being written
                if annotate_every and i % annotate_every == 0:
                    img = annotate_left(frame.left, rec.analysis, settings, f"step {i}  sent: {rec.sent or '-'}")
                    path = record / f"step_{i:05d}.jpg"
                    cv2.imwrite(str(path), img)
                    files.append(path)
            if on_step is not None:
                on_step(rec, line)
            i += 1
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if log is not None:
            log.close()
        if source is not None:
            source.close()
    return DriveResult(records, closed_loop_metrics(records, settings), driver.link_counters(), interrupted, files)
