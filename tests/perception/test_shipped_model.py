"""The model that ships in the package: it loads safely, knows its classes, and sees a rendered pair."""

from __future__ import annotations

from collections import Counter

import pytest
import torch

from ravencam.config import DEFAULT_CLASSES
from ravencam.perception.checkpoint import load_checkpoint
from ravencam.perception.default_model import default_model_path
from ravencam.scene import SceneConfig, truth_detections
from ravencam.scene.dataset import render_pair
from ravencam.scene.render import Renderer
from ravencam.scene.truth import pair_truth


@pytest.fixture(scope="module")
def detector():
    from ravencam.perception.detector import Detector

    return Detector.from_checkpoint(default_model_path())


def test_the_file_is_small_half_precision_and_weights_only():
    path = default_model_path()
    assert path.stat().st_size <= 25 * 1024 * 1024
    ckpt = load_checkpoint(path)  # torch.load(weights_only=True)
    assert ckpt["arch"] == "mobilenet_v3_fpn"
    assert [c["id"] for c in ckpt["classes"]] == list(DEFAULT_CLASSES.ids)
    floats = [v for v in ckpt["model"].values() if v.is_floating_point()]
    assert floats and all(v.dtype == torch.float16 for v in floats)
    assert "optimizer" not in ckpt["train"]
    assert ckpt["train"]["provenance"]["model_card"] == "docs/model-card.md"


def test_it_finds_the_objects_of_a_rendered_pair(detector):
    config = SceneConfig()
    scene, render = render_pair(Renderer(config.camera), config, seed=2024, pair_id=0)
    truth = truth_detections(pair_truth(scene, render), min_visible_px=400)  # clearly visible ones
    found = detector.detect([render.left.image, render.right.image])
    for eye, dets in zip((truth.left, truth.right), found):
        want = Counter(d.label for d in eye)
        got = Counter(d.label for d in dets)
        assert sum(want.values()) >= 3
        # every clearly visible object is found with its class, give or take one per eye
        assert sum((want - got).values()) <= 1, (want, got)
        assert sum((got - want).values()) <= 1, (want, got)
