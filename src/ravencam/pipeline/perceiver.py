"""Perception that keeps up with the camera: the detector in its own thread (by default driving a
process of its own) on the newest frame, the tracker filling in every frame (docs/closed-loop.md,
Asynchronous perception).

:class:`DetectionWorker` runs ``detect(frame)`` in a thread on one frame at a time. It holds one slot:
a frame submitted while it works replaces the one waiting (which is counted as dropped), so the next
detection always takes the newest frame and nothing queues behind a slow detector.

:class:`AsyncPerceiver` is a ``perceive(frame) -> StereoDetections`` for :func:`~ravencam.pipeline.drive.run_drive`:
each call hands the frame to the worker with where the tracks were a frame ago
(:func:`disparity_hints`), takes in the worker's latest result if there is one, carries the tracks into
the frame (:class:`~ravencam.perception.tracking.Tracker`) and returns the tracked objects, each with
the age of the detection behind it and its quality. It never waits for the detector.

:func:`stereo_detect` wraps a :class:`~ravencam.perception.detector.Detector` for the ``perception.stereo``
modes (both eyes and recovery of one-eye objects, or the left eye and the matcher); :func:`loop_detect`
runs it where ``perception.worker`` says (:class:`~ravencam.pipeline.detect_process.DetectProcess`, or
this process).
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from ravencam.config.settings import Settings
from ravencam.errors import ConfigError
from ravencam.geometry.detections import StereoDetections

if TYPE_CHECKING:
    from ravencam.sources.frames import StereoFrame

__all__ = [
    "DETECT_THREADS",
    "AsyncPerceiver",
    "DetectionWorker",
    "WorkerStats",
    "detector_for_loop",
    "detector_precision",
    "disparity_hints",
    "loop_detect",
    "loop_perceiver",
    "set_threads",
    "stereo_detect",
    "stereo_mode",
    "timing_figures",
    "warm_up",
]

Detect = Callable[["StereoFrame"], StereoDetections]

# Threads on a 2-core machine where rendering or capture, detection and tracking share the cores
# (bench/tracking.py measures them): the detector's one intra-op thread on one core, the loop
# (rendering, tracking, geometry) on the other.
DETECT_THREADS = 1
LOOP_CV_THREADS = 1


def set_threads(torch_threads: int | None = DETECT_THREADS, cv_threads: int | None = LOOP_CV_THREADS) -> None:
    """Thread pools of torch's intra-op work and of OpenCV (both are process-wide)."""
    if cv_threads is not None:
        import cv2

        cv2.setNumThreads(cv_threads)
    if torch_threads is not None:
        import torch

        torch.set_num_threads(torch_threads)


@dataclass
class WorkerStats:
    """What the worker did: frames ``submitted``, ``dropped`` (replaced while waiting) and ``detected``;
    per detection its ``latency_s`` (submit → result, on the injected clock)."""

    submitted: int = 0
    dropped: int = 0
    detected: int = 0
    latency_s: list[float] = field(default_factory=list)


@dataclass(frozen=True)
class _Result:
    frame: Any
    detections: StereoDetections | None
    error: BaseException | None
    submitted_s: float
    done_s: float


class DetectionWorker:
    """``detect(frame)`` in a thread, always on the newest frame submitted (see the module doc).

    Args:
        detect: frame → detections; runs in the worker thread.
        clock: the loop's clock (latencies are measured on it).
        threads: torch intra-op threads set in the worker (None: leave as they are).

    Use as a context manager or call :meth:`close`. An exception raised by ``detect`` is raised again
    by the next :meth:`poll`.
    """

    def __init__(
        self, detect: Detect, *, clock: Callable[[], float] = time.monotonic, threads: int | None = None
    ):
        self.detect, self.clock, self.threads = detect, clock, threads
        self.stats = WorkerStats()
        self._cv = threading.Condition()
        self._waiting: tuple[Any, float] | None = None
        self._result: _Result | None = None
        self._busy = False
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="ravencam-detect", daemon=True)
        self._thread.start()

    def __enter__(self) -> DetectionWorker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def busy(self) -> bool:
        """A detection is running."""
        with self._cv:
            return self._busy

    def submit(self, frame: Any, hints: Any = None) -> None:
        """Offer ``frame``: it replaces a frame still waiting (that one is dropped, never detected).
        ``hints`` (if not None) go with it: ``detect(frame, hints)``."""
        with self._cv:
            if self._closed:
                return
            if self._waiting is not None:
                self.stats.dropped += 1
            self._waiting = (frame, hints, self.clock())
            self.stats.submitted += 1
            self._cv.notify()

    def poll(self) -> _Result | None:
        """The newest finished detection not taken yet, or None."""
        with self._cv:
            result, self._result = self._result, None
        if result is not None and result.error is not None:
            raise result.error
        return result

    def wait_idle(self, timeout_s: float = 10.0) -> bool:
        """Block until nothing runs or waits (tests and the end of a run); True when idle."""
        with self._cv:
            return self._cv.wait_for(lambda: not self._busy and self._waiting is None, timeout=timeout_s)

    def wait_result(self, timeout_s: float = 10.0) -> bool:
        """Block until a finished detection waits to be polled (tests); True when one does."""
        with self._cv:
            return self._cv.wait_for(lambda: self._result is not None, timeout=timeout_s)

    def close(self) -> None:
        """Stop the thread after the detection that runs (a frame still waiting is never detected)."""
        with self._cv:
            self._closed = True
            self._waiting = None
            self._cv.notify_all()
        self._thread.join(timeout=30.0)

    def _run(self) -> None:
        if self.threads is not None:
            set_threads(self.threads, None)
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._closed or self._waiting is not None)
                if self._closed:
                    return
                (frame, hints, submitted_s), self._waiting = self._waiting, None
                self._busy = True
            detections, error = None, None
            try:
                detections = self.detect(frame) if hints is None else self.detect(frame, hints)
            except Exception as err:  # noqa: BLE001 - any failure is handed to the loop thread by poll()
                error = err
            done = self.clock()
            with self._cv:
                self._result = _Result(frame, detections, error, submitted_s, done)
                self._busy = False
                if error is None:
                    self.stats.detected += 1
                    self.stats.latency_s.append(done - submitted_s)
                self._cv.notify_all()


class AsyncPerceiver:
    """``perceive(frame)`` that never waits for the detector (see the module doc).

    Args:
        detect: frame → detections (a model: :func:`stereo_detect`); runs in the worker's thread.
        settings: camera, classes, pairing and ``perception`` (the tracker's settings).
        clock: the loop's clock.
        threads: torch threads of the worker.
        track: carry objects between detections; False: the latest detection as it is (aged).

    A ``detect`` that takes two arguments (:func:`stereo_detect`'s) is called as ``detect(frame,
    hints)`` with the :func:`disparity_hints` of the tracks as the previous call returned them (a frame
    ago: the frame is handed over before a new result is carried into it), unless
    ``perception.match_from_tracks`` is off.
    """

    def __init__(
        self,
        detect: Detect,
        settings: Settings,
        *,
        clock: Callable[[], float] = time.monotonic,
        threads: int | None = None,
        track: bool | None = None,
    ) -> None:
        from ravencam.perception.tracking import Tracker

        self.settings = settings
        self.worker = DetectionWorker(detect, clock=clock, threads=threads)
        self.track = settings.perception.track if track is None else track
        # a detect(frame, hints) (stereo_detect's, DetectProcess) gets where the tracks are
        self.hints = self.track and settings.perception.match_from_tracks and _takes_hints(detect)
        self.tracker = Tracker(settings)
        self.detection_ages_s: list[float] = []  # per object and frame: the age of the detection behind it
        # the detector's answers as they came, per eye (left+match: the right eye's are the matcher's)
        self.detected_per_eye = {"left": 0, "right": 0}
        self._latest: tuple[StereoDetections, float] | None = None
        self._tracked = StereoDetections((), ())  # what the last call returned

    def __enter__(self) -> AsyncPerceiver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop the worker, then the detector's process if it runs in one."""
        self.worker.close()
        getattr(self.worker.detect, "close", lambda: None)()

    # as a loop observer (run_drive's observers): the run's end stops the worker
    def on_start(self, info: dict[str, Any]) -> None:
        pass

    def on_step(self, step: Any, frame: Any) -> None:
        pass

    def on_end(self, summary: dict[str, Any]) -> None:
        self.close()

    @property
    def stats(self) -> WorkerStats:
        return self.worker.stats

    def __call__(self, frame: StereoFrame) -> StereoDetections:
        result = self.worker.poll()
        # the frame goes to the detector at once (carrying a new result into it can take a while), with
        # where its objects were a frame ago
        self.worker.submit(frame, disparity_hints(self._tracked) if self.hints else None)
        new = result.detections if result is not None else None
        detected_s = result.frame.t_s if result is not None else None
        if new is not None:
            self.detected_per_eye["left"] += len(new.left)
            self.detected_per_eye["right"] += len(new.right)
        if self.track:
            out = self.tracker.update(frame.left, frame.right, frame.t_s, new, detected_s=detected_s)
        else:
            if new is not None:
                self._latest = (new, detected_s)
            out = _aged(*self._latest, frame.t_s) if self._latest is not None else StereoDetections((), ())
        self._tracked = out
        self.detection_ages_s += [d.age_s for d in out.left if d.age_s is not None]
        return out


def _takes_hints(detect: Any) -> bool:
    import inspect

    try:
        params = inspect.signature(detect).parameters.values()
    except (TypeError, ValueError):
        return False
    positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    return len(positional) >= 2 or any(p.kind is p.VAR_POSITIONAL for p in params)


def disparity_hints(tracked: StereoDetections) -> list[Any]:
    """:class:`~ravencam.perception.stereo_match.DisparityHint` of each tracked object (``left[i]`` and
    ``right[i]`` one object): its left box and the disparity of its reference point (a grasper's jaw tip,
    else the box centre)."""
    from ravencam.perception.stereo_match import DisparityHint

    hints = []
    for lt, rt in zip(tracked.left, tracked.right):
        pl = lt.point if lt.point is not None else lt.box_centre
        pr = rt.point if rt.point is not None else rt.box_centre
        hints.append(DisparityHint(lt.label, tuple(lt.box), float(pl[0] - pr[0])))
    return hints


def _aged(detections: StereoDetections, detected_s: float, t_s: float) -> StereoDetections:
    from dataclasses import replace

    age = t_s - detected_s
    return StereoDetections(
        tuple(replace(d, age_s=age, quality=0.0) for d in detections.left),
        tuple(replace(d, age_s=age, quality=0.0) for d in detections.right),
    )


def stereo_mode(settings: Settings, device: str, *, lockstep: bool) -> str:
    """The ``perception.stereo`` mode a loop runs: ``auto`` is ``both`` where the detector's time does not
    age the objects (lockstep) or is short (a CUDA device), and ``left+match`` on a CPU in real time,
    where one eye instead of two halves the detection time and with it the age of what the loop acts on
    (docs/closed-loop.md)."""
    mode = settings.perception.stereo
    if mode != "auto":
        return mode
    return "both" if lockstep or device.startswith("cuda") else "left+match"


def class_min_scores(settings: Settings, mode: str) -> dict[str, float]:
    """Per class id, the detector's score threshold where it is not ``perception.min_score``: in
    ``left+match`` the ``perception.one_look_min_score_grasper`` / ``_block`` of each class's group, where
    set. Where both eyes are detected an object need only score ``min_score`` in one of them; one look
    finds as much at a lower threshold (docs/closed-loop.md, Stereo matching, "One look's threshold")."""
    if mode != "left+match":
        return {}
    p = settings.perception
    thresholds = {"grasper": p.one_look_min_score_grasper, "block": p.one_look_min_score_block}
    return {
        label: bar
        for label in settings.classes.ids
        if (bar := thresholds.get(settings.classes.group_of(label))) is not None
    }


def detector_precision(
    settings: Settings, device: str, *, lockstep: bool, cpu_bf16: bool | None = None, int8: bool | None = None
) -> str:
    """The number format, ``"float32"``, ``"bfloat16"`` or ``"int8"``, the loop's detector computes in
    (``perception.precision``): ``auto`` in real time is bfloat16 autocast on a CPU with bfloat16
    instructions (``cpu_bf16``; None: :func:`~ravencam.perception.detector.cpu_has_bf16` asks this one),
    1.6× faster, and int8 on other CPUs where torch quantizes (``int8``; None:
    :func:`~ravencam.perception.int8.int8_available`: the RoI heads in int8), 1.2× faster a pair, both
    at the same accuracy on the test scenes (docs/closed-loop.md, The detector's speed); float32 in
    lockstep (the same figures on every machine) and on CUDA.

    Raises:
        ConfigError: int8 asked for on CUDA or where torch cannot quantize.
    """
    precision = settings.perception.precision
    if precision == "int8":
        from ravencam.perception.int8 import int8_available

        if not device.startswith("cpu"):
            raise ConfigError(f"perception.precision = int8 runs on the CPU; the detector is on {device}")
        if not (int8_available() if int8 is None else int8):
            raise ConfigError(
                "perception.precision = int8 needs torch's FX quantization and its x86 engine, which this "
                "torch lacks; use float32 or auto"
            )
    if precision != "auto":
        return precision
    if lockstep or not device.startswith("cpu"):
        return "float32"
    if cpu_bf16 is None:
        from ravencam.perception.detector import cpu_has_bf16

        cpu_bf16 = cpu_has_bf16()
    if cpu_bf16:
        return "bfloat16"
    if int8 is None:
        from ravencam.perception.int8 import int8_available

        int8 = int8_available()
    return "int8" if int8 else "float32"


def cxx_compiler() -> str | None:
    """The C++ compiler torch.compile's inductor builds with, as its ``cpp.cxx`` default picks it
    (``$CXX``, else ``g++``; ``clang++`` on macOS), where it is found; else None."""
    import os
    import shutil

    return shutil.which(os.environ.get("CXX", "clang++" if sys.platform == "darwin" else "g++"))


def backbone_compiled(
    settings: Settings, device: str, precision: str, *, lockstep: bool, compiler: str | None | bool = True
) -> bool:
    """Whether the loop's detector runs its backbone through torch.compile (``perception.compile``):
    ``auto`` in real time on the CPU in each of its precisions (1.07–1.12× a pair in int8, 1.12–1.22× in
    bfloat16 autocast: docs/closed-loop.md, The detector's speed) where a C++ compiler is found
    (``compiler``; True: :func:`cxx_compiler` looks), not in lockstep (its figures stay those of the
    eager network), nor on CUDA (not measured).

    Raises:
        ConfigError: ``on`` where no C++ compiler is found.
    """
    mode = settings.perception.compile
    if mode == "off":
        return False
    found = cxx_compiler() if compiler is True else compiler
    if mode == "on":
        if not found:
            raise ConfigError(
                "perception.compile = on needs the C++ compiler torch.compile builds with ($CXX, else g++ on "
                "the PATH); none found: install one, or use auto or off"
            )
        return True
    return (
        bool(found)
        and not lockstep
        and device.startswith("cpu")
        and precision in ("float32", "int8", "bfloat16")
    )


def stereo_detect(detector: Any, settings: Settings, *, lockstep: bool = False) -> Detect:
    """``detect(frame)`` of a :class:`~ravencam.perception.detector.Detector` in the ``perception.stereo``
    mode (:func:`stereo_mode`): ``both`` detects in both eyes (one batch) and finds objects seen in one
    eye only in the other by stereo matching; ``left+match`` detects in the left eye and finds every
    object in the right eye by matching (:func:`~ravencam.perception.stereo_match.complete_stereo`).
    ``detect(frame, hints)`` takes the tracks' :func:`disparity_hints` for the matcher."""
    from ravencam.perception.stereo_match import complete_stereo

    mode = stereo_mode(settings, str(detector.device), lockstep=lockstep)
    min_score = settings.perception.match_min_score

    def detect(frame: StereoFrame, hints: Any = ()) -> StereoDetections:
        if mode == "left+match":
            (left,) = detector.detect([frame.left])
            found = StereoDetections(tuple(left), ())
        else:
            left, right = detector.detect([frame.left, frame.right])
            found = StereoDetections(tuple(left), tuple(right))
        completed, _ = complete_stereo(
            found, frame.left, frame.right, settings, mode=mode, min_score=min_score, hints=hints
        )
        return completed

    return detect


STALE_HOLDS = ("hold: perception is", "hold: the detection behind")


def timing_figures(
    records: list[dict[str, Any]], perceive: Any, mode: str, command_rate_hz: float | None = None
) -> dict[str, Any]:
    """How a run kept up, from its log lines and its perceiver: the ``mode``; decisions per second
    (loop steps over the run's time); detections per second and frames dropped (an
    :class:`AsyncPerceiver`; in lockstep every step detects); the objects the detections found in each
    eye (``detected_left``, ``detected_right``: in ``left+match`` the right eye's are those the matcher
    placed, so their ratio is its share); the median and 90th percentile age of the detection behind the
    objects at each step; and the steps held for staleness after the first detection. With
    ``command_rate_hz`` (the policy's ``max_command_rate_hz``), also how many of those holds came within
    the rate limit's wait after a command was sent (``stale_holds_in_rate_wait``): on such a step the
    policy would have sent nothing anyway, so the hold kept the arm from no move."""
    import numpy as np

    ts = [r["t_s"] for r in records]
    duration = ts[-1] - ts[0] if len(ts) > 1 else 0.0
    out: dict[str, Any] = {"mode": mode, "steps": len(records), "duration_s": round(duration, 3)}
    rate = (len(records) - 1) / duration if duration > 0 else None
    out["decisions_hz"] = rate
    stats = getattr(perceive, "stats", None)
    if isinstance(stats, WorkerStats):
        out["detections"] = stats.detected
        out["detections_hz"] = stats.detected / duration if duration > 0 else None
        out["dropped_frames"] = stats.dropped
        out["detection_latency_median_s"] = float(np.median(stats.latency_s)) if stats.latency_s else None
        ages = list(getattr(perceive, "detection_ages_s", []))
        per_eye = getattr(perceive, "detected_per_eye", None) or {}
    else:  # synchronous: every step detects its own frame, the age is the perception latency
        out["detections"] = len(records)
        out["detections_hz"] = rate
        out["dropped_frames"] = 0
        ages = [r.get("latency_ms", {}).get("perception", 0.0) / 1000 for r in records]
        out["detection_latency_median_s"] = float(np.median(ages)) if ages else None
        per_eye = {eye: sum(len(r["detections"][eye]) for r in records) for eye in ("left", "right")}
    out["detected_left"] = per_eye.get("left")
    out["detected_right"] = per_eye.get("right")
    out["detection_age_median_s"] = float(np.median(ages)) if ages else None
    out["detection_age_p90_s"] = float(np.percentile(ages, 90)) if ages else None
    first = next(
        (k for k, r in enumerate(records) if r["detections"]["left"] or r["detections"]["right"]), None
    )
    held = in_wait = 0
    wait_s = 1.0 / command_rate_hz if command_rate_hz else 0.0
    last_sent_s: float | None = None
    for k, r in enumerate(records):
        if first is not None and k > first:
            reason = (r.get("decision") or {}).get("reason", "")
            if reason.startswith(STALE_HOLDS):
                held += 1
                in_wait += last_sent_s is not None and r["t_s"] - last_sent_s < wait_s
        if r.get("sent"):
            last_sent_s = r["t_s"]
    out["stale_holds_after_first_detection"] = held
    out["stale_holds_in_rate_wait"] = in_wait if command_rate_hz else None
    return out


def detector_for_loop(weights: Any, settings: Settings, *, lockstep: bool = False) -> Any:
    """The :class:`~ravencam.perception.detector.Detector` of ``weights`` with the configured class list
    (heads remapped by class id, as ``evaluate`` does too), the loop's ``perception.proposals``,
    ``perception.min_score`` (and the :func:`class_min_scores` of its :func:`stereo_mode`),
    ``perception.short_side_px`` and ``perception.drop_nested``, on CUDA when present, in the
    :func:`detector_precision` of a lockstep or real-time run (torch loaded here; int8 from the model's
    recorded activation ranges, :func:`~ravencam.perception.int8.ranges_for_weights`), its backbone
    through torch.compile where :func:`backbone_compiled` says so (compiled by its first detection: the
    real-time loop's :func:`warm_up`, before the run)."""
    from ravencam.perception.detector import NESTED_INSIDE, Detector, default_device

    p = settings.perception
    device = default_device()
    precision = detector_precision(settings, device, lockstep=lockstep)
    detector = Detector.from_checkpoint(
        weights,
        classes=settings.classes,
        device=device,
        proposals=p.proposals,
        max_detections=min(p.proposals, 50),
        score_thresh=p.min_score,
        short_side_px=p.short_side_px,
        nested_inside=NESTED_INSIDE if p.drop_nested else None,
        bf16=precision == "bfloat16",
        class_score_thresh=class_min_scores(settings, stereo_mode(settings, str(device), lockstep=lockstep)),
    )
    if precision == "int8":
        from ravencam.perception.int8 import ranges_for_weights

        ranges, source = ranges_for_weights(detector, weights, log=_tell)
        detector.quantize(ranges, source=str(source))
    if backbone_compiled(settings, device, precision, lockstep=lockstep):
        _tell("compiling the detector's backbone with torch.compile (on its first detection, some 10 s)")
        detector.compile(log=_tell)
    return detector


def _tell(message: str) -> None:
    print(f"ravencam: {message}", file=sys.stderr, flush=True)


WARM_UP_PASSES = 2  # torch's first passes set up its kernels: 0.41, 0.32, then 0.23–0.27 s on 2 cores


def warm_up(detect: Detect, settings: Settings, passes: int = WARM_UP_PASSES) -> None:
    """Run ``detect`` on ``passes`` grey frames of the camera's size, so that the run's first detection
    is as fast as the others (the objects of a run's first second are otherwise the oldest)."""
    import numpy as np

    from ravencam.sources.frames import StereoFrame

    grey = np.full((settings.camera.height, settings.camera.width, 3), 128, np.uint8)
    for k in range(passes):
        detect(StereoFrame(grey, grey, 0.0, k, "warm-up"))


def loop_detect(
    weights: Any, settings: Settings, *, lockstep: bool, threads: int | None = DETECT_THREADS
) -> tuple[Detect, str, str]:
    """The real-time loop's ``detect(frame)`` of the model ``weights`` (:func:`stereo_detect`), its
    torch device and its :func:`detector_precision` (``float32``, ``bfloat16`` or ``int8``): with
    ``perception.worker = "process"`` in a process of its own
    (:class:`~ravencam.pipeline.detect_process.DetectProcess`; close it after the run), else here, where
    the worker's thread runs it; ``threads`` torch threads for the detector. Either way :func:`warm_up`
    runs it first."""
    if settings.perception.worker == "process":
        from ravencam.pipeline.detect_process import DetectProcess

        process = DetectProcess(weights, settings, lockstep=lockstep, threads=threads)
        return process, process.device, process.precision
    detector = detector_for_loop(weights, settings, lockstep=lockstep)
    if threads is not None:
        set_threads(threads, None)
    detect = stereo_detect(detector, settings, lockstep=lockstep)
    warm_up(detect, settings)
    return detect, str(detector.device), _precision_of(detector)


def _precision_of(detector: Any) -> str:
    """What a :class:`~ravencam.perception.detector.Detector` computes in, as :func:`detector_precision`
    names it, and ``, compiled`` where its backbone runs through torch.compile."""
    return str(detector.precision) + (", compiled" if getattr(detector, "compiled", False) else "")


def loop_perceiver(
    weights: Any, settings: Settings, *, lockstep: bool, clock: Callable[[], float] = time.monotonic
) -> tuple[Any, str]:
    """The perceiver of ``drive``/``demo`` for a model's ``weights`` (None: the renderer's truth, which
    answers at once): in lockstep the model on every frame, synchronously; otherwise an
    :class:`AsyncPerceiver` (close it after the run) around :func:`loop_detect` (the detector in its own
    process by default, on :data:`DETECT_THREADS` threads). Both run the ``perception.stereo`` mode.
    Returns the perceiver and its label."""
    from pathlib import Path

    from ravencam.pipeline.perceive import TRUTH_LABEL, truth_perceiver

    if weights is None:
        return truth_perceiver, TRUTH_LABEL
    if lockstep:
        detector = detector_for_loop(weights, settings, lockstep=True)
        mode = stereo_mode(settings, str(detector.device), lockstep=True)
        label = f"model {Path(weights).name} ({mode}, {_precision_of(detector)})"
        return stereo_detect(detector, settings, lockstep=True), label
    set_threads(None, LOOP_CV_THREADS)
    detect, device, precision = loop_detect(weights, settings, lockstep=False)
    mode = stereo_mode(settings, device, lockstep=False)
    label = f"model {Path(weights).name} ({mode}, {precision})"
    return AsyncPerceiver(detect, settings, clock=clock), label
