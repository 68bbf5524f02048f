"""The hub between the loop and the viewers: the loop hands it each step, viewers take the newest.

:class:`ViewHub` is a loop observer (``on_start(info)``, ``on_step(step, frame)``, ``on_end(summary)``,
called in the loop thread). ``on_step`` only swaps one reference and appends the step to a queue: no
lock, no copy, no encoding, no I/O, so the loop never waits for a viewer. Everything costly (the step's
JSON, the annotated JPEG, the run's figures) is done later by the server's threads, once per step that
some viewer actually gets; a slow viewer misses steps, the loop does not slow down.

The frame's images are kept by reference, so a source must not write into a frame it has handed on
(the renderer and the camera sources allocate a new image per frame).
"""

from __future__ import annotations

import bisect
import collections
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["RunFigures", "Snapshot", "ViewHub"]

Draw = Callable[[str], "np.ndarray | None"]  # eye ("left" | "right") -> (H, W, 3) BGR, or None


@dataclass(frozen=True)
class Snapshot:
    """One step as a viewer sees it: ``state()`` its JSON, ``draw(eye)`` its annotated image.

    ``version`` grows by one per step the hub received (a viewer that sees a jump missed steps).
    """

    version: int
    state: Callable[[], dict[str, Any]]
    draw: Draw


class RunFigures:
    """The run's in-view share and centring error, updated one step line at a time.

    The per-step values come from :func:`ravencam.pipeline.metrics.step_figures`, of which
    ``closed_loop_metrics`` is made, so the page shows the figures ``replay`` prints, computed the same way.
    """

    def __init__(self, settings: Any) -> None:
        self.settings = settings
        self.steps = 0
        self.in_view = 0
        self.commands = 0
        self._errors: list[float] = []  # sorted

    def add(self, line: dict[str, Any]) -> None:
        from ravencam.pipeline.metrics import step_figures

        in_view, error, _ = step_figures(line, self.settings)
        self.steps += 1
        self.in_view += in_view
        self.commands += len(line.get("sent") or "")
        if error is not None:
            bisect.insort(self._errors, error)

    def _quantile(self, q: float) -> float | None:
        if not self._errors:
            return None
        return float(np.percentile(self._errors, q))

    def to_json(self) -> dict[str, Any]:
        return {
            "steps": self.steps,
            "in_view_share": self.in_view / self.steps if self.steps else None,
            "centring_error_median": self._quantile(50),
            "centring_error_p90": self._quantile(90),
            "commands": self.commands,
        }


def _line_of(step: Any) -> dict[str, Any]:
    """The run-log line of a step: the loop's own (``StepRecord.line``, made once and shared with the run
    log), or ``to_json()`` of a step that has none."""
    line = getattr(step, "line", None)
    return line if line is not None else step.to_json()


def _jsonable(info: Any) -> dict[str, Any]:
    """The parts of a loop's start info a page can show (strings, numbers, flags)."""
    if info is None:
        return {}
    items = info.items() if isinstance(info, dict) else vars(info).items()
    return {str(k): v for k, v in items if isinstance(v, (str, int, float, bool)) or v is None}


class ViewHub:
    """The loop-side end of the view (see the module doc).

    The loop's start info may bring what the view needs: ``settings`` (the camera model and rules, for
    the annotation and the figures), ``controls`` (autonomy and STOP, for the page's controls) and
    ``driver`` (whose ``link_counters`` the server reads at its own pace, never the loop).

    Args:
        settings: the configuration, until the start info brings the run's own.
        link_counters: ``() -> dict`` of the arm link's health, if the start info has no driver.
    """

    def __init__(
        self, settings: Any = None, *, link_counters: Callable[[], dict[str, Any]] | None = None
    ) -> None:
        if settings is None:
            from ravencam.config.settings import Settings

            settings = Settings()
        self.settings = settings
        self.link_counters = link_counters
        self.controls: Any = None
        self.info: dict[str, Any] = {}
        self.summary: dict[str, Any] | None = None
        self.running = False
        self._latest: Snapshot | None = None
        self._version = 0
        self._pending: collections.deque = collections.deque()  # step lines not yet in the figures
        self._figures = RunFigures(settings)
        self._figures_lock = threading.Lock()
        self._wake: list[Callable[[], None]] = []

    # -- the loop's side (loop thread; must not block) -------------------------------------------------
    def on_start(self, info: Any = None) -> None:
        if isinstance(info, dict):
            self.settings = info.get("settings") or self.settings
            self.controls = info.get("controls", self.controls)
            driver = info.get("driver")
            if getattr(driver, "link_counters", None) is not None:
                self.link_counters = driver.link_counters
        self._figures = RunFigures(self.settings)
        self.info = _jsonable(info)
        self.running = True
        self._notify()

    def on_step(self, step: Any, frame: Any = None) -> None:
        self._version += 1
        memo: dict[str, Any] = {}

        def state() -> dict[str, Any]:
            if "line" not in memo:  # at most once per step, in whichever thread asks first
                memo["line"] = _line_of(step)
            return memo["line"]

        left = getattr(frame, "left", None)
        right = getattr(frame, "right", None)
        analysis = getattr(step, "analysis", None)
        settings = self.settings

        def draw(eye: str) -> np.ndarray | None:
            from ravencam.view.frames import annotate_eye

            image = left if eye == "left" else right
            if image is None:
                return None
            return annotate_eye(image, eye, analysis, getattr(step, "detections", None), settings)

        self._pending.append(state)
        self._latest = Snapshot(self._version, state, draw)
        self._notify()

    def on_end(self, summary: Any = None) -> None:
        self.summary = summary if isinstance(summary, dict) else _jsonable(summary)
        self.running = False
        self._notify()

    # -- the server's side ------------------------------------------------------------------------------
    def latest(self) -> Snapshot | None:
        return self._latest

    def add_listener(self, wake: Callable[[], None]) -> None:
        """``wake()`` is called (in the loop thread, so it must only schedule) after every change."""
        self._wake.append(wake)

    def figures(self) -> dict[str, Any]:
        """The run's figures so far; folds in the steps since the last call (in the caller's thread)."""
        with self._figures_lock:
            while self._pending:
                self._figures.add(self._pending.popleft()())
            return self._figures.to_json()

    def _notify(self) -> None:
        for wake in self._wake:
            wake()
