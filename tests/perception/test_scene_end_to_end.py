"""End to end on rendered stereo pairs: ``ravencam.scene`` writes, perception trains, detects, evaluates."""

from __future__ import annotations

import json

import cv2
import pytest
from perception_shapes import tiny_config
from typer.testing import CliRunner

from ravencam.cli import app
from ravencam.config import StereoCamera
from ravencam.perception.annotations import load_annotations
from ravencam.perception.detector import Detector
from ravencam.perception.train import train
from ravencam.scene.config import SceneConfig
from ravencam.scene.dataset import write_dataset


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """Four rendered pairs at 160 × 90 px (the ZED Mini's intrinsics scaled down)."""
    out = tmp_path_factory.mktemp("synth")
    write_dataset(out, 4, seed=3, config=SceneConfig(camera=StereoCamera().scaled(160, 90)))
    return out


def test_synth_dataset_trains_detects_and_evaluates(rendered, tmp_path):
    coco = load_annotations(rendered)
    via = load_annotations(rendered / "via.json")
    assert coco.format == "coco" and len(coco) == 8 and via.format == "via2" and len(via) == 8
    eyes = {(im.pair_id, im.eye) for im in coco.images}
    assert eyes == {(str(p), e) for p in range(4) for e in ("left", "right")}
    graspers = [i for im in coco.images for i in im.instances if i.label.endswith("grasper")]
    assert graspers and all(g.point is not None for g in graspers)  # the renderer's jaw tips

    result = train(
        tiny_config(epochs=1, steps_per_epoch=1, batch_size=1, min_size=90),
        coco,
        None,
        tmp_path,
        progress=False,
    )
    assert result.steps == 1 and result.best is not None

    pair = coco.images[0], coco.images[1]
    assert (pair[0].eye, pair[1].eye) == ("left", "right")
    det = Detector.from_checkpoint(result.best, score_thresh=0.0, device="cpu")
    dets = det.detect_pair(cv2.imread(str(pair[0].path)), cv2.imread(str(pair[1].path)))
    assert all(d.box[2] <= 160 and d.box[3] <= 90 for d in dets.left + dets.right)

    res = CliRunner().invoke(app, ["evaluate", "perception", str(rendered), "-w", str(result.best), "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.output)
    assert summary["images"] == 8
    assert sum(r["total"] for r in summary["per_class"].values()) == sum(
        len(im.instances) for im in coco.images
    )
