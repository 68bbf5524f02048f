"""Clocks injected into the driver and the simulator: the real monotonic clock and a manual one for tests.

Every timeout, age and backoff of ``ravencam.ibis`` is measured on a :class:`Clock`. With
:class:`ManualClock` time moves only when a test calls :meth:`ManualClock.advance`; threads waiting on
it wake then, so tests never sleep to let time pass (they may still wait, with a real timeout, for I/O).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Protocol

__all__ = ["Clock", "MonotonicClock", "ManualClock"]

# With a manual clock a waiter re-checks its predicate this often (real seconds): other threads may
# make it true, and the clock may have been advanced.
_MANUAL_POLL_S = 0.005


class Clock(Protocol):
    def now(self) -> float:
        """Seconds on this clock."""

    def sleep(self, duration_s: float) -> None:
        """Block until ``duration_s`` has passed on this clock."""

    def wait_for(self, cond: threading.Condition, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """With ``cond`` held, wait until ``predicate()`` or ``timeout_s`` on this clock; its last value."""


class MonotonicClock:
    """``time.monotonic``: what the driver and simulator use outside tests."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, duration_s: float) -> None:
        if duration_s > 0:
            time.sleep(duration_s)

    def wait_for(self, cond: threading.Condition, predicate: Callable[[], bool], timeout_s: float) -> bool:
        return cond.wait_for(predicate, timeout=max(0.0, timeout_s))


class ManualClock:
    """A clock that moves only when told to; thread-safe.

    ``real_limit_s``: a waiter whose deadline the clock never reaches gives up after this many real
    seconds, so a test whose clock stopped fails instead of hanging.
    """

    def __init__(self, start_s: float = 1000.0, real_limit_s: float = 10.0) -> None:
        self._now = float(start_s)
        self._changed = threading.Condition()
        self.real_limit_s = real_limit_s

    def now(self) -> float:
        return self._now

    def advance(self, duration_s: float) -> float:
        """Move time forward by ``duration_s`` and wake every waiter; returns the new time."""
        if duration_s < 0:
            raise ValueError(f"duration_s = {duration_s} must be ≥ 0: a clock does not run backwards")
        with self._changed:
            self._now += duration_s
            self._changed.notify_all()
        return self._now

    def sleep(self, duration_s: float) -> None:
        deadline = self._now + duration_s
        give_up = time.monotonic() + self.real_limit_s
        with self._changed:
            while self._now < deadline and time.monotonic() < give_up:
                self._changed.wait(_MANUAL_POLL_S * 20)

    def wait_for(self, cond: threading.Condition, predicate: Callable[[], bool], timeout_s: float) -> bool:
        deadline = self._now + timeout_s
        give_up = time.monotonic() + self.real_limit_s
        while True:
            if predicate():
                return True
            if self._now >= deadline or time.monotonic() >= give_up:
                return False
            cond.wait(_MANUAL_POLL_S)
