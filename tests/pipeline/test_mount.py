"""A rig with a camera mount: the run is scored with the pose triangulation used, live and in replay."""

import json

import numpy as np
import pytest
from support.cameras import SMALL
from typer.testing import CliRunner

from ravencam.cli import app
from ravencam.config import Settings
from ravencam.config.camera import CameraMount
from ravencam.geometry.plane import visible_half_height
from ravencam.pipeline.demo import run_simulated
from ravencam.pipeline.runlog import replay_run

MOUNT = CameraMount(translation_mm=(0.0, 12.0, -20.0), rotation_rad=(0.0, 0.06, 0.0))


class Planes:
    """The centring error the loop itself computed at each step (from the plane it proposed with)."""

    def __init__(self, settings):
        self.settings, self.errors = settings, []

    def on_start(self, info):
        pass

    def on_step(self, step, frame):
        plane = step.analysis.plane
        rules, cam = self.settings.control, self.settings.camera
        hv = float(
            visible_half_height(plane.d_cam_mm, rules.visible_height, rules.half_fov_deg, cam.cy, cam.fy)
        )
        self.errors.append(float(np.hypot(*plane.centroid_uv_mm)) / hv)

    def on_end(self, summary):
        pass


def test_replay_of_a_mounted_rig_gives_the_figures_the_loop_saw(tmp_path):
    settings = Settings(camera=SMALL, mount=MOUNT)
    planes = Planes(settings)
    run = run_simulated(
        "transfer", steps=8, settings=settings, autonomy="shadow", out_dir=tmp_path, observers=[planes]
    )
    lines = [json.loads(x) for x in (tmp_path / "run.jsonl").read_text().splitlines()]
    # the logged pose is the camera's, mount included; the arm's own is logged beside it
    assert lines[0]["pose"] != lines[0]["arm_pose"]
    replayed, bad = replay_run(tmp_path / "run.jsonl")  # no configuration: the log says it all
    assert bad == 0 and replayed == run.metrics
    assert replayed["in_view_share"] == 1.0  # the composed scene, seen from where the camera really is
    assert replayed["centring_error_median"] == pytest.approx(float(np.median(planes.errors)), rel=0.01)
    res = CliRunner().invoke(app, ["replay", str(tmp_path / "run.jsonl"), "--json"])
    assert res.exit_code == 0 and json.loads(res.output)["metrics"] == run.metrics
