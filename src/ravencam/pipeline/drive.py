"""The closed loop over a whole run: :func:`run_drive`, what ``ravencam drive``, ``ravencam demo`` and
``bench/closed_loop.py`` run, on any camera source (:mod:`ravencam.sources`) and any perceiver.

The loop runs in the calling thread until the source ends, ``steps`` are done, the controls ask it to end,
an observer fails to record, or Ctrl-C / SIGTERM (:func:`interrupt_on_sigterm`) interrupts it. Around it:

- ``observers`` see the run: ``on_start(info)``, ``on_step(step, frame)`` after every step,
  ``on_end(summary)``; called in the loop thread, they must not block it (a live view copies what it
  needs and returns). The run log (:class:`~ravencam.pipeline.runlog.RunLog`) is one of them.
- ``controls`` (:class:`~ravencam.pipeline.controls.LoopControls`): autonomy and STOP from other threads.
- ``perceive(frame) -> StereoDetections``: the perception stage, timed by the loop like every stage on
  the injected ``clock``.
"""

from __future__ import annotations

import contextlib
import signal
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from ravencam.config.settings import Settings
from ravencam.errors import OutputError, SourceError
from ravencam.pipeline.controls import LoopControls
from ravencam.pipeline.loop import DriveLoop, Perceive, StepRecord
from ravencam.pipeline.metrics import closed_loop_metrics

__all__ = ["DriveResult", "LoopObserver", "run_drive", "interrupt_on_sigterm", "SILENT_LIMIT_S"]

SILENT_LIMIT_S = 2.0  # an arm silent longer than this during a run makes it fail (exit status 1)


class LoopObserver(Protocol):
    """What the loop calls; every method runs in the loop thread and must return quickly."""

    def on_start(self, info: dict[str, Any]) -> None: ...

    def on_step(self, step: StepRecord, frame: Any) -> None: ...

    def on_end(self, summary: dict[str, Any]) -> None: ...


@dataclass
class DriveResult:
    """The outcome of :func:`run_drive`.

    ``records``: the run log's lines; ``metrics``: their figures (:func:`closed_loop_metrics`);
    ``link``: the driver's counters; ``health``: the arm link over the run (longest silence, steps
    refused, of them those that wanted a move at a joint limit, whether it stayed silent past the limit); ``interrupted``: Ctrl-C, SIGTERM or the controls
    ended it; ``failure``: the one sentence that stopped it early (recording failed), else None.
    """

    records: list[dict[str, Any]]
    metrics: dict[str, Any]
    link: dict[str, Any]
    interrupted: bool = False
    files: list[Path] = field(default_factory=list)
    health: dict[str, Any] = field(default_factory=dict)
    failure: str | None = None
    timing: dict[str, Any] = field(default_factory=dict)  # how it kept up (pipeline.perceiver.timing_figures)

    @property
    def arm_silent(self) -> bool:
        return bool(self.health.get("silent"))


@contextlib.contextmanager
def interrupt_on_sigterm() -> Iterator[None]:
    """SIGTERM (systemd, ``timeout``) behaves like Ctrl-C while inside: the loop ends, the arm holds."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_term(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


class _Health:
    """How the arm's link fared: the longest time without a state, and the refused steps."""

    def __init__(self, limit_s: float, t0: float) -> None:
        self.limit_s, self.t0 = limit_s, t0
        self.longest_s = 0.0
        self.refused = 0
        self.at_limit = 0

    def see(self, driver: Any, step: StepRecord, now: float) -> None:
        state = driver.state
        age = now - (state.t_s if state is not None else self.t0)
        self.longest_s = max(self.longest_s, age)
        self.refused += step.refused is not None
        # of those, the ones a joint limit stopped (a shadow run refuses nothing, so counts none)
        self.at_limit += (
            step.refused is not None and step.decision is not None and bool(step.decision.at_limit)
        )

    def summary(self, driver: Any) -> dict[str, Any]:
        return {
            "link_up": bool(getattr(driver, "link_up", True)),
            "longest_silence_s": round(self.longest_s, 3),
            "silent_limit_s": self.limit_s,
            "silent": self.longest_s > self.limit_s,
            "refused_steps": self.refused,
            "at_limit_steps": self.at_limit,  # steps that wanted a move the arm's joint limits forbid
        }


def run_drive(
    source: Any,
    driver: Any,
    settings: Settings,
    *,
    perceive: Perceive,
    controls: LoopControls | None = None,
    autonomy: str = "shadow",
    steps: int | None = None,
    observers: Iterable[LoopObserver] = (),
    clock: Callable[[], float] = time.monotonic,
    perception: str = "",
    silent_limit_s: float = SILENT_LIMIT_S,
) -> DriveResult:
    """Drive the arm behind ``driver`` (open) from the camera ``source`` (a ``CameraSource``, open).

    Args:
        source: the frames; the run ends when it does. Its ``camera`` model replaces ``settings.camera``.
        driver: the arm (``ArmDriver``'s ``state``, ``state_at``, ``send``, ``stop``, ``link_counters``).
        settings: the configuration.
        perceive: ``perceive(frame) -> StereoDetections``.
        controls: autonomy and STOP (default: new controls with ``autonomy``).
        steps: stop after this many frames (None: until the source ends or an interrupt).
        observers: see :class:`LoopObserver`.
        clock: the loop's clock, the one of the frames' ``t_s`` and the driver's states.
        perception: what perceives, for ``info`` and the summary ("model tiny.pt").
        silent_limit_s: an arm silent longer than this marks the run ``health["silent"]``.

    Raises:
        SourceError: the source delivered frames of another size than its camera model.
        OutputError: an observer could not start (the run log exists, is a link, …); nothing ran.
    """
    controls = controls if controls is not None else LoopControls(autonomy)  # type: ignore[arg-type]
    camera = getattr(source, "camera", None)
    if camera is not None and camera != settings.camera:
        settings = settings.model_copy(update={"camera": camera})
    loop = DriveLoop(settings, driver, controls=controls, clock=clock)
    observers = list(observers)
    controls.attach_stop(getattr(driver, "stop", None))
    info = {
        "source": getattr(source, "spec", str(source)),
        "camera": settings.camera,
        "settings": settings,
        "perception": perception,
        "controls": controls,
        "driver": driver,
        "clock": clock,
    }
    started: list[LoopObserver] = []
    try:
        for obs in observers:
            obs.on_start(info)
            started.append(obs)
    except BaseException:
        for obs in started:
            obs.on_end({"aborted": True})
        raise
    records: list[dict[str, Any]] = []
    health = _Health(silent_limit_s, clock())
    interrupted, failure = False, None
    from ravencam.sources.world import objects_in_view

    try:
        i = 0
        while steps is None or i < steps:
            if controls.end_requested:
                interrupted = True
                break
            t0 = clock()
            frame = source.read()
            if frame is None:
                break
            capture_s = clock() - t0
            w, h = frame.size
            if (w, h) != (settings.camera.width, settings.camera.height):
                raise SourceError(
                    f"camera '{info['source']}' delivered {w} × {h} px frames, but the camera model is "
                    f"{settings.camera.width} × {settings.camera.height}; set camera.width/height "
                    "or give the calibration of this camera"
                )
            step = loop.step(frame, perceive, capture_s=capture_s)
            if frame.truth is not None:
                step.in_view = objects_in_view(frame.truth)
            records.append(step.line)
            health.see(driver, step, clock())
            try:
                for obs in observers:
                    obs.on_step(step, frame)
            except OutputError as err:  # recording failed: say so, stop recording, hold the arm
                failure = f"{err}; recording stopped and the arm holds"
                controls.request_stop("recording failed")
                break
            i += 1
    except KeyboardInterrupt:
        interrupted = True
    metrics = closed_loop_metrics(records, settings)
    files: list[Path] = []
    summary = {
        "metrics": metrics,
        "interrupted": interrupted,
        "failure": failure,
        "health": health.summary(driver),
        "perception": perception,
    }
    for obs in observers:
        try:
            obs.on_end(summary)
        except OutputError as err:
            failure = failure or str(err)
        files += getattr(obs, "files", [])
    return DriveResult(
        records, metrics, driver.link_counters(), interrupted, files, summary["health"], failure
    )
