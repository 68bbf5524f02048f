"""Fixtures of the IBIS tests: a manual clock, simulated arms on real ptys, and I/O waits."""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest

from ravencam.config.arm import ArmSettings
from ravencam.ibis.clock import ManualClock
from ravencam.ibis.driver import ArmDriver
from ravencam.ibis.sim import ArmSimulator, PtyServer


def wait_io(predicate: Callable[[], object], timeout_s: float = 3.0, what: str = "condition"):
    """Wait (real time, bounded) for I/O between threads to make ``predicate`` true; its value."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.001)


def settle(server: PtyServer, driver: ArmDriver) -> None:
    """Wait until the pty server made two passes since now and the driver read all it wrote."""
    rounds = server.rounds
    # generous: on a loaded 2-core machine a thread can wait seconds for the interpreter
    wait_io(lambda: server.rounds >= rounds + 2, timeout_s=15.0, what="a pass of the pty server")
    if driver.link_up:
        try:
            wait_io(lambda: driver.counters.bytes_in >= server.bytes_written or not driver.link_up,
                    timeout_s=0.5)  # fmt: skip
        except AssertionError:
            pass  # bytes written to a pty the driver has not reopened yet


def advance_until(
    arm: Arm,
    predicate: Callable[[], object],
    step_s: float = 0.01,
    limit_s: float = 5.0,
    what: str = "condition",
) -> float:
    """Advance the manual clock ``step_s`` at a time, letting the I/O of each step settle, until
    ``predicate``; returns the clock time that passed."""
    start = arm.clock.now()
    settle(arm.server, arm.driver)
    while not predicate():
        if arm.clock.now() - start > limit_s:
            raise AssertionError(f"{what} not reached within {limit_s} s of clock time")
        arm.clock.advance(step_s)
        settle(arm.server, arm.driver)
    return arm.clock.now() - start


@pytest.fixture
def clock() -> ManualClock:
    return ManualClock()


class Arm:
    """A simulated arm on a pty and a driver connected to it, on one manual clock."""

    def __init__(self, tmp_path, clock: ManualClock, protocol: str, **settings) -> None:
        self.clock = clock
        self.sim = ArmSimulator(protocol, clock, reboot_delay_s=0.05)
        self.server = PtyServer(self.sim, tmp_path / f"tty-{protocol}")
        self.server.start()
        self.settings = ArmSettings(protocol=protocol, **settings)
        self.driver = ArmDriver(self.server.path, self.settings, clock=clock)
        self.period_s = self.sim.period_s

    def connect(self) -> ArmDriver:
        self.driver.open(wait=False)
        # The first state, and (framed) the session confirmed: only then does the arm take moves.
        advance_until(self, lambda: self.driver.ready, what="first state")
        return self.driver

    def fresh_state(self):
        """Advance one telemetry period and return the state it brought."""
        now = self.clock.advance(self.period_s)
        settle(self.server, self.driver)
        return wait_io(lambda: self.driver.state if self.driver.state and self.driver.state.t_s >= now
                       else None, what="fresh telemetry")  # fmt: skip

    def close(self) -> None:
        self.driver.close()
        self.server.close()


@pytest.fixture
def framed_arm(tmp_path, clock):
    arm = Arm(tmp_path, clock, "framed")
    yield arm
    arm.close()


@pytest.fixture
def legacy_arm(tmp_path, clock):
    arm = Arm(tmp_path, clock, "legacy")
    yield arm
    arm.close()
