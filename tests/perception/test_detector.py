"""Detector: both eyes in one forward pass at native resolution, the detection format of docs/formats.md, jaw tips."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from ravencam.errors import CheckpointError, ConfigError, InputError
from ravencam.geometry.detections import StereoDetections
from ravencam.perception.dataset import decode_rle
from ravencam.perception.detector import Detector, detect_pair
from ravencam.perception.tips import jaw_tip


def test_jaw_tip_is_the_end_away_from_the_border():
    mask = np.zeros((40, 60), np.uint8)
    mask[18:22, 0:30] = 1  # a shaft from the left border, its tip at x = 30
    x, y = jaw_tip(mask)
    assert x == pytest.approx(29.5, abs=1.0) and y == pytest.approx(20.0, abs=1.0)
    flipped = jaw_tip(mask[:, ::-1])
    assert flipped[0] == pytest.approx(60 - x, abs=0.01)
    inside = np.zeros((40, 60), np.uint8)
    inside[30:34, 5:40] = 1  # touches no border: the end nearer a border (x = 5) is the entry
    assert jaw_tip(inside)[0] == pytest.approx(39.5, abs=1.0)
    assert jaw_tip(np.zeros((4, 4), np.uint8)) is None


@pytest.fixture(scope="module")
def detector(tiny_run):
    return Detector.from_checkpoint(tiny_run.out / "best.pt", score_thresh=0.0, device="cpu")


def test_detect_pair_one_batched_pass_at_native_resolution(detector, tiny_run):
    left = cv2.imread(str(tiny_run.train_file.parent / "images" / "000.png"))
    right = cv2.imread(str(tiny_run.train_file.parent / "images" / "001.png"))
    calls = []
    hook = detector.model.backbone.register_forward_hook(
        lambda m, inp, out: calls.append(tuple(inp[0].shape))
    )
    try:
        dets = detector.detect_pair(left, right)
    finally:
        hook.remove()
    assert calls == [(2, 3, 128, 160)]  # one pass, both eyes, 120 × 160 padded to a multiple of 32
    assert isinstance(dets, StereoDetections) and dets.left and dets.right
    for d in dets.left + dets.right:
        x1, y1, x2, y2 = d.box
        assert 0 <= x1 < x2 <= 160 and 0 <= y1 < y2 <= 120 and 0 <= d.score <= 1
        assert d.label in detector.classes.ids
        assert decode_rle(d.mask).shape == (120, 160)
        if d.label.endswith("grasper") and decode_rle(d.mask).any():
            assert d.point is not None
        else:
            assert d.point is None or d.label.endswith("grasper")
    js = dets.to_json()
    assert set(js) == {"left", "right"} and set(js["left"][0]) >= {"label", "score", "box", "mask"}


def test_detect_pair_accepts_gray_and_16_bit_and_refuses_mismatched_sizes(detector, tiny_run):
    gray = np.full((120, 160), 90, np.uint8)
    deep = np.full((120, 160, 3), 30000, np.uint16)
    detector.detect_pair(gray, deep)
    with pytest.raises(InputError, match=r"left image is 160 × 120 px, right image 80 × 60 px"):
        detector.detect_pair(gray, np.zeros((60, 80), np.uint8))
    with pytest.raises(InputError, match=r"right image: unsupported pixel type float32"):
        detector.detect_pair(gray, np.zeros((120, 160), np.float32))
    one = detect_pair(gray, gray, tiny_run.out / "best.pt", score_thresh=0.99)
    assert one.left == one.right  # the same image gives the same detections


def test_thresholds_are_checked(tiny_run):
    with pytest.raises(ConfigError, match=r"score_thresh = 1.5 must lie in \[0, 1\]"):
        Detector.from_checkpoint(tiny_run.out / "best.pt", score_thresh=1.5)


def test_the_score_threshold_changes_between_detections(detector, tiny_run):
    image = cv2.imread(str(tiny_run.train_file.parent / "images" / "000.png"))
    assert detector.score_thresh == 0.0
    (every,) = detector.detect([image])
    cut = float(np.median([d.score for d in every]))
    try:
        detector.score_thresh = cut
        (kept,) = detector.detect([image])
        with pytest.raises(ConfigError, match=r"score_thresh = -0.1 must lie in \[0, 1\]"):
            detector.score_thresh = -0.1
        assert detector.score_thresh == cut  # a refused value leaves it as it was
    finally:
        detector.score_thresh = 0.0
    assert kept and all(d.score >= cut for d in kept)
    assert len(kept) < len(every)


def test_a_class_of_its_own_threshold_is_dropped_before_the_mask_branch(detector, tiny_run):
    image = cv2.imread(str(tiny_run.train_file.parent / "images" / "000.png"))
    rois: list[int] = []
    hook = detector.model.roi_heads.mask_roi_pool.register_forward_hook(
        lambda m, inp, out: rois.append(int(out.shape[0]))
    )
    try:
        (every,) = detector.detect([image])
        labels = [d.label for d in every]
        label = max(set(labels), key=labels.count)  # the class detected most
        cut = float(np.median([d.score for d in every if d.label == label]))
        detector.class_score_thresh = {label: cut}
        assert detector.score_thresh == 0.0 and detector.class_score_thresh == {label: cut}
        (kept,) = detector.detect([image])
    finally:
        hook.remove()
        detector.class_score_thresh = {}
    own = [d for d in kept if d.label == label]
    assert own and all(d.score > cut for d in own) and len(own) < labels.count(label)
    assert [d for d in kept if d.label != label] == [d for d in every if d.label != label]
    assert rois[1] < rois[0]  # the boxes dropped never reached the mask branch
    (again,) = detector.detect([image])
    assert again == every  # cleared: the one threshold again


def test_a_class_threshold_names_a_known_class_and_lies_in_0_1(detector):
    with pytest.raises(
        ConfigError,
        match=r"class_score_thresh names the class 'scalpel'; the model's classes are \['left_grasper', ",
    ):
        detector.class_score_thresh = {"scalpel": 0.2}
    with pytest.raises(ConfigError, match=r"class_score_thresh\['red_block'\] = 1.2 must lie in \[0, 1\]"):
        detector.class_score_thresh = {"red_block": 1.2}
    assert detector.class_score_thresh == {}  # a refused table leaves it as it was


def test_keeping_every_box_lets_every_box_through_and_restores_the_thresholds(detector, tiny_run):
    image = cv2.imread(str(tiny_run.train_file.parent / "images" / "000.png"))
    (every,) = detector.detect([image])
    try:
        detector.score_thresh = 1.0
        detector.class_score_thresh = {"red_block": 0.99}
        with detector.keeping_every_box():
            (inside,) = detector.detect([image])
        (after,) = detector.detect([image])
    finally:
        detector.score_thresh = 0.0
        detector.class_score_thresh = {}
    assert inside == every and after == ()
    assert detector.detect([image])[0] == every


def _detect_first_image(det, tiny_run):
    """The detections of the tiny run's first image and the input shapes the backbone saw."""
    image = cv2.cvtColor(
        cv2.imread(str(tiny_run.train_file.parent / "images" / "000.png")), cv2.COLOR_BGR2RGB
    )
    calls = []
    hook = det.model.backbone.register_forward_hook(lambda m, inp, out: calls.append(tuple(inp[0].shape)))
    try:
        (dets,) = det.detect([image])
    finally:
        hook.remove()
    return dets, calls


def test_training_resize_mode_reports_boxes_in_original_pixels(tiny_run):
    from ravencam.perception.checkpoint import load_checkpoint, model_from_checkpoint
    from ravencam.perception.models import Preprocess

    model, classes, _ = model_from_checkpoint(load_checkpoint(tiny_run.out / "best.pt"))
    det = Detector(
        model,
        classes,
        preprocess=Preprocess(min_size=60, max_size=80),
        native_resolution=False,
        score_thresh=0.0,
        device="cpu",
    )
    dets, calls = _detect_first_image(det, tiny_run)
    assert calls == [(1, 3, 64, 96)]  # 160 × 120 resized to 80 × 60, padded to multiples of 32
    assert dets and all(d.box[2] <= 160 and d.box[3] <= 120 for d in dets)
    assert all(decode_rle(d.mask).shape == (120, 160) for d in dets)


def test_proposals_knob(tiny_run):
    det = Detector.from_checkpoint(tiny_run.out / "best.pt", proposals=20, max_detections=10, device="cpu")
    assert det.model.rpn.post_nms_top_n() == 20
    with pytest.raises(ConfigError, match=r"proposals = 5 must be ≥ max_detections = 10"):
        Detector.from_checkpoint(tiny_run.out / "best.pt", proposals=5, max_detections=10)


def test_short_side_px_sets_the_working_size_and_keeps_boxes_in_image_pixels(tiny_run):
    # the tiny model was trained at 120 / 160 px; at 64 px its long side follows: 160 · 64 / 120 ≈ 85
    det = Detector.from_checkpoint(tiny_run.out / "best.pt", short_side_px=64, score_thresh=0.0, device="cpu")
    assert (det.preprocess.min_size, det.preprocess.max_size) == (64, 85)
    dets, calls = _detect_first_image(det, tiny_run)
    assert calls[0][2:] == (64, 96)  # 85 × 64, padded to multiples of 32
    assert all(d.box[2] <= 160 and d.box[3] <= 120 for d in dets)
    with pytest.raises(ConfigError, match=r"short_side_px = 10 must lie in \[64, 4096\] px"):
        Detector.from_checkpoint(tiny_run.out / "best.pt", short_side_px=10)


def test_folded_batch_norms_give_the_same_detections(tiny_run):
    from ravencam.perception.checkpoint import load_checkpoint, model_from_checkpoint
    from ravencam.perception.models import fuse_batch_norm

    image = cv2.imread(str(tiny_run.train_file.parent / "images" / "002.png"))
    kw = dict(score_thresh=0.0, device="cpu")
    fused = Detector.from_checkpoint(tiny_run.out / "best.pt", fuse_bn=True, **kw)
    plain = Detector.from_checkpoint(tiny_run.out / "best.pt", fuse_bn=False, **kw)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fused.model.modules())
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in plain.model.modules())
    a, b = fused.detect_pair(image, image), plain.detect_pair(image, image)
    assert [d.label for d in a.left] == [d.label for d in b.left] and a.left
    assert np.allclose([d.box for d in a.left], [d.box for d in b.left], atol=1e-2)
    assert np.allclose([d.score for d in a.left], [d.score for d in b.left], atol=1e-4)
    model, _, _ = model_from_checkpoint(load_checkpoint(tiny_run.out / "best.pt"))
    with pytest.raises(CheckpointError, match=r"fuse_batch_norm: put the model in eval mode first"):
        fuse_batch_norm(model.train())


def test_channels_last_gives_the_same_detections(tiny_run):
    image = cv2.imread(str(tiny_run.train_file.parent / "images" / "002.png"))
    kw = dict(score_thresh=0.0, device="cpu")
    fast = Detector.from_checkpoint(tiny_run.out / "best.pt", channels_last=True, **kw).detect_pair(
        image, image
    )
    plain = Detector.from_checkpoint(tiny_run.out / "best.pt", channels_last=False, **kw).detect_pair(
        image, image
    )
    assert [d.label for d in fast.left] == [d.label for d in plain.left] and fast.left
    assert np.allclose([d.box for d in fast.left], [d.box for d in plain.left], atol=1e-2)


def test_bf16_autocast_gives_float32_detections_close_to_float32(tiny_run):
    image = cv2.imread(str(tiny_run.train_file.parent / "images" / "002.png"))
    # five detections for the mask head: a CPU without bfloat16 instructions emulates them, slowly
    kw = dict(score_thresh=0.0, device="cpu", max_detections=5)
    half = Detector.from_checkpoint(tiny_run.out / "best.pt", bf16=True, **kw).detect_pair(image, image)
    full = Detector.from_checkpoint(tiny_run.out / "best.pt", **kw).detect_pair(image, image)
    assert half.left and full.left
    best_half, best_full = half.left[0], full.left[0]
    assert best_half.label == best_full.label
    assert all(type(v) is float for v in best_half.box) and type(best_half.score) is float
    assert np.allclose(best_half.box, best_full.box, atol=2.0)  # px: bfloat16 keeps 8 bits of mantissa
    assert abs(best_half.score - best_full.score) < 0.05


def test_the_loops_detector_takes_perception_proposals_min_scores_and_short_side(tiny_run):
    from ravencam.config import Settings
    from ravencam.config.loader import settings_from_options
    from ravencam.pipeline.perceiver import detector_for_loop

    settings = settings_from_options(
        None, ["perception.proposals=20", "perception.short_side_px=64", "perception.min_score=0.25"], env={}
    ).settings
    det = detector_for_loop(tiny_run.out / "best.pt", settings)
    assert det.model.rpn.post_nms_top_n() == 20 and det.model.roi_heads.detections_per_img == 20
    assert det.score_thresh == 0.25
    # real time on a CPU: left+match, whose blocks have their own (perception.one_look_min_score_block)
    assert det.class_score_thresh == {"red_block": 0.2, "green_block": 0.2}
    assert det.model.roi_heads.score_thresh == 0.2  # the box head keeps the lowest; the classes' follow
    assert det.preprocess.min_size == 64
    default = detector_for_loop(tiny_run.out / "best.pt", settings_from_options(None, env={}).settings)
    assert default.model.rpn.post_nms_top_n() == 100
    assert default.preprocess.min_size == 120  # the model's training size
    assert default.score_thresh == 0.5
    lockstep = detector_for_loop(tiny_run.out / "best.pt", Settings(), lockstep=True)
    assert not lockstep.bf16  # auto in lockstep
    assert lockstep.class_score_thresh == {} and lockstep.model.roi_heads.score_thresh == 0.5  # both eyes
    graspers = settings_from_options(
        None, ["perception.one_look_min_score_grasper=0.3", "perception.stereo=left+match"], env={}
    ).settings
    assert detector_for_loop(tiny_run.out / "best.pt", graspers, lockstep=True).class_score_thresh == {
        "left_grasper": 0.3,
        "right_grasper": 0.3,
        "red_block": 0.2,
        "green_block": 0.2,
    }
    chosen = settings_from_options(None, ["perception.precision=bfloat16"], env={}).settings
    assert detector_for_loop(tiny_run.out / "best.pt", chosen, lockstep=True).bf16
