"""3-D error of stereo detections against the renderer's truth (pure: no model)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from support.cameras import SMALL

from ravencam.config import Settings
from ravencam.geometry.detections import StereoDetections
from ravencam.perception.stereo import stereo_errors
from ravencam.scene import SceneConfig, truth_detections
from ravencam.scene.dataset import read_truth, write_dataset


@pytest.fixture(scope="module")
def entries(tmp_path_factory):
    out = write_dataset(tmp_path_factory.mktemp("synth") / "d", 6, seed=4, config=SceneConfig(camera=SMALL))
    return read_truth(out / "truth.jsonl")


def test_exact_points_triangulate_to_the_truth(entries):
    report = stereo_errors(entries, [truth_detections(e) for e in entries])
    s = report.summary()
    assert report.expected > 10 and s["found"] > 0.8
    assert s["error_mm"]["median"] < 1e-6 and s["error_mm"]["p90"] < 1e-6


def test_box_centres_of_blocks_leave_a_small_floor(entries):
    s = stereo_errors(entries, [truth_detections(e, block_points=False) for e in entries]).summary()
    blocks = [v for k, v in s["per_class"].items() if k.endswith("_block")]
    graspers = [v for k, v in s["per_class"].items() if k.endswith("_grasper")]
    assert blocks and all(0 < b["median"] < 15 for b in blocks)
    assert graspers and all(g["median"] < 1e-6 for g in graspers)


def test_a_one_pixel_disparity_error_moves_the_point_by_the_expected_depth(entries):
    # d = f·S / disparity (eq. 1): one pixel more disparity brings a point nearer by about d² / (f·S)
    shifted = []
    for e in entries:
        dets = truth_detections(e)
        left = tuple(
            replace(
                d,
                box=(d.box[0] + 1, d.box[1], d.box[2] + 1, d.box[3]),
                point=None if d.point is None else (d.point[0] + 1.0, d.point[1]),
            )
            for d in dets.left
        )
        shifted.append(StereoDetections(left, dets.right))
    report = stereo_errors(entries, shifted, match_mm=60.0)
    depth_change = np.square(report.depth_mm) / (SMALL.fx * SMALL.baseline_mm)
    ratio = np.asarray(report.error_mm) / depth_change
    # the depth change, plus the sideways move of the point along the ray (off-axis objects)
    assert len(ratio) > 10 and np.all(ratio > 0.95) and np.all(ratio < 1.6)


def test_no_detections_find_nothing_and_lengths_must_agree(entries):
    empty = [StereoDetections((), ())] * len(entries)
    s = stereo_errors(entries, empty).summary()
    assert s["found"] == 0 and s["error_mm"]["median"] is None
    with pytest.raises(ValueError, match="6 truth entries but 5 detection pairs"):
        stereo_errors(entries, empty[:5])


def _lowered_right_eye(entries, dy_px=3.0):
    """Exact points, the right eye's rows lowered by ``dy_px``: the configured row then matters."""
    out = []
    for e in entries:
        dets = truth_detections(e)
        right = tuple(
            replace(
                d,
                box=(d.box[0], d.box[1] + dy_px, d.box[2], d.box[3] + dy_px),
                point=None if d.point is None else (d.point[0], d.point[1] + dy_px),
            )
            for d in dets.right
        )
        out.append(StereoDetections(dets.left, right))
    return out


def test_the_3d_error_goes_through_the_pipelines_path_with_its_row_setting(entries):
    dets = _lowered_right_eye(entries)
    errors = {}
    for row in ("mean", "right"):
        settings = Settings(camera=SMALL).model_copy(
            update={"triangulation": Settings().triangulation.model_copy(update={"row": row})}
        )
        errors[row] = stereo_errors(entries, dets, settings, match_mm=60.0).error_mm
    assert len(errors["mean"]) == len(errors["right"]) > 10
    assert not np.allclose(errors["mean"], errors["right"])  # `triangulation.row` reaches the evaluation


def test_a_mount_setting_is_not_applied_to_the_truths_camera_pose(entries):
    from ravencam.config.camera import CameraMount

    mounted = Settings(camera=SMALL, mount=CameraMount(translation_mm=(0.0, 10.0, -20.0)))
    exact = [truth_detections(e) for e in entries]
    assert stereo_errors(entries, exact, mounted).summary()["error_mm"]["p90"] < 1e-6
