"""``ravencam arm`` across processes, as a user runs it from two shells (real processes, real ptys)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from support.processes import popen_interruptible

from ravencam.ibis import kinematics as kin

RAVENCAM = [sys.executable, "-m", "ravencam"]


def _arm(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([*RAVENCAM, "arm", *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def arm_sim(tmp_path):
    """``ravencam arm sim`` in its own process; yields a function starting one for a protocol."""
    started: list[subprocess.Popen] = []

    def start(protocol: str = "framed", link: Path | None = None) -> str:
        link = link or tmp_path / f"sim-{protocol}" / "ttyIBIS"
        process = popen_interruptible(
            [*RAVENCAM, "arm", "sim", "--protocol", protocol, "--link", str(link), "--reboot-delay", "0"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        started.append(process)
        path = process.stdout.readline().strip()
        assert path == str(link), process.stderr.read()
        return path

    yield start
    for process in started:
        process.send_signal(signal.SIGINT)
        process.wait(timeout=10)
        process.stdout.close()
        process.stderr.close()


def test_two_host_processes_one_after_the_other_each_move_runs_once(arm_sim):
    """Issue 13, item 1, the repro: each process starts its sequence numbers at 1; the simulator keeps
    running between them. Before host sessions, the pan got the zoom's ack "DONE, 5 steps" and the base
    stayed at 1.57."""
    port = arm_sim()
    first = _arm("jog", "in:5", "--port", port)
    assert first.returncode == 0, first.stderr
    assert first.stdout.splitlines() == ["zoom in ×5: DONE, 5 steps"]
    second = _arm("jog", "left:4", "--port", port)
    assert second.returncode == 0, second.stderr
    assert second.stdout.splitlines() == ["pan left ×4: DONE, 4 steps"]
    status = _arm("status", "--port", port, "--json")
    assert status.returncode == 0, status.stderr
    joints = json.loads(status.stdout)["joints"]
    expected = kin.start_joints(kin.RAVENCAM)
    for move in "IIIIILLLL":
        expected, _ = kin.step(expected, move, kin.RAVENCAM)
    assert joints["base_rad"] == pytest.approx(1.65)
    assert (joints["bottom_rad"], joints["actuator_pos"]) == (
        pytest.approx(expected.bottom_rad),
        expected.actuator_pos,
    )


def test_a_legacy_simulator_started_in_another_shell_can_be_jogged(arm_sim):
    """Issue 15: `arm sim --protocol legacy`, then `arm jog R R I --port PATH --protocol legacy` from another
    process was refused ("no boot banner seen, so the joints are unknown"): the simulator booted before the
    port was opened. The joints are now recovered from the telemetry."""
    port = arm_sim("legacy")
    jog = _arm("jog", "R", "R", "I", "--port", port, "--protocol", "legacy")
    assert jog.returncode == 0, jog.stderr
    assert jog.stdout.splitlines() == ["pan right ×1: sent", "pan right ×1: sent", "zoom in ×1: sent"]
    status = _arm("status", "--port", port, "--protocol", "legacy", "--json")
    assert status.returncode == 0, status.stderr
    info = json.loads(status.stdout)
    expected = kin.start_joints(kin.ORIGINAL)
    for move in "RRI":
        expected, _ = kin.step(expected, move, kin.ORIGINAL)
    assert info["joints_source"] == "recovered from telemetry, then dead reckoning"
    assert info["joints"]["base_rad"] == pytest.approx(1.53)
    assert info["joints"]["bottom_rad"] == pytest.approx(expected.bottom_rad)
    assert info["joints"]["actuator_pos"] == expected.actuator_pos


def test_a_second_process_on_the_port_is_refused_naming_the_holder(arm_sim, tmp_path):
    """Issue 13, item 6: with `arm log --port P` running, `arm jog --port P` failed mid-move."""
    port = arm_sim()
    out = tmp_path / "arm.jsonl"
    logger = popen_interruptible([*RAVENCAM, "arm", "log", "--port", port, "--out", str(out)],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert "logging" in logger.stderr.readline()  # the logger holds the port now
        jog = _arm("jog", "in:3", "--port", port)
        assert jog.returncode == 2
        assert jog.stderr.count("\n") == 1
        assert f"error: serial port {port!r} is in use by another process, pid {logger.pid} (" in jog.stderr
        assert "arm log --port" in jog.stderr and "stop it first" in jog.stderr
    finally:
        logger.send_signal(signal.SIGINT)
        assert logger.wait(timeout=10) == 0
        logger.stdout.close()
        logger.stderr.close()
