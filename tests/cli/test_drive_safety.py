"""`drive` keeps recorded data safe and tells the truth about the arm (issue 13, items 5, 7 and 8)."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from support.cameras import SMALL_SETS
from support.processes import popen_interruptible
from typer.testing import CliRunner

from ravencam.cli import app
from ravencam.ibis.sim import ArmSimulator, close_url, serve_url

runner = CliRunner()
SETS = [x for s in SMALL_SETS for x in ("--set", s)]


def drive(url, record, *extra):
    return runner.invoke(
        app,
        [
            "drive",
            "--port",
            url,
            "--camera",
            "sim",
            "--perception",
            "truth",
            "--steps",
            "3",
            "--record",
            str(record),
            "--scenario",
            "displaced",
            *SETS,
            *extra,
        ],
    )


@pytest.fixture
def url(request):
    sim = ArmSimulator("framed", reboot_delay_s=0.0)
    for letter in "I" * 20:
        sim.move(letter)
    url = serve_url(sim, f"safety-{request.node.name}")
    yield url
    close_url(url)  # the suite's guard (tests/conftest.py) fails a test that leaves it registered


def test_an_existing_run_log_is_kept_unless_overwrite(url, tmp_path):
    rec = tmp_path / "rec"
    assert drive(url, rec).exit_code == 0
    first = (rec / "run.jsonl").read_text()
    res = drive(url, rec)
    assert res.exit_code == 2 and "Traceback" not in res.output
    assert f"the run log '{rec / 'run.jsonl'}' exists already; pass --overwrite to replace it" in res.output
    assert (rec / "run.jsonl").read_text() == first
    res = drive(url, rec, "--overwrite")
    assert res.exit_code == 0 and len((rec / "run.jsonl").read_text().splitlines()) == 3


def test_a_symlink_in_place_of_the_log_is_never_followed(url, tmp_path):
    rec = tmp_path / "rec"
    rec.mkdir()
    precious = tmp_path / "precious.txt"
    precious.write_text("keep me\n")
    (rec / "run.jsonl").symlink_to(precious)
    for extra in ((), ("--overwrite",)):
        res = drive(url, rec, *extra)
        assert res.exit_code == 2 and "it is a symbolic link, and outputs never follow links" in res.output
    assert precious.read_text() == "keep me\n"


@pytest.mark.parametrize("where", ["long", "proc"])
def test_a_record_folder_that_cannot_be_made_is_one_sentence(url, tmp_path, where):
    rec = tmp_path / ("x" * 300) if where == "long" else "/proc/x"
    res = drive(url, rec)
    assert res.exit_code == 2 and "Traceback" not in res.output and "Errno" not in res.output
    assert (
        res.output.startswith("error: cannot write the record folder") and len(res.output.splitlines()) == 1
    )
    if where == "long":
        assert "more than the 255 the file system allows" in res.output


def test_a_full_disk_stops_recording_holds_the_arm_and_says_so(url, tmp_path):
    rec = tmp_path / "rec"
    rec.mkdir()
    try:
        os.mknod(rec / "run.jsonl", 0o666 | 0o020000, os.makedev(1, 7))  # /dev/full: every write ENOSPC
    except PermissionError:
        pytest.skip("creating a device node needs root")
    res = drive(url, rec)
    assert res.exit_code == 1 and "Traceback" not in res.output
    assert (
        f"cannot write the run log '{rec / 'run.jsonl'}': the disk is full; recording stopped and the arm "
        "holds" in res.output
    )
    assert "frames with every object in view" in res.output  # the summary of the run so far


def _start_sim(tmp_path):
    link = tmp_path / "arm.tty"
    proc = popen_interruptible(  # ended by SIGINT below, even where the test runner ignores it
        [sys.executable, "-m", "ravencam", "arm", "sim", "--link", str(link), "--reboot-delay", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline().strip() == str(link)  # the port is there
    return proc, link


def _drive_process(link, rec, *extra):
    return popen_interruptible(
        [
            sys.executable,
            "-m",
            "ravencam",
            "drive",
            "--port",
            str(link),
            "--camera",
            "sim",
            "--perception",
            "truth",
            "--record",
            str(rec),
            "--scenario",
            "displaced",
            *SETS,
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for_lines(proc, log, n):
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:  # polls the child's output, not the clock
        if log.is_file() and len(log.read_text().splitlines()) >= n:
            return
        time.sleep(0.05)
    raise AssertionError(f"{log} never reached {n} lines")


def test_sigterm_holds_the_arm_and_prints_the_summary_as_ctrl_c_does(tmp_path):
    sim, link = _start_sim(tmp_path)
    try:
        rec = tmp_path / "rec"
        proc = _drive_process(link, rec)
        _wait_for_lines(proc, rec / "run.jsonl", 5)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        sim.send_signal(signal.SIGINT)
        sim.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert "interrupted: the arm holds and the port is closed" in err and "Traceback" not in err
    assert "frames with every object in view" in out and "arm link" in out


def test_an_arm_that_stays_silent_makes_drive_fail_and_say_so(tmp_path):
    sim, link = _start_sim(tmp_path)
    try:
        rec = tmp_path / "rec"
        # silent limit 4 × 0.05 s; 80 frames take far longer than that after the pause
        proc = _drive_process(
            link, rec, "--steps", "80", "--autonomy", "on", "--set", "arm.stale_after_s=0.05"
        )
        _wait_for_lines(proc, rec / "run.jsonl", 3)
        sim.send_signal(signal.SIGSTOP)  # the simulator freezes: its port stays open, nothing comes
        out, err = proc.communicate(timeout=120)
    finally:
        sim.send_signal(signal.SIGCONT)
        sim.send_signal(signal.SIGINT)
        sim.communicate(timeout=10)
    assert proc.returncode == 1, err
    assert "error: the arm stayed silent for" in err and "limit 0.2 s" in err and "Traceback" not in err
    assert "(SILENT past the limit)" in out
    lines = [json.loads(x) for x in (rec / "run.jsonl").read_text().splitlines()]
    assert len(lines) == 80 and all(x["sent"] == "" for x in lines[-20:])  # nothing moved on the stale state


def test_drive_takes_the_port_from_arm_port_when_no_port_is_given(url, tmp_path):
    res = runner.invoke(
        app,
        [
            "drive",
            "--camera",
            "sim",
            "--perception",
            "truth",
            "--steps",
            "2",
            "--scenario",
            "displaced",
            "--set",
            f"arm.port={url}",
            *SETS,
        ],
    )
    assert res.exit_code == 0, res.output
    assert "steps                             2" in res.output
    res = runner.invoke(app, ["drive", "--camera", "sim", "--perception", "truth", *SETS])
    assert res.exit_code == 2
    assert "give the arm's serial port: --port PATH, or set arm.port in the configuration" in res.output
