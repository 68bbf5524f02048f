"""The detector in a process of its own, so that it shares no interpreter lock with the loop
(docs/closed-loop.md, Asynchronous perception).

In one process the loop's Python (rendering or capture glue, the tracker's bookkeeping, geometry, the
policy, the log) and the detector's (torchvision's detection code calls some three hundred modules a
frame, each taking the lock back) run by turns on one interpreter lock. On a 2-core machine the
detector's thread then waits for it for about an eighth of each detection (``bench/tracking.py``
compares ``perception.worker = process`` with ``thread``). :class:`DetectProcess` is a
``detect(frame, hints) -> StereoDetections`` for :class:`~ravencam.pipeline.perceiver.DetectionWorker`
that runs :func:`~ravencam.pipeline.perceiver.stereo_detect` in a child interpreter: the frame's two
images go over a pipe, the detections come back, and the worker's thread waits without holding the lock.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
from multiprocessing.connection import Connection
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


def _serve(inbox: Connection, outbox: Connection) -> None:
    """The child: take the model and the settings, load the detector, then answer frames until ``None``
    comes or the parent's end of the pipe closes."""
    from ravencam.pipeline.perceiver import (
        LOOP_CV_THREADS,
        _precision_of,
        detector_for_loop,
        set_threads,
        stereo_detect,
        warm_up,
    )

    try:
        weights, settings, lockstep, threads = inbox.recv()
        set_threads(threads, LOOP_CV_THREADS)
        detector = detector_for_loop(weights, settings, lockstep=lockstep)
        detect = stereo_detect(detector, settings, lockstep=lockstep)
        warm_up(detect, settings)
    except Exception as err:  # noqa: BLE001 - handed to the parent, which raises it
        _answer(outbox, ("error", _sendable(err)))
        return
    if not _answer(outbox, ("ready", (str(detector.device), _precision_of(detector)))):
        return
    while True:
        try:
            msg = inbox.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        left, right, t_s, hints = msg
        try:
            answer = ("ok", detect(_Frame(left, right, t_s), hints))
        except Exception as err:  # noqa: BLE001 - raised again in the parent by __call__
            answer = ("error", _sendable(err))
        if not _answer(outbox, answer):
            return


def _answer(outbox: Connection, message: tuple[str, Any]) -> bool:
    """Send ``message`` to the parent; False when its end of the pipe is closed (it ended, or was killed
    while a detection ran: nobody is left to answer, and the child ends without a word)."""
    try:
        outbox.send(message)
    except OSError:  # BrokenPipeError, or the pipe's descriptor gone
        return False
    return True


class DetectProcess:
    """``detect(frame, hints=())``: :func:`~ravencam.pipeline.perceiver.stereo_detect` of the model
    ``weights`` in a child interpreter (see the module doc). Starting it waits until the model is loaded.

    Args:
        weights: the checkpoint.
        settings: camera, classes, pairing and ``perception`` (the detector's proposals, working size,
            stereo mode), as the loop has them.
        lockstep: the stereo mode and precision of a lockstep run (see
            :func:`~ravencam.pipeline.perceiver.stereo_mode`, :func:`~ravencam.pipeline.perceiver.detector_precision`).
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
        # a fresh interpreter (`python -m` this module), not multiprocessing's spawn, which imports the
        # caller's main script again (a script without an `if __name__ == "__main__"` guard would run
        # twice); nor a fork: torch's OpenMP pools do not survive one
        from_parent, to_child = os.pipe()  # (read end, write end)
        from_child, to_parent = os.pipe()
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "ravencam.pipeline.detect_process", str(from_parent), str(to_parent)],
                pass_fds=(from_parent, to_parent),
                env=env,
            )
        except OSError as err:
            os.close(to_child)
            os.close(from_child)
            raise PerceptionError(f"detector process: cannot start {sys.executable}: {err}") from err
        finally:
            os.close(from_parent)
            os.close(to_parent)
        self._outbox = Connection(to_child, readable=False)
        self._inbox = Connection(from_child, writable=False)
        self._closed = False
        try:
            self._outbox.send((str(weights), settings, lockstep, threads))
            device, precision = self._answer(start_timeout_s, "to load the model")
            self.device: str = device
            """The child's torch device (``cpu``, ``cuda:0``…)."""
            self.precision: str = precision
            """What the child's detector computes in: ``float32``, ``bfloat16`` or ``int8`` (its
            :func:`~ravencam.pipeline.perceiver.detector_precision`; the parent loads no torch to ask)."""
        except BaseException:
            self.close()
            raise

    @property
    def alive(self) -> bool:
        """The child runs."""
        return self._proc.poll() is None

    def __call__(self, frame: Any, hints: Any = ()) -> StereoDetections:
        """Detections of ``frame`` (its ``left``, ``right`` and ``t_s``), made in the child; ``hints`` as
        :func:`~ravencam.pipeline.perceiver.stereo_detect` takes them."""
        if self._closed:
            raise PerceptionError("detector process: used after close()")
        try:
            self._outbox.send((frame.left, frame.right, frame.t_s, tuple(hints)))
        except OSError as err:  # BrokenPipeError: the child is gone
            raise PerceptionError(f"detector process ended (exit code {self._proc.poll()})") from err
        return self._answer(None, "to detect")

    def _answer(self, timeout_s: float | None, what: str) -> Any:
        if timeout_s is not None and not self._inbox.poll(timeout_s):
            raise PerceptionError(f"detector process: no answer within {timeout_s:.0f} s {what}")
        try:
            kind, payload = self._inbox.recv()
        except (EOFError, OSError) as err:
            try:
                code = self._proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                code = None
            raise PerceptionError(f"detector process ended when asked {what} (exit code {code})") from err
        if kind == "error":
            raise payload
        return payload

    def close(self) -> None:
        """End the child (after the detection it runs); safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self._outbox.send(None)
        except OSError:
            pass
        try:
            self._proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            self._proc.terminate()
            self._proc.wait(timeout=5.0)
        self._outbox.close()
        self._inbox.close()

    def __enter__(self) -> DetectProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


if __name__ == "__main__":  # the child: python -m ravencam.pipeline.detect_process IN_FD OUT_FD
    _serve(Connection(int(sys.argv[1]), writable=False), Connection(int(sys.argv[2]), readable=False))
