"""The detector in a process of its own, so that it shares no interpreter lock with the loop
(docs/closed-loop.md, Asynchronous perception).

In one process the loop's Python (rendering or capture glue, the tracker's bookkeeping, geometry, the
policy, the log) and the detector's (torchvision's detection code calls some three hundred modules a
frame, each taking the lock back) run by turns on one interpreter lock. On a 2-core machine the
detector's thread then waits for it for about an eighth of each detection (``bench/tracking.py``
compares ``perception.worker = process`` with ``thread``). :class:`DetectProcess` is a
``detect(frame) -> StereoDetections`` for :class:`~ravencam.pipeline.perceiver.DetectionWorker` that runs
:func:`~ravencam.pipeline.perceiver.stereo_detect` in a spawned process: the frame's two images go
over a pipe, the detections come back, and the worker's thread waits without holding the lock.
"""

from __future__ import annotations

import multiprocessing as mp
import pickle
from pathlib import Path
from typing import Any, NamedTuple

from ravencam.config.settings import Settings
from ravencam.errors import PerceptionError
from ravencam.geometry.detections import StereoDetections

__all__ = ["DetectProcess"]

START_TIMEOUT_S = 180.0  # importing torch and loading a model in a fresh interpreter, on a slow disk


class _Frame(NamedTuple):
    """What :func:`~ravencam.pipeline.perceiver.stereo_detect` reads of a frame."""

    left: Any
    right: Any
    t_s: float


def _sendable(err: BaseException) -> BaseException:
    """``err`` if it survives pickling, else a :class:`PerceptionError` with its message."""
    try:
        pickle.loads(pickle.dumps(err))
    except Exception:  # noqa: BLE001 - any exception that cannot cross the pipe as it is
        return PerceptionError(f"detector process: {type(err).__name__}: {err}")
    return err


def _serve(conn: Any, weights: str, settings: Settings, lockstep: bool, threads: int | None) -> None:
    """The child: load the detector, then answer frames until ``None`` or the parent's end of the pipe
    closes."""
    from ravencam.pipeline.perceiver import LOOP_CV_THREADS, detector_for_loop, set_threads, stereo_detect

    try:
        set_threads(threads, LOOP_CV_THREADS)
        detector = detector_for_loop(weights, settings)
        detect = stereo_detect(detector, settings, lockstep=lockstep)
    except Exception as err:  # noqa: BLE001 - handed to the parent, which raises it
        conn.send(("error", _sendable(err)))
        return
    conn.send(("ready", str(detector.device)))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        try:
            conn.send(("ok", detect(_Frame(*msg))))
        except Exception as err:  # noqa: BLE001 - raised again in the parent by __call__
            conn.send(("error", _sendable(err)))


class DetectProcess:
    """``detect(frame)``: :func:`~ravencam.pipeline.perceiver.stereo_detect` of the model ``weights``
    in a spawned process (see the module doc). Starting it waits until the model is loaded.

    Args:
        weights: the checkpoint.
        settings: camera, classes, pairing and ``perception`` (the detector's proposals, working size,
            stereo mode), as the loop has them.
        lockstep: the stereo mode of a lockstep run (see :func:`~ravencam.pipeline.perceiver.stereo_mode`).
        threads: torch intra-op threads in the child.
        start_timeout_s: how long the child may take to load the model.

    Raises:
        PerceptionError: the child could not start or load the model (its own error is raised when it
            crosses the pipe: a :class:`~ravencam.errors.CheckpointError` for a file that is no
            checkpoint), or it ended.
    """

    def __init__(
        self,
        weights: str | Path,
        settings: Settings,
        *,
        lockstep: bool = False,
        threads: int | None = 1,
        start_timeout_s: float = START_TIMEOUT_S,
    ) -> None:
        ctx = mp.get_context("spawn")  # torch's OpenMP pools do not survive a fork
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(
            target=_serve,
            args=(child, str(weights), settings, lockstep, threads),
            name="ravencam-detector",
            daemon=True,
        )
        self._proc.start()
        child.close()
        self._closed = False
        try:
            self.device: str = self._answer(start_timeout_s, "to load the model")
            """The child's torch device (``cpu``, ``cuda:0``…)."""
        except BaseException:
            self.close()
            raise

    def __call__(self, frame: Any) -> StereoDetections:
        """Detections of ``frame`` (its ``left``, ``right`` and ``t_s``), made in the child."""
        if self._closed:
            raise PerceptionError("detector process: used after close()")
        try:
            self._conn.send((frame.left, frame.right, frame.t_s))
        except (BrokenPipeError, OSError) as err:
            raise PerceptionError(f"detector process ended (exit code {self._proc.exitcode})") from err
        return self._answer(None, "to detect")

    def _answer(self, timeout_s: float | None, what: str) -> Any:
        if timeout_s is not None and not self._conn.poll(timeout_s):
            raise PerceptionError(f"detector process: no answer within {timeout_s:.0f} s {what}")
        try:
            kind, payload = self._conn.recv()
        except (EOFError, OSError) as err:
            self._proc.join(timeout=5.0)
            raise PerceptionError(f"detector process ended {what} (exit code {self._proc.exitcode})") from err
        if kind == "error":
            raise payload
        return payload

    def close(self) -> None:
        """End the child (after the detection it runs); safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self._conn.send(None)
        except (BrokenPipeError, OSError):
            pass
        self._proc.join(timeout=10.0)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout=5.0)
        self._conn.close()

    def __enter__(self) -> DetectProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
