"""int8 inference: ranges recorded, kept in a file, read back, and a quantized network that detects as
the float one does."""

from __future__ import annotations

import json
import shutil
from collections import Counter

import numpy as np
import pytest
import torch

from ravencam.errors import CheckpointError, ConfigError
from ravencam.perception.int8 import (
    Int8Ranges,
    calibrate_ranges,
    int8_available,
    quantize_detector,
    ranges_for_weights,
    ranges_path_beside,
)
from ravencam.perception.weights import file_sha256

pytestmark = pytest.mark.skipif(not int8_available(), reason="this torch has no x86 quantization engine")


def _iou(a, b) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


@pytest.fixture(scope="module")
def rendered_pair():
    from ravencam.scene import SceneConfig
    from ravencam.scene.dataset import render_pair
    from ravencam.scene.render import Renderer

    config = SceneConfig()
    _, render = render_pair(Renderer(config.camera), config, seed=2024, pair_id=0)
    return render.left.image, render.right.image


@pytest.fixture(scope="module")
def shipped():
    """The shipped model in float32 and in int8 from the ranges beside it."""
    from ravencam.perception.default_model import default_model_path
    from ravencam.perception.detector import Detector

    weights = default_model_path()
    ranges = Int8Ranges.load(ranges_path_beside(weights))
    assert ranges.weights_sha256 == file_sha256(weights), (
        "record them again: python recipes/model/int8_ranges.py"
    )
    q = Detector.from_checkpoint(weights, proposals=100)
    q.quantize(ranges, source="the shipped ranges")
    return Detector.from_checkpoint(weights, proposals=100), q


def test_the_shipped_model_in_int8_finds_what_it_finds_in_float32(shipped, rendered_pair):
    """The ranges beside the shipped model were recorded for its file, and its int8 network finds the
    same objects with the same classes (one doubtful detection aside), each box overlapping its float
    one by IoU > 0.8 (a thin grasper's box moves by a few pixels)."""
    fp32, q = shipped
    assert (q.precision, fp32.precision) == ("int8", "float32")
    for want, got in zip(fp32.detect(list(rendered_pair)), q.detect(list(rendered_pair))):
        assert len(want) >= 2
        want_labels, got_labels = Counter(d.label for d in want), Counter(d.label for d in got)
        # the same objects, give or take one doubtful detection in an eye
        assert sum((want_labels - got_labels).values()) + sum((got_labels - want_labels).values()) <= 1
        for d in got:
            best = max((_iou(d.box, w.box) for w in want if w.label == d.label), default=0.0)
            assert best > 0.8, (d.label, best)


def test_the_int8_roi_heads_give_each_detection_its_own_mask_tip_and_box(shipped, rendered_pair):
    """Each RoI of a batch gets from the int8 heads what it gets alone, the same on every call. torch's
    quantized transposed convolution did not (up to 44 in logits off for batches of two or more, and not
    the same twice), so the mask predictor stays float32: the matcher compares each detection's mask."""
    _, q = shipped
    x = q._batch([rendered_pair[0]], False).tensors
    boxes = [torch.tensor([[10.0, 10.0, 60.0, 60.0], [200.0, 100.0, 300.0, 180.0], [20.0, 5.0, 90.0, 70.0]])]
    heads = q.model.roi_heads
    size = [tuple(x.shape[-2:])]
    branches = {
        "mask": (heads.mask_roi_pool, lambda p: heads.mask_predictor(heads.mask_head(p))),
        "tip": (heads.keypoint_roi_pool, lambda p: heads.keypoint_predictor(heads.keypoint_head(p))),
        "box": (heads.box_roi_pool, lambda p: torch.cat(heads.box_predictor(heads.box_head(p)), 1)),
    }
    with torch.inference_mode():
        features = q.model.backbone(x)
        for name, (pool, branch) in branches.items():
            pooled = pool(features, boxes, size)
            batch = [branch(pooled) for _ in range(3)]
            alone = torch.cat([branch(pooled[i : i + 1]) for i in range(len(pooled))])
            assert all(torch.equal(batch[0], b) for b in batch[1:]), name
            assert float((batch[0] - alone).abs().max()) < 1e-4, name


def test_a_frame_without_objects_gives_no_detections_in_int8(shipped):
    """torch's quantized RoI heads crash the process on an empty batch; a frame with nothing in it
    (the loop's grey warm-up frames) takes their float form."""
    _, q = shipped
    grey = np.full((720, 1280, 3), 128, np.uint8)
    assert q.detect([grey]) == [()]


def _tiny(tiny_run):
    from ravencam.perception.detector import Detector

    return Detector.from_checkpoint(tiny_run.out / "best.pt", score_thresh=0.0, device="cpu")


def _images(tiny_run, n=2):
    import cv2

    folder = tiny_run.train_file.parent / "images"
    return [cv2.cvtColor(cv2.imread(str(p)), cv2.COLOR_BGR2RGB) for p in sorted(folder.glob("*.png"))[:n]]


def _pooled(detector, images):
    """Two boxes of a real image pooled from the backbone's features, as the mask head takes them."""
    x = detector._batch(images[:1], False).tensors
    boxes = [torch.tensor([[10.0, 10.0, 60.0, 60.0], [20.0, 5.0, 90.0, 70.0]])]
    with torch.inference_mode():
        features = detector.model.backbone(x)
        return detector.model.roi_heads.mask_roi_pool(features, boxes, [tuple(x.shape[-2:])])


def test_calibration_records_every_activation_leaves_the_network_float_and_the_file_reads_back(
    tiny_run, tmp_path
):
    detector = _tiny(tiny_run)
    images = _images(tiny_run)
    pooled = _pooled(detector, images)
    heads = detector.model.roi_heads
    with torch.inference_mode():
        before = heads.mask_head(pooled)
    ranges = calibrate_ranges(detector, images, weights_sha256="ab" * 32)
    assert ranges.images == 2 and {"roi_heads.box_head", "roi_heads.mask_head"} <= set(ranges.parts)
    assert all(lo <= hi for obs in ranges.parts.values() for lo, hi in obs.values())
    assert all(len(obs) >= 2 for obs in ranges.parts.values())  # the input and each layer's output
    with torch.inference_mode():
        after = heads.mask_head(pooled)
    assert type(heads.mask_head).__name__ == "MaskRCNNHeads" and torch.equal(before, after)

    back = Int8Ranges.load(ranges.save(tmp_path / "r.int8.json"))
    assert back.parts == ranges.parts and back.weights_sha256 == ranges.weights_sha256

    quantize_detector(detector, back)
    with torch.inference_mode():
        quantized = heads.mask_head(pooled)
        empty = heads.mask_head(pooled[:0])
    # int8 features: the float ones up to the quantization steps
    err = float((quantized - before).norm() / before.norm())
    assert err < 0.25, err
    assert empty.shape == (0, *before.shape[1:])  # a frame without detections


def test_calibration_records_what_the_detector_s_thresholds_would_drop(tiny_run):
    detector = _tiny(tiny_run)
    detector.score_thresh = 1.0  # the box head keeps nothing, nor does the red blocks' own threshold
    detector.class_score_thresh = {"red_block": 0.99}
    ranges = calibrate_ranges(detector, _images(tiny_run, 1))
    assert {"roi_heads.box_head", "roi_heads.mask_head"} <= set(ranges.parts)
    assert detector.score_thresh == 1.0 and detector.class_score_thresh == {"red_block": 0.99}
    assert detector.model.roi_heads.score_thresh == 0.99  # the thresholds are back after calibrating


def test_a_model_of_ones_own_is_calibrated_once_and_then_read_from_the_cache(tiny_run, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    weights = tmp_path / "mine.pt"
    shutil.copyfile(tiny_run.out / "best.pt", weights)
    told: list[str] = []
    ranges, source = ranges_for_weights(
        _tiny(tiny_run), weights, log=told.append, images=_images(tiny_run, 1)
    )
    assert len(told) == 1 and "calibrating int8 ranges for mine.pt" in told[0] and str(source) in told[0]
    assert source.parent == tmp_path / "cache" / "ravencam" / "int8" and source.is_file()
    again, source_again = ranges_for_weights(_tiny(tiny_run), weights, log=told.append)
    assert len(told) == 1 and source_again == source and again.parts == ranges.parts

    # ranges beside the weights win, when they were recorded for these weights
    Int8Ranges(ranges.parts, file_sha256(weights), 1).save(ranges_path_beside(weights))
    assert ranges_for_weights(_tiny(tiny_run), weights)[1] == ranges_path_beside(weights)


def test_a_cache_that_cannot_be_written_is_said_and_the_run_goes_on(tiny_run, tmp_path, monkeypatch):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    told: list[str] = []
    ranges, _ = ranges_for_weights(
        _tiny(tiny_run), tiny_run.out / "best.pt", log=told.append, images=_images(tiny_run, 1)
    )
    assert ranges.parts and len(told) == 2
    assert told[1].startswith("the int8 ranges were not kept: cannot write the int8 ranges ")
    assert told[1].endswith("a part of its path is not a folder")


def test_ranges_that_do_not_fit_the_network_are_refused_naming_the_file(tiny_run, tmp_path):
    detector = _tiny(tiny_run)
    ranges = calibrate_ranges(detector, _images(tiny_run, 1))
    part = "roi_heads.mask_head"
    fewer = {**ranges.parts, part: dict(list(ranges.parts[part].items())[:-1])}
    with pytest.raises(
        CheckpointError, match=r"^r\.json: its roi_heads\.mask_head holds \d+ ranges but .*record them again$"
    ):
        quantize_detector(detector, Int8Ranges(fewer), source="r.json")
    assert type(detector.model.roi_heads.mask_head).__name__ == "MaskRCNNHeads"  # left in float
    assert type(detector.model.backbone).__name__ == "BackboneWithFPN" and not detector.int8
    without = {k: v for k, v in ranges.parts.items() if k != part}
    with pytest.raises(
        CheckpointError, match=r"^r\.json: ranges for the parts .* record them again for this model$"
    ):
        quantize_detector(_tiny(tiny_run), Int8Ranges(without), source="r.json")
    # a file of an earlier version also holds the mask predictor's, which now stays float: not read
    older = {**ranges.parts, "roi_heads.mask_predictor": {"activation_post_process_0": (0.0, 1.0)}}
    kept = _tiny(tiny_run)
    quantize_detector(kept, Int8Ranges(older), source="r.json")
    assert type(kept.model.roi_heads.mask_predictor).__name__ == "MaskRCNNPredictor"
    assert type(kept.model.roi_heads.mask_head).__name__ == "_RoIPart"
    with pytest.raises(ConfigError, match="int8 calibration needs at least one image; none given"):
        calibrate_ranges(_tiny(tiny_run), [])
    blind = _tiny(tiny_run)
    blind.model.rpn._post_nms_top_n["testing"] = 0  # no box ever reaches the RoI heads
    with pytest.raises(
        ConfigError,
        match=r"^int8 calibration: \d+ activations saw no value in the 1 images \(first: roi_heads\.box_head "
        r"activation_post_process_0\); the model proposed no box there: calibrate on images of the scenes",
    ):
        calibrate_ranges(blind, _images(tiny_run, 1))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("not json", "cannot read int8 ranges"),
        ('{"format": "other"}', "not an int8 ranges file \\(its format must be 'ravencam-int8-ranges'\\)"),
        ('{"format": "ravencam-int8-ranges", "version": 9}', "int8 ranges version 9; this ravencam reads 1"),
        (
            '{"format": "ravencam-int8-ranges", "version": 1, "parts": {"backbone": {"a": [2, 1]}}}',
            "its parts are not ranges of \\[lo, hi\\] pairs \\(backbone a = \\[2.0, 1.0\\] is no range\\)",
        ),
        (
            '{"format": "ravencam-int8-ranges", "version": 1, "parts": {"backbone": {"a": 3}}}',
            "its parts are not ranges of \\[lo, hi\\] pairs",
        ),
    ],
)
def test_a_bad_ranges_file_is_one_sentence_naming_it(tmp_path, text, message):
    path = tmp_path / "bad.int8.json"
    path.write_text(text)
    with pytest.raises(CheckpointError, match=f"^{path}: {message}"):
        Int8Ranges.load(path)


def test_int8_is_refused_beside_bfloat16(tiny_run):
    from ravencam.perception.detector import Detector

    detector = Detector.from_checkpoint(tiny_run.out / "best.pt", device="cpu", bf16=True)
    with pytest.raises(ConfigError, match="a detector runs in bfloat16 or in int8, not both"):
        detector.quantize(Int8Ranges({}))


def test_the_ranges_file_is_json_with_its_weights_digest(tmp_path):
    path = Int8Ranges({"backbone": {"obs0": (0.0, np.float32(1.5))}}, "cd" * 32, 3).save(tmp_path / "x.json")
    data = json.loads(path.read_text())
    assert data["format"] == "ravencam-int8-ranges" and data["version"] == 1 and data["images"] == 3
    assert data["parts"] == {"backbone": {"obs0": [0.0, 1.5]}}
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left beside it
