"""The driver against ravencam's real firmware running in simavr (status, jog, ack, heartbeat hold).

The firmware runs paced to wall-clock time, so the driver here uses the real monotonic clock: the
firmware's own time (in CPU cycles) is what the heartbeat test measures.
"""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import threading
import time

import pytest
import serial
from support.simavr import requirements_missing, run_firmware

from ravencam.config.arm import ArmSettings
from ravencam.errors import ArmStateError
from ravencam.ibis import kinematics as kin
from ravencam.ibis import protocol as P
from ravencam.ibis.driver import ArmDriver

pytestmark = [
    pytest.mark.simavr,
    pytest.mark.skipif(requirements_missing() is not None, reason=str(requirements_missing())),
]


# One firmware run per test, so that the tests pass in any order and alone (each starts at the boot pose).
@pytest.fixture
def driver(tmp_path):
    with run_firmware(tmp_path / "ibis.pty", paused=True) as firmware:
        # No command-rate limit here: each jog waits for its ack anyway, and the tests wait for I/O only.
        settings = ArmSettings(protocol="framed", open_timeout_s=5.0, max_command_rate_hz=1000)
        d = ArmDriver(str(firmware.pty_path), settings)
        d.open(wait=False)
        firmware.start()  # the pty is open: the boot frame is not missed
        d._wait_ready(5.0)  # the first telemetry and this host's session
        yield d
        d.close()


@pytest.fixture
def firmware(tmp_path):
    with run_firmware(tmp_path / "ibis.pty", paused=True) as arm:
        yield arm


def fresh(driver: ArmDriver, after_s: float):
    return driver.wait_for_state(newer_than_s=after_s, timeout_s=2.0)


def test_status_boot_frame_and_start_pose(driver):
    assert driver.boot is not None and driver.boot.protocol == 2 and driver.boot.session is not None
    assert driver.boot.firmware.startswith("ravencam-ibis/")
    state = driver.state
    expected = kin.start_joints(kin.RAVENCAM)
    assert state.joints.bottom_rad == expected.bottom_rad and state.joints.actuator_pos == 40
    camera_mm, sight = kin.arm_pose(expected)
    assert state.pose.position_mm == pytest.approx(camera_mm, abs=0.06)
    assert state.pose.optical_axis == pytest.approx(sight, abs=1e-3)
    assert P.limit_names(state.limits) == ["bottom_max", "top_min", "actuator_min"]


def test_jogs_are_acknowledged_and_match_the_python_kinematics(driver):
    expected = kin.start_joints(kin.RAVENCAM)
    assert driver.state.joints.top_rad == expected.top_rad  # each test starts at the boot pose
    for move, steps in (("I", 5), ("L", 2), ("D", 1), ("R", 1)):
        ack = driver.jog(move, steps)
        assert ack.status == "DONE" and ack.steps_done == steps
        for _ in range(steps):
            expected, _ = kin.step(expected, move, kin.RAVENCAM)
        state = fresh(driver, time.monotonic())  # the firmware's next telemetry, within 20 ms
        j = state.joints
        assert (j.base_rad, j.bottom_rad, j.actuator_pos) == (
            pytest.approx(expected.base_rad), pytest.approx(expected.bottom_rad), expected.actuator_pos,
        )  # fmt: skip
        assert j.top_rad == pytest.approx(expected.top_rad, abs=1e-4)  # 4 decimals on the wire
    counters = driver.link_counters()
    assert counters["crc_errors"] == 0 and counters["commands"] == 4
    assert counters["round_trip_p50_ms"] is not None


def test_a_long_move_runs_on_the_drivers_heartbeat(driver):
    ack = driver.jog("L", 30)  # 580 ms of steps, far beyond the 200 ms hold
    assert ack.status == "DONE" and ack.steps_done == 30
    assert driver.state.joints.base_rad == pytest.approx(1.57 + 0.6, abs=0.021)


def test_the_driver_refuses_a_move_the_firmware_would_clamp(driver):
    base = driver.state.joints.base_rad
    steps = round((2.97 - base) / 0.02) + 1
    with pytest.raises(ArmStateError, match="would clamp at base_max"):
        driver.jog("L", steps)


def test_retry_is_acknowledged_again_and_silence_holds_the_arm(firmware):
    with serial.Serial(str(firmware.pty_path), 115200, timeout=0.1) as port:
        firmware.start()
        parser = P.FramedParser()
        messages: list = []

        def until(pred, count=1, timeout_s=3.0):
            """Read until ``count`` messages satisfy ``pred``; those messages."""
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                messages.extend(parser.feed(port.read(4096)))
                found = [m for m in messages if pred(m)]
                if len(found) >= count:
                    return found
            raise AssertionError("expected message not received")

        until(lambda m: isinstance(m, P.Telemetry))
        port.write(P.encode_session(5))
        until(lambda m: isinstance(m, P.Boot) and m.session == 5)
        port.write(P.encode_move(7, "L", 1))
        first = until(lambda m: isinstance(m, P.Ack) and m.seq == 7)
        port.write(P.encode_move(7, "L", 1))  # the same sequence number: a retry
        acks = until(lambda m: isinstance(m, P.Ack) and m.seq == 7, count=2)
        assert acks == [first[0], first[0]]
        seen = len(messages)
        until(lambda m: isinstance(m, P.Telemetry) and messages.index(m) >= seen)  # after the retry
        states = [m for m in messages if isinstance(m, P.Telemetry)]
        assert states[-1].base_rad == pytest.approx(1.59)  # executed once

        # A 50-step move and then silence: the firmware holds after 200 ms of its own time.
        port.write(P.encode_move(8, "R", 50))
        sent_cycles = firmware.rx_line_cycles()[-1]
        hold = until(lambda m: isinstance(m, P.Ack) and m.seq == 8)[0]
        # steps 20 ms apart from the frame on; none 200 ms or more after it
        assert hold.status == "HOLD" and 1 <= hold.steps_done <= 10
        states = [m for m in messages if isinstance(m, P.Telemetry)]
        assert states[-1].steps_left == 0
        assert firmware.seconds(firmware.cycles()) - firmware.seconds(sent_cycles) >= 0.2


def _arm_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ravencam", "arm", *args], capture_output=True, text=True,
                          timeout=60)  # fmt: skip


def test_two_host_processes_one_after_the_other_each_move_runs_once(firmware):
    """Issue 13, item 1, on the real firmware: each process starts its sequence numbers at 1 and the arm
    does not reset between them (a pty has no DTR). Before host sessions the second jog got the first's
    acknowledgement, "DONE, 5 steps", and the base never moved."""
    firmware.start()
    port = str(firmware.pty_path)
    first = _arm_cli("jog", "in:5", "--port", port)
    assert first.returncode == 0, first.stderr
    assert "zoom in ×5: DONE, 5 steps" in first.stdout
    second = _arm_cli("jog", "left:4", "--port", port)
    assert second.returncode == 0, second.stderr
    assert "pan left ×4: DONE, 4 steps" in second.stdout
    status = _arm_cli("status", "--port", port, "--json")
    assert status.returncode == 0, status.stderr
    joints = json.loads(status.stdout)["joints"]
    expected = kin.start_joints(kin.RAVENCAM)
    for move in "IIIIILLLL":
        expected, _ = kin.step(expected, move, kin.RAVENCAM)
    assert joints["base_rad"] == pytest.approx(expected.base_rad) == pytest.approx(1.65)
    assert joints["bottom_rad"] == pytest.approx(expected.bottom_rad)
    assert joints["actuator_pos"] == expected.actuator_pos


def test_stop_from_another_thread_ends_the_firmwares_move_at_once(firmware):
    """Issue 15: ``stop()`` from another thread (a web view's STOP button) takes effect at once: the
    firmware takes no step after it (every servo step is one the STOP acknowledgement counts)."""
    settings = ArmSettings(protocol="framed", open_timeout_s=5.0, max_command_rate_hz=1000)
    d = ArmDriver(str(firmware.pty_path), settings)
    d.open(wait=False)
    try:
        firmware.start()  # the pty is open: the boot frame is not missed
        d._wait_ready(5.0)
        result: list = []
        mover = threading.Thread(target=lambda: result.append(d.jog("L", 60)), name="test-mover")
        mover.start()
        d.wait_for_state(newer_than_s=time.monotonic() + 0.2, timeout_s=5.0)  # about ten steps in
        lines_before = len(firmware.rx_line_cycles())
        stop_ack = d.stop()  # from this thread, while the mover waits for its acknowledgement
        mover.join(timeout=10)
    finally:
        d.close()
    assert stop_ack.status == "DONE" and stop_ack.move == "S"
    (ack,) = result
    assert ack.status == "STOP" and 0 < ack.steps_done < 60
    widths = firmware.width_changes(6)  # the base servo's pin; the first is the boot pulse
    # Interrupt latency jitters a width by a few cycles; a step of 0.02 rad is 189 cycles.
    changes = [c for (_, w0), (c, w) in itertools.pairwise(widths) if abs(w - w0) > 100]
    assert len(changes) <= ack.steps_done  # no step after the stop (one pulse frame may carry two)
    # When the stop frame entered the UART: the first host line after the count taken just before stop().
    stop_cycle = firmware.rx_line_cycles()[lines_before]
    after_ms = (changes[-1] - stop_cycle) / firmware.frequency_hz * 1000
    print(f"last base step {after_ms:.1f} ms (simulated) after the stop frame (negative: before it)")
