"""``ravencam arm``: in-process with typer's runner against simulated arms on ptys, and as processes
for ``arm sim``, Ctrl-C and ``kill -9`` of the logger. These run on real time (the CLI's clock)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from support.processes import popen_interruptible
from typer.testing import CliRunner

from ravencam.cli import app
from ravencam.ibis.sim import ArmSimulator, PtyServer
from ravencam.ibis.telemetry_log import read_log

from .conftest import wait_io

runner = CliRunner()
RAVENCAM = [sys.executable, "-m", "ravencam"]


@pytest.fixture
def framed_pty(tmp_path):
    sim = ArmSimulator("framed", reboot_delay_s=0.0)
    with PtyServer(sim, tmp_path / "ttyIBIS") as server:
        yield sim, server.path


@pytest.fixture
def legacy_pty(tmp_path):
    sim = ArmSimulator("legacy", reboot_delay_s=0.0, period_s=0.05)
    with PtyServer(sim, tmp_path / "ttyLegacy") as server:
        yield sim, server.path


def invoke(*args: str):
    return runner.invoke(app, ["arm", *args])


def test_status_prints_joints_pose_limits_and_counters(framed_pty):
    _, port = framed_pty
    result = invoke("status", "--port", port)
    assert result.exit_code == 0, result.output
    assert "joints: base 1.5700 rad, bottom 2.9700 rad, top 0.1700 rad, actuator 40" in result.output
    assert "camera: (65.1, 65.1, 0.1) mm" in result.output
    assert "limits: bottom_max, top_min, actuator_min" in result.output


def test_status_json_is_one_object(framed_pty):
    _, port = framed_pty
    result = invoke("status", "--port", port, "--json")
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    assert info["protocol"] == "framed" and info["joints"]["actuator_pos"] == 40
    assert info["pose"]["position_mm"] == pytest.approx([65.1, 65.1, 0.1])


def test_status_of_a_legacy_arm_says_the_joints_are_dead_reckoned(legacy_pty):
    sim, port = legacy_pty
    # As a real Uno resets when its port opens: the banner comes after the command opened the port.
    sim.reboot_delay_s = 1.0
    sim.reboot()
    result = invoke("status", "--port", port, "--protocol", "legacy")
    assert result.exit_code == 0, result.output
    assert "joints (dead reckoning): base 1.5700 rad" in result.output


def test_jog_moves_and_reports_each_ack(framed_pty):
    sim, port = framed_pty
    result = invoke("jog", "in:2", "L", "--port", port)
    assert result.exit_code == 0, result.output
    assert result.output.splitlines() == ["zoom in ×2: DONE, 2 steps", "pan left ×1: DONE, 1 step"]
    assert sim.executed == ["I", "I", "L"]


def test_jog_of_a_legacy_arm_waits_until_telemetry_confirms_the_moves(legacy_pty):
    sim, port = legacy_pty
    sim.reboot_delay_s = 1.0
    sim.reboot()  # the banner comes after the command opened the port, as on a real Uno
    result = invoke("jog", "in:2", "--port", port, "--protocol", "legacy")
    assert result.exit_code == 0, result.output
    assert result.output.splitlines() == ["zoom in ×2: sent"]
    assert sim.executed == ["I", "I"]


def test_jog_dry_run_sends_nothing(framed_pty):
    sim, port = framed_pty
    result = invoke("jog", "in", "--port", port, "--dry-run")
    assert result.exit_code == 0, result.output
    assert "dry run: zoom in ×1 would be sent" in result.output
    assert sim.executed == []


def test_jog_refused_by_a_limit_is_one_line_and_exit_2(framed_pty):
    _, port = framed_pty
    result = invoke("jog", "up", "--port", port)
    assert result.exit_code == 2
    assert "error: tilt up ×1 refused: it would clamp at bottom_max" in result.output


@pytest.mark.parametrize(
    "move, message",
    [
        ("sideways", "unknown move 'sideways': use I O U D L R or in out up down left right"),
        ("in:x", "step count 'x' of 'in:x' is not an integer"),
        ("in:500", "step count 500 of 'in:500' is outside 1…100"),
    ],
)
def test_jog_rejects_a_bad_move_before_opening_the_port(move, message):
    result = invoke("jog", move, "--port", "/dev/does-not-matter")
    assert result.exit_code == 2 and message in result.output


def test_missing_port_is_one_clear_sentence(tmp_path):
    result = invoke("status", "--port", str(tmp_path / "ttyACM9"))
    assert result.exit_code == 2
    assert "does not exist: is the arm plugged in?" in result.output


def test_silent_device_is_one_clear_sentence(framed_pty):
    sim, port = framed_pty
    sim.stall()
    result = invoke("status", "--port", port, "--timeout", "0.3")
    assert result.exit_code == 2
    assert "no data from" in result.output and "within 0.3 s: the arm is silent" in result.output


def test_a_device_that_is_not_an_ibis_is_one_clear_sentence(tmp_path):
    master, slave = os.openpty()
    link = tmp_path / "ttyModem"
    os.symlink(os.ttyname(slave), link)
    stop = threading.Event()

    def modem():
        while not stop.is_set():
            os.write(master, b"AT\r\nOK\r\n")
            stop.wait(0.01)

    thread = threading.Thread(target=modem, daemon=True)
    thread.start()
    try:
        result = invoke("status", "--port", str(link), "--timeout", "0.3")
    finally:
        stop.set()
        thread.join()
        os.close(master)
        os.close(slave)
    assert result.exit_code == 2
    assert "bytes but no framed IBIS message within 0.3 s: not an IBIS" in result.output


def test_the_wrong_protocol_is_named(legacy_pty):
    _, port = legacy_pty
    result = invoke("status", "--port", port, "--timeout", "0.4")
    assert result.exit_code == 2
    assert "it looks like the legacy protocol: try --protocol legacy" in result.output


def _invoke_as_nobody(*args: str) -> tuple[int, str]:
    """Root opens anything: run the command in a forked child that dropped to user nobody."""
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: no return from here
        try:
            os.close(read_end)
            os.setgid(65534)
            os.setuid(65534)
            r = invoke(*args)
            os.write(write_end, json.dumps([r.exit_code, r.output]).encode())
        finally:
            os._exit(0)
    os.close(write_end)
    with os.fdopen(read_end) as pipe:
        data = pipe.read()
    os.waitpid(pid, 0)
    code, output = json.loads(data)
    return code, output


def test_permission_denied_is_one_clear_sentence(framed_pty):
    _, port = framed_pty
    real = os.path.realpath(port)
    if os.geteuid() == 0:
        os.chmod(real, 0o600)
        code, output = _invoke_as_nobody("status", "--port", port)
    else:
        os.chmod(real, 0o000)
        r = invoke("status", "--port", port)
        code, output = r.exit_code, r.output
    assert code == 2, output
    assert f"permission denied opening serial port {port!r}: add your user to the 'dialout' group" in output


def _start(args: list[str]) -> subprocess.Popen:
    return popen_interruptible(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_arm_sim_serves_a_port_until_ctrl_c(tmp_path):
    link = tmp_path / "sim" / "ttyIBIS"
    process = _start([*RAVENCAM, "arm", "sim", "--link", str(link), "--reboot-delay", "0"])
    try:
        assert process.stdout.readline().strip() == str(link)
        result = invoke("status", "--port", str(link), "--json")
        assert result.exit_code == 0, result.output
        assert json.loads(result.output)["joints"]["bottom_rad"] == 2.97
    finally:
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=10) == 0
    assert not link.exists()


def _logger(port: str, out: Path) -> subprocess.Popen:
    return _start([*RAVENCAM, "arm", "log", "--port", port, "--out", str(out)])


def _lines(path: Path) -> int:
    return path.read_bytes().count(b"\n") if path.exists() else 0


def test_logger_killed_with_sigkill_leaves_a_parseable_log(tmp_path, framed_pty):
    _, port = framed_pty
    out = tmp_path / "arm.jsonl"
    process = _logger(port, out)
    wait_io(lambda: _lines(out) >= 40, timeout_s=20, what="40 logged lines")
    process.kill()  # SIGKILL: no handler runs, nothing is flushed by the logger now
    process.wait(timeout=10)
    records = read_log(out)
    assert len(records) >= 40
    assert all(list(r)[0] == "t_s" for r in records)
    assert {r["kind"] for r in records} >= {"telemetry"}


def test_logger_stops_cleanly_on_ctrl_c(tmp_path, framed_pty):
    _, port = framed_pty
    out = tmp_path / "arm.jsonl"
    process = _logger(port, out)
    wait_io(lambda: _lines(out) >= 10, timeout_s=20, what="10 logged lines")
    process.send_signal(signal.SIGINT)
    assert process.wait(timeout=10) == 0
    stderr = process.stderr.read()
    assert "lines written to" in stderr
    assert len(read_log(out)) == _lines(out)  # every line complete
