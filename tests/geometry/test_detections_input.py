"""Detections as they come in: a point outside its own box and too many detections are refused."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from ravencam.cli import app
from ravencam.errors import InputError
from ravencam.formats import parse_detections
from ravencam.geometry import Detection

runner = CliRunner()


def test_point_outside_box():
    box = (100.0, 100.0, 200.0, 150.0)
    assert not Detection("left_grasper", 0.9, box, (150.0, 120.0)).point_outside_box()
    assert not Detection("left_grasper", 0.9, box, (201.5, 99.0)).point_outside_box()  # within 2 px: rounding
    assert Detection("left_grasper", 0.9, box, (203.0, 120.0)).point_outside_box()
    assert Detection("left_grasper", 0.9, box, (150.0, 90.0)).point_outside_box()
    assert not Detection("left_grasper", 0.9, box).point_outside_box()


def grasper(x, y, point=None):
    d = {"label": "left_grasper", "score": 0.9, "box": [x - 40, y - 30, x + 40, y + 30]}
    if point is not None:
        d["point"] = list(point)
    return d


def test_a_detections_file_with_a_point_outside_its_box_is_refused():
    # the right eye's point drawn 300 px from its box: triangulated, it would drive the arm
    obj = {"left": [grasper(700, 400, (700, 400))], "right": [grasper(600, 400, (300, 400))]}
    with pytest.raises(InputError) as err:
        parse_detections(obj, "dets.json")
    assert str(err.value) == (
        "dets.json: right[0].point: (300, 400) lies outside its box [560, 370, 640, 430] by more than 2 px; "
        "a reference point is a point of its object"
    )


def write(tmp_path, obj):
    path = tmp_path / "dets.json"
    path.write_text(json.dumps(obj))
    return path


def test_propose_refuses_a_point_outside_its_box_in_one_line(tmp_path):
    path = write(
        tmp_path, {"left": [grasper(700, 400, (700, 400))], "right": [grasper(600, 400, (300, 400))]}
    )
    res = runner.invoke(app, ["propose", "-d", str(path)])
    assert res.exit_code == 2
    assert res.output.strip().splitlines() == [
        f"error: {path}: right[0].point: (300, 400) lies outside its box [560, 370, 640, 430] by more than "
        "2 px; a reference point is a point of its object"
    ]


def crowd_file(tmp_path, n):
    left = [
        {
            "label": "red_block",
            "score": 0.9,
            "box": [400 + k % 40 * 15, 80 + k // 40 * 5, 410 + k % 40 * 15, 84 + k // 40 * 5],
        }
        for k in range(n)
    ]
    right = [dict(d, box=[d["box"][0] - 150, d["box"][1], d["box"][2] - 150, d["box"][3]]) for d in left]
    return write(tmp_path, {"left": left, "right": right})


def test_propose_refuses_more_detections_than_the_cap_in_one_line(tmp_path):
    path = crowd_file(tmp_path, 101)
    res = runner.invoke(app, ["propose", "-d", str(path)])
    assert res.exit_code == 2
    assert res.output.strip().splitlines() == [
        "error: the left eye has 101 detections, more than pairing.max_detections_per_eye = 100 allows "
        "(pairing time grows with their square); raise the setting to pair them"
    ]
    res = runner.invoke(app, ["propose", "-d", str(path), "--set", "pairing.max_detections_per_eye=101"])
    assert res.exit_code == 0, res.output
