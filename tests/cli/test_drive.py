import json
import subprocess
import sys

import pytest
from support.cameras import SMALL_SETS
from support.processes import popen_interruptible
from typer.testing import CliRunner

from ravencam.cli import app
from ravencam.ibis.sim import ArmSimulator, close_url, serve_url

runner = CliRunner()
SETS = [x for s in SMALL_SETS for x in ("--set", s)]


def run(*args):
    return runner.invoke(app, list(args))


def test_demo_runs_writes_and_replays(tmp_path):
    out = tmp_path / "demo"
    res = run(
        "demo", "--steps", "12", "--out", str(out), "--json", "--perception", "truth", "--lockstep", *SETS
    )
    assert res.exit_code == 0, res.output
    payload = json.loads(res.output[res.output.index("{") :])
    metrics = payload["metrics"]
    assert metrics["steps"] == 12 and metrics["positions_from"] == "truth" and payload["mode"] == "lockstep"
    assert (out / "run.jsonl").is_file() and (out / "run.avi").stat().st_size > 0
    assert (out / "step_0000.png").is_file()
    lines = (out / "run.jsonl").read_text().splitlines()
    assert len(lines) == 12 and list(json.loads(lines[0]))[0] == "t_s"
    again = run("replay", str(out / "run.jsonl"), "--json", *SETS)
    assert again.exit_code == 0
    assert json.loads(again.output)["metrics"] == metrics  # replay re-scores the run exactly
    text = run("replay", str(out / "run.jsonl"), *SETS)
    assert "frames with every object in view" in text.output and "latency total" in text.output


def test_replay_survives_a_cut_last_line(tmp_path):
    out = tmp_path / "demo"
    assert run("demo", "--steps", "10", "--out", str(out), "--perception", "truth", *SETS).exit_code == 0
    log = out / "run.jsonl"
    log.write_text(log.read_text()[:-40])  # as if killed mid-write
    res = run("replay", str(log), "--json", *SETS)
    assert (
        res.exit_code == 0 and json.loads(res.output[: res.output.rindex("}") + 1])["unreadable_lines"] == 1
    )


def test_replay_errors(tmp_path):
    res = run("replay", str(tmp_path / "none.jsonl"))
    assert res.exit_code == 2 and "none.jsonl: run log not found" in res.output
    (tmp_path / "other.jsonl").write_text('{"t_s": 1.0, "kind": "telemetry"}\n')
    res = run("replay", str(tmp_path / "other.jsonl"))
    assert res.exit_code == 2 and "no step records" in res.output


@pytest.mark.parametrize(
    "args, message",
    [
        (
            ["--port", "x", "--camera", "video:a.avi", "--perception", "truth"],
            "only --camera sim has (got 'video:a.avi')",
        ),
        (
            ["--port", "x", "--camera", "sim", "--weights", "w.pt", "--perception", "truth"],
            "give either --weights W or --perception truth, not both",
        ),
        (["--port", "x", "--camera", "sim", "--weights", "nope.pt"], "nope.pt: weights file not found"),
        (["--port", "/dev/ttyNOPE", "--camera", "sim", "--perception", "truth"], "/dev/ttyNOPE"),
        (["--port", "ibissim://nobody", "--camera", "sim", "--perception", "truth"], "nobody"),
    ],
)
def test_drive_bad_input_one_sentence_exit_2(args, message):
    res = run("drive", *args)
    assert res.exit_code == 2, res.output
    assert message in res.output and "Traceback" not in res.output


def test_demo_bad_input():
    res = run("demo", "--scenario", "juggling")
    assert res.exit_code == 2 and "expected one of displaced, transfer, leaving, one_grasper" in res.output
    res = run("demo", "--perception", "truth", "--weights", "w.pt")
    assert res.exit_code == 2 and "give either --weights W or --perception truth, not both" in res.output
    res = run("demo", "--weights", "nope.pt")
    assert res.exit_code == 2 and "nope.pt: weights file not found" in res.output


@pytest.fixture(autouse=True)
def _close_simulated_arms():
    """The suite's guard (tests/conftest.py) fails a test that leaves an ibissim:// arm registered."""
    yield
    for name in ("drive-cli-shadow", "drive-cli-video", "drive-cli-ckpt"):
        close_url(f"ibissim://{name}")


def test_drive_shadow_on_the_simulated_arm_records_and_never_moves(tmp_path):
    sim = ArmSimulator("framed", reboot_delay_s=0.0)
    for letter in "I" * 20:
        sim.move(letter)
    url = serve_url(sim, "drive-cli-shadow")
    res = run(
        "drive",
        "--port",
        url,
        "--camera",
        "sim",
        "--perception",
        "truth",
        "--steps",
        "6",
        "--record",
        str(tmp_path / "rec"),
        "--annotate-every",
        "3",
        "--scenario",
        "displaced",
        *SETS,
    )
    assert res.exit_code == 0, res.output
    assert "commands sent                     0" in res.output
    assert sim.executed == list("I" * 20)
    assert len((tmp_path / "rec" / "run.jsonl").read_text().splitlines()) == 6
    assert sorted(p.name for p in (tmp_path / "rec").glob("*.jpg")) == ["step_00000.jpg", "step_00003.jpg"]


def _video(path, width, height, frames=3):
    import cv2
    import numpy as np

    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (2 * width, height))
    for _ in range(frames):
        writer.write(np.zeros((height, 2 * width, 3), np.uint8))
    writer.release()
    return path


def test_drive_with_a_model_on_a_video_and_frames_of_the_wrong_size(tmp_path, tiny_checkpoint):
    sim = ArmSimulator("framed", reboot_delay_s=0.0)
    url = serve_url(sim, "drive-cli-video")
    good = _video(tmp_path / "good.avi", 320, 180)
    res = run("drive", "--port", url, "--camera", f"video:{good}", "--weights", str(tiny_checkpoint), *SETS)
    assert res.exit_code == 0, res.output
    assert "steps                             3" in res.output  # the video's three frames, then its end
    bad = _video(tmp_path / "bad.avi", 200, 100)
    res = run("drive", "--port", url, "--camera", f"video:{bad}", "--weights", str(tiny_checkpoint), *SETS)
    assert res.exit_code == 2 and "Traceback" not in res.output
    assert "is a video of 400×100 px frames" in res.output and "two 320×180 eyes" in res.output


def test_drive_refuses_weights_that_are_no_checkpoint(tmp_path):
    weights = tmp_path / "w.pt"
    weights.write_bytes(b"not a checkpoint")
    url = serve_url(ArmSimulator("framed", reboot_delay_s=0.0), "drive-cli-ckpt")
    res = run(
        "drive",
        "--port",
        url,
        "--camera",
        f"video:{_video(tmp_path / 'v.avi', 320, 180)}",
        "--weights",
        str(weights),
        *SETS,
    )
    assert res.exit_code == 2 and "Traceback" not in res.output and "w.pt" in res.output


def test_drive_real_subprocess_help_is_fast_and_lists_commands():
    proc = subprocess.run([sys.executable, "-m", "ravencam", "--help"], capture_output=True, text=True)
    assert proc.returncode == 0
    for name in ("propose", "drive", "demo", "replay", "arm", "synth", "train", "evaluate", "config"):
        assert name in proc.stdout


def test_ctrl_c_holds_the_arm_closes_the_port_and_leaves_a_readable_log(tmp_path):
    import signal
    import time

    from ravencam.ibis.sim import PtyServer

    sim = ArmSimulator("framed", reboot_delay_s=0.0)
    for letter in "I" * 20:
        sim.move(letter)
    rec = tmp_path / "rec"
    with PtyServer(sim, tmp_path / "ibis") as server:
        proc = popen_interruptible(
            [
                sys.executable,
                "-m",
                "ravencam",
                "drive",
                "--port",
                server.path,
                "--camera",
                "sim",
                "--perception",
                "truth",
                "--autonomy",
                "on",
                "--record",
                str(rec),
                "--scenario",
                "displaced",
                *SETS,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        log = rec / "run.jsonl"
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:  # wait for the run to be under way
            if log.is_file() and len(log.read_text().splitlines()) >= 5:
                break
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "interrupted: the arm holds and the port is closed" in err and "Traceback" not in err
    assert "frames with every object in view" in out
    records = [json.loads(line) for line in log.read_text().splitlines()]
    assert len(records) >= 5 and all("t_s" in r for r in records)


def test_demo_on_a_model_reports_its_accuracy_on_the_frames(tmp_path, tiny_checkpoint):
    res = run(
        "demo",
        "--steps",
        "10",
        "--out",
        str(tmp_path / "d"),
        "--weights",
        str(tiny_checkpoint),
        "--lockstep",
        *SETS,
    )
    assert res.exit_code == 0, res.output
    assert "perception: model tiny.pt" in res.output
    assert "policy.stale_after_s is 3.0 s instead of 0.5 s" in res.output  # the scene waits for the model
    assert "lockstep (the scene waits for perception)" in res.output
    for row in (
        "perception accuracy (paper's)",
        "centre RMS error (px)",
        "grasper tip error (px)",
        "class confusion in a group",
        "frames with every object in view",
    ):
        assert row in res.output
    res = run(
        "demo",
        "--steps",
        "10",
        "--out",
        str(tmp_path / "j"),
        "--weights",
        str(tiny_checkpoint),
        "--json",
        "--lockstep",
        *SETS,
    )
    payload = json.loads(res.output[res.output.index("{") :])
    assert payload["perception"]["images"] == 20  # both eyes of 10 frames
    own = run(
        "demo",
        "--steps",
        "10",
        "--out",
        str(tmp_path / "o"),
        "--weights",
        str(tiny_checkpoint),
        "--set",
        "policy.stale_after_s=1.5",
        "--lockstep",
        *SETS,
    )
    assert own.exit_code == 0 and "policy.stale_after_s is" not in own.output  # the user's value stands
    assert set(payload["perception"]["group_confusion"]) == {"grasper", "block"}
    truth = run(
        "demo", "--steps", "10", "--out", str(tmp_path / "t"), "--perception", "truth", "--json", *SETS
    )
    assert json.loads(truth.output[truth.output.index("{") :])["perception"] is None


def test_demo_latency_faithful_short_form(tmp_path, tiny_checkpoint):
    """The default demo: the scene runs on the clock while the model detects in a process of its own; the
    figures say which mode made them, how often it decided and detected, and how old detections were."""
    res = run("demo", "--steps", "15", "--out", str(tmp_path / "d"), "--weights", str(tiny_checkpoint), *SETS)
    assert res.exit_code == 0, res.output
    assert "mode latency-faithful" in res.output and "policy.stale_after_s is" not in res.output
    for row in (
        "latency-faithful (the scene runs on the clock while perception works)",
        "decisions",
        "detections",
        "frames skipped while the detector worked",
        "objects detected per eye",
        "detection age behind objects",
        "held for staleness",
    ):
        assert row in res.output
    res = run(
        "demo",
        "--steps",
        "15",
        "--out",
        str(tmp_path / "j"),
        "--weights",
        str(tiny_checkpoint),
        "--json",
        *SETS,
        "--set",
        "perception.worker=thread",  # the JSON's figures alike, without a second process to start
    )
    payload = json.loads(res.output[res.output.index("{") :])
    timing = payload["timing"]
    assert payload["mode"] == timing["mode"] == "latency-faithful"
    assert timing["steps"] == payload["metrics"]["steps"] >= 1
    assert timing["detections"] + timing["dropped_frames"] <= timing["steps"]  # nothing queued
