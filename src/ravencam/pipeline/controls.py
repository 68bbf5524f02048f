"""What another thread (a live view, a signal handler) may change in a running loop: :class:`LoopControls`.

Thread-safe: the setters run in the caller's thread, the loop reads everything once per step. STOP acts
at once: :meth:`LoopControls.request_stop` calls the driver's stop path from the calling thread (the
running move ends, the arm holds), and the loop then holds (sends nothing) until :meth:`resume`. A pressed
pedal wins over the controls: the loop pauses autonomy while a pedal is (or was just) pressed, whatever
they say, and :meth:`resume` does not lift that pause.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, Literal

__all__ = ["LoopControls", "Autonomy", "AUTONOMY_MODES"]

Autonomy = Literal["on", "shadow", "off"]
AUTONOMY_MODES: tuple[str, ...] = ("on", "shadow", "off")


def check_autonomy(value: str) -> str:
    if value not in AUTONOMY_MODES:
        raise ValueError(f"autonomy must be on, shadow or off, got {value!r}")
    return value


class LoopControls:
    """Autonomy, STOP and the end of a run, shared between the loop and other threads.

    Args:
        autonomy: ``on`` sends the policy's moves; ``shadow`` proposes and logs without moving; ``off``
            only logs frames and detections.
        stop: what :meth:`request_stop` calls (the loop attaches its driver's ``stop``); may be given
            later with :meth:`attach_stop`.
    """

    def __init__(self, autonomy: Autonomy = "shadow", stop: Callable[[], Any] | None = None) -> None:
        self._lock = threading.Lock()
        self._autonomy = check_autonomy(autonomy)
        self._held = False
        self._hold_reason = ""
        self._end = threading.Event()
        self._stop = stop
        self.stop_errors: list[str] = []  # why a requested stop could not reach the arm

    @property
    def autonomy(self) -> str:
        with self._lock:
            return self._autonomy

    @autonomy.setter
    def autonomy(self, value: str) -> None:
        value = check_autonomy(value)
        with self._lock:
            self._autonomy = value

    def attach_stop(self, stop: Callable[[], Any] | None) -> None:
        """The driver's stop path (``ArmDriver.stop``), called by :meth:`request_stop`."""
        with self._lock:
            self._stop = stop

    def request_stop(self, reason: str = "STOP requested") -> None:
        """End the running move now, from this thread, and make the loop hold until :meth:`resume`."""
        with self._lock:
            self._held, self._hold_reason = True, reason
            stop = self._stop
        if stop is not None:
            try:
                stop()
            except Exception as err:  # noqa: BLE001 - a dead link still leaves the loop holding
                self.stop_errors.append(str(err))

    def resume(self) -> None:
        """Lift a STOP: the loop follows ``autonomy`` again (a pedal's pause still applies)."""
        with self._lock:
            self._held, self._hold_reason = False, ""

    @property
    def held(self) -> str | None:
        """Why the loop holds (STOP), or None."""
        with self._lock:
            return self._hold_reason if self._held else None

    def request_end(self) -> None:
        """Ask the loop to end after the current step (the arm holds, the summary is made)."""
        self._end.set()

    @property
    def end_requested(self) -> bool:
        return self._end.is_set()
