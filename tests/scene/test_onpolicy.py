"""On-policy scenes (issue 14): ``ravencam synth OUT --poses RUN.jsonl`` renders fresh scenes from the camera
poses of closed-loop runs."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from ravencam.cli import app
from ravencam.config import StereoCamera
from ravencam.errors import SceneError
from ravencam.geometry.pose import CameraPose
from ravencam.scene.config import SceneConfig
from ravencam.scene.dataset import read_truth, write_dataset
from ravencam.scene.onpolicy import read_run_poses, run_poses, view_of_pose
from ravencam.scene.randomise import random_scene

SMALL = SceneConfig(camera=StereoCamera().scaled(160, 90))


def _pose_json(pose: CameraPose) -> dict:
    return pose.to_json()


@pytest.fixture(scope="module")
def demo_log(tmp_path_factory):
    """A real run log: 12 steps of the transfer demo on the renderer's truth (simulated arm on a pty)."""
    out = tmp_path_factory.mktemp("demo")
    args = ["demo", "--perception", "truth", "--steps", "12", "--out", str(out), "--json"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    return out / "run.jsonl"


def test_a_pair_from_a_recorded_pose_has_that_pose_in_its_truth(demo_log, tmp_path):
    res = CliRunner().invoke(app, ["synth", str(tmp_path / "on"), "--poses", str(demo_log), "--pairs", "3",
                                   "--no-progress", "-c", str(_small_config(tmp_path))])
    assert res.exit_code == 0, res.output
    assert "from 12 recorded poses" in res.output
    recorded = run_poses(demo_log, scenario="transfer", seed=0, displaced=True)
    by_line = {r.line: r for r in recorded}
    for entry in read_truth(tmp_path / "on" / "truth.jsonl"):
        rec = entry["recorded_pose"]
        assert rec["source"] == str(demo_log)
        want = by_line[rec["line"]].scene_pose  # the run's arm-frame pose mapped into the scene's frame
        np.testing.assert_allclose(entry["pose"]["position_mm"], want.position_mm, atol=1e-9)
        np.testing.assert_allclose(entry["pose"]["optical_axis"], want.optical_axis, atol=1e-9)
        line = json.loads(demo_log.read_text().split("\n")[rec["line"] - 1])
        np.testing.assert_allclose(rec["pose_arm"]["position_mm"], line["pose"]["position_mm"])
    # fresh scene content: the objects in view of the recorded pose, not the run's scene
    entries = read_truth(tmp_path / "on" / "truth.jsonl")
    assert all(any(o["left"]["visible_px"] > 0 for o in e["objects"]) for e in entries)


def _small_config(tmp_path):
    path = tmp_path / "small.toml"  # the default camera at 320 × 180 px: the same views, fewer pixels
    path.write_text("[camera]\nwidth = 320\nheight = 180\nfx = 175.0\nfy = 175.0\ncx = 160.0\ncy = 90.0\n")
    return path


def test_scene_frame_poses_need_no_world_and_resume_checks_the_poses(tmp_path):
    pose = CameraPose(np.array([150.0, 100.0, 0.0]), np.array([1.0, -1.2, 0.1]))
    log = tmp_path / "poses.jsonl"
    log.write_text("\n".join(json.dumps({"pose": p}) for p in (None, _pose_json(pose))) + "\n")
    recorded = run_poses(log, scenario=None)
    assert len(recorded) == 1 and recorded[0].line == 2
    write_dataset(tmp_path / "d", 1, seed=4, config=SMALL, poses=recorded)
    entry = read_truth(tmp_path / "d" / "truth.jsonl")[0]
    np.testing.assert_allclose(entry["pose"]["position_mm"], pose.position_mm)
    other = tmp_path / "other.jsonl"
    other.write_text(json.dumps({"pose": _pose_json(pose)}) + "\n")
    with pytest.raises(SceneError, match="other recorded poses"):
        write_dataset(tmp_path / "d", 2, seed=4, config=SMALL, poses=run_poses(other, scenario=None))


@pytest.mark.parametrize(
    "text, message",
    [
        ('{"pose": null}\n{"pose": {"position_mm": [1, 2', "line 2 is not valid JSON"),  # truncated
        ('{"pose": null}\n[1, 2]\n', "line 2 is a JSON list, expected an object"),
        ('{"index": 0}\n', "line 1 has no 'pose'"),
        ('{"pose": {"position_mm": [1, 2, 3]}}\n', "line 1: 'pose' has no 'optical_axis'"),
        (
            '{"pose": {"position_mm": [1, 2], "optical_axis": [1, 0, 0]}}\n',
            "line 1: 'pose' is not a camera pose",
        ),
        ('{"pose": null}\n', "has no line with a camera pose"),
    ],
)
def test_bad_or_truncated_run_logs_name_the_file_and_line(tmp_path, text, message):
    log = tmp_path / "run.jsonl"
    log.write_text(text, encoding="utf-8")
    with pytest.raises(SceneError, match=message) as err:
        read_run_poses(log)
    assert str(log) in str(err.value) and "\n" not in str(err.value)
    args = ["synth", str(tmp_path / "out"), "--poses", str(log), "--run-scenario", "none"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2 and res.output.count("\n") == 1 and message.split("'")[0] in res.output


def test_missing_run_log_and_unknown_scenario(tmp_path):
    res = CliRunner().invoke(app, ["synth", str(tmp_path / "out"), "--poses", str(tmp_path / "nope.jsonl")])
    assert res.exit_code == 2 and "cannot read run log" in res.output and "nope.jsonl" in res.output
    log = tmp_path / "run.jsonl"
    log.write_text(json.dumps({"pose": _pose_json(CameraPose(np.zeros(3), np.array([1.0, -1, 0])))}) + "\n")
    with pytest.raises(SceneError, match="run scenario 'nowhere'"):
        run_poses(log, scenario="nowhere")


def test_view_of_pose_inverts_the_randomiser_s_draw():
    cfg = SceneConfig(distance_mm=(250.0, 250.0), elevation_deg=(50.0, 50.0), azimuth_deg=(10.0, 10.0),
                      roll_deg=(5.0, 5.0), target_spread_mm=0.0)
    _, pose = random_scene(cfg, 3)
    view = view_of_pose(pose)
    assert view["distance_mm"] == pytest.approx(250.0)
    assert view["elevation_deg"] == pytest.approx(50.0)
    assert view["azimuth_deg"] == pytest.approx(10.0)
    assert abs(view["roll_deg"]) == pytest.approx(5.0)
    assert view["target_offset_mm"] == pytest.approx(0.0, abs=1e-6)


def test_default_scenes_draw_no_roll():
    _, pose = random_scene(SceneConfig(), 7)
    assert abs(pose.basis[0][1]) < 1e-12  # h stays horizontal
