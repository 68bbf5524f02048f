"""Issue 13, item 5 (arm parts): ``arm sim --link`` never destroys a file or takes over a live simulator's
link; ``arm log`` appends after a torn line on a fresh one and says when the disk is full."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest
from support.processes import popen_interruptible
from typer.testing import CliRunner

from ravencam.cli import app
from ravencam.errors import ArmLinkError, OutputError
from ravencam.ibis.sim import ArmSimulator, PtyServer
from ravencam.ibis.telemetry_log import TelemetryLog, read_log, read_log_counted

runner = CliRunner()
RAVENCAM = [sys.executable, "-m", "ravencam"]


def test_arm_sim_never_deletes_a_regular_file_at_its_link(tmp_path):
    precious = tmp_path / "run.jsonl"
    precious.write_text("data\n")
    result = runner.invoke(app, ["arm", "sim", "--link", str(precious), "--duration", "0"])
    assert result.exit_code == 2
    assert f"error: {str(precious)!r} exists and is a regular file, not a simulator's link" in result.output
    assert precious.read_text() == "data\n"


def test_a_second_simulator_does_not_take_over_a_live_link_and_the_first_keeps_it(tmp_path):
    link = tmp_path / "ttyIBIS"
    first = PtyServer(ArmSimulator("framed"), link)
    first.start()
    try:
        target = os.readlink(link)
        with pytest.raises(
            ArmLinkError, match=r"is the link of another live simulated arm .*refusing to take"
        ):
            PtyServer(ArmSimulator("framed"), link).start()
        assert os.readlink(link) == target
    finally:
        first.close()
    assert not link.is_symlink()


def test_a_simulator_does_not_delete_a_link_it_no_longer_owns(tmp_path):
    link = tmp_path / "ttyIBIS"
    first = PtyServer(ArmSimulator("framed"), link)
    first.start()
    os.unlink(link)
    os.symlink("/dev/null-other-arm", link)  # someone else's (dangling) link now
    first.close()
    assert os.readlink(link) == "/dev/null-other-arm"
    second = PtyServer(ArmSimulator("framed"), link)  # a dangling link is a dead simulator's: taken
    second.start()
    try:
        assert os.readlink(link).startswith("/dev/pts/")
    finally:
        second.close()


def test_the_arm_sim_process_refuses_another_live_simulators_link(tmp_path):
    link = tmp_path / "ttyIBIS"
    process = popen_interruptible([*RAVENCAM, "arm", "sim", "--link", str(link), "--reboot-delay", "0"],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert process.stdout.readline().strip() == str(link)
        second = subprocess.run([*RAVENCAM, "arm", "sim", "--link", str(link), "--duration", "0"],
                                capture_output=True, text=True, timeout=60)  # fmt: skip
        assert second.returncode == 2
        assert f"is the link of another live simulated arm (→ {os.readlink(link)}, held open by pid {process.pid}" \
            in second.stderr  # fmt: skip
    finally:
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=10) == 0
        process.stdout.close()
        process.stderr.close()
    assert not link.exists()


def test_an_append_after_a_torn_last_line_starts_on_a_fresh_line(tmp_path):
    log = tmp_path / "same.jsonl"
    log.write_text('{"t_s":1,"kind":"telemetry"}\n{"t_s":2,"ki')  # a logger killed mid-line
    with TelemetryLog(log) as telemetry:
        assert telemetry.torn_line_ended
        telemetry.write({"t_s": 3.0, "kind": "link"})
    contents = read_log_counted(log)
    assert [r["t_s"] for r in contents.records] == [1, 3.0]
    assert contents.torn_lines == [2]


def test_the_reader_skips_and_counts_a_torn_line_anywhere(tmp_path):
    log = tmp_path / "arm.jsonl"
    log.write_text('{"t_s":1}\n{"t_s":2,"ki{"t_s":3}\nnot json\n{"t_s":4}\n{"t_s":5')
    contents = read_log_counted(log)
    assert [r["t_s"] for r in contents.records] == [1, 4]
    assert contents.torn_lines == [2, 3, 5]
    assert read_log(log) == contents.records


def test_a_full_disk_stops_the_log_with_one_sentence(tmp_path):
    sim = ArmSimulator("framed", reboot_delay_s=0.0)
    with PtyServer(sim, tmp_path / "ttyIBIS") as server:
        result = runner.invoke(
            app, ["arm", "log", "--port", server.path, "--out", "/dev/full", "--duration", "20"]
        )
    assert result.exit_code == 2
    last = result.output.strip().splitlines()[-1]
    assert last.startswith(
        "error: cannot write the telemetry log '/dev/full': the disk is full; logging stopped"
    )


def test_a_full_disk_is_kept_not_raised_into_the_writer():
    errors: list[OutputError] = []
    telemetry = TelemetryLog("/dev/full", on_error=errors.append)
    telemetry.write({"t_s": 1.0})
    telemetry.write({"t_s": 2.0})  # the log has stopped: nothing more is tried
    telemetry.close()
    assert len(errors) == 1 and "the disk is full" in str(telemetry.error) and telemetry.lines == 0


def test_a_log_through_a_symbolic_link_is_refused(tmp_path):
    target = tmp_path / "elsewhere.jsonl"
    target.write_text("keep\n")
    link = tmp_path / "arm.jsonl"
    link.symlink_to(target)
    with pytest.raises(OutputError, match="symbolic link"):
        TelemetryLog(link)
    assert target.read_text() == "keep\n"
