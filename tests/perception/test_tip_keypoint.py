"""The jaw-tip keypoint branch (issue 14): trains on rendered pairs, round-trips through checkpoints,
and leaves checkpoints without it working as before."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from perception_shapes import TINY_MODEL, tiny_config

from ravencam.config import StereoCamera
from ravencam.perception.annotations import load_annotations
from ravencam.perception.checkpoint import load_checkpoint, model_from_checkpoint
from ravencam.perception.detector import Detector
from ravencam.perception.models import create_model, has_tip_keypoint
from ravencam.perception.train import tip_keypoints, train
from ravencam.scene.config import SceneConfig
from ravencam.scene.dataset import write_dataset


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """Three rendered pairs at 320 × 180 px (the ZED Mini's intrinsics scaled down)."""
    out = tmp_path_factory.mktemp("synth-kp")
    write_dataset(out, 3, seed=5, config=SceneConfig(camera=StereoCamera().scaled(320, 180)))
    return out


def _kp_config(**kw):
    return tiny_config(min_size=180, max_size=320, model_kwargs={**TINY_MODEL, "tip_keypoint": True}, **kw)


def test_tip_keypoint_targets_only_for_grasper_tips_inside_the_image():
    points = torch.tensor([[10.0, 20.0], [float("nan"), float("nan")], [-3.0, 5.0], [50.0, 60.0]])
    labels = torch.tensor([1, 2, 2, 3])
    kp = tip_keypoints(points, labels, {1, 2}, height=100, width=100)
    assert kp.shape == (4, 1, 3) and kp.dtype == torch.float32
    assert kp[:, 0, 2].tolist() == [1.0, 0.0, 0.0, 0.0]  # a block's point, a NaN and an outside tip: 0
    assert kp[0, 0, :2].tolist() == [10.0, 20.0]


def test_new_training_options_are_checked(rendered):
    from ravencam.errors import ConfigError

    with pytest.raises(ConfigError, match=r"--clip-grad-norm = 0.0 must be > 0"):
        tiny_config(clip_grad_norm=0.0)
    with pytest.raises(ConfigError, match=r"on a CPU use --bf16"):
        train(
            tiny_config(amp=True, device="cpu"),
            load_annotations(rendered),
            None,
            rendered / "x",
            progress=False,
        )


def test_bf16_frozen_bn_channels_last_train_and_freeze_the_statistics(rendered, tmp_path):
    data = load_annotations(rendered)
    result = train(
        tiny_config(  # at 90 px: a CPU without bfloat16 instructions emulates them, slowly
            min_size=90,
            max_size=160,
            model_kwargs={**TINY_MODEL, "tip_keypoint": True},
            epochs=1,
            steps_per_epoch=2,
            batch_size=1,
            bf16=True,
            freeze_bn=True,
            channels_last=True,
            clip_grad_norm=5.0,
        ),
        data,
        None,
        tmp_path,
        progress=False,
    )
    ckpt = load_checkpoint(result.last)
    fresh = create_model("mobilenet_v3_fpn", 5, init="none", **TINY_MODEL)
    torch.manual_seed(0)
    # frozen BatchNorm: the running statistics are those the model started with (random init: 0 and 1)
    stats = {k: v for k, v in ckpt["model"].items() if k.endswith("running_mean")}
    assert stats and all(torch.equal(v, fresh.state_dict()[k]) for k, v in stats.items())
    assert result.steps == 2 and np.isfinite(result.history[-1]["loss"])


def test_train_layers_tip_moves_the_keypoint_branch_alone(rendered, tmp_path):
    data = load_annotations(rendered)
    plain = train(
        _kp_config(epochs=1, steps_per_epoch=1, batch_size=1), data, None, tmp_path / "a", progress=False
    )
    before = {k: v.clone() for k, v in load_checkpoint(plain.last)["model"].items()}
    result = train(
        _kp_config(epochs=1, steps_per_epoch=3, batch_size=1, init=str(plain.last), train_layers="tip"),
        data,
        None,
        tmp_path / "b",
        progress=False,
    )
    after = load_checkpoint(result.last)["model"]
    moved = {k for k, v in after.items() if v.is_floating_point() and not torch.equal(v, before[k])}
    assert moved and all(k.startswith("roi_heads.keypoint_") for k in moved), sorted(moved)[:5]


def test_keypoint_loss_falls_on_rendered_pairs_and_round_trips(rendered, tmp_path):
    data = load_annotations(rendered)
    losses: list[float] = []
    result = train(
        _kp_config(epochs=1, steps_per_epoch=14, batch_size=2, lr=0.005),
        data,
        None,
        tmp_path,
        progress=False,
        on_step=lambda step, values: losses.append(values["loss_keypoint"]),
    )
    assert len(losses) == 14 and all(np.isfinite(losses))
    # it starts near ln(56²) ≈ 8; a batch of two is noisy, so the last four against the first three
    assert np.mean(losses[-4:]) < 0.8 * np.mean(losses[:3]), losses

    ckpt = load_checkpoint(result.best)
    assert ckpt["model_kwargs"]["tip_keypoint"] is True  # the checkpoint says it has the branch
    model, _, _ = model_from_checkpoint(ckpt)
    assert has_tip_keypoint(model)
    trained = result.model.state_dict()
    for k, v in model.state_dict().items():
        if k.startswith("roi_heads.keypoint_"):
            assert torch.equal(v, trained[k].cpu()), k

    det = Detector.from_checkpoint(result.best, score_thresh=0.0, device="cpu")
    assert det.tips_from == "keypoint"
    image = data.images[0]
    left = cv2.imread(str(image.path))
    dets = det.detect_pair(left, left).left
    graspers = [d for d in dets if d.label.endswith("grasper")]
    assert graspers and all(d.point is not None for d in graspers)
    # the point is the keypoint branch's: inside the detection's box (a mask's tip need not be)
    for d in graspers:
        x1, y1, x2, y2 = d.box
        assert x1 - 1 <= d.point[0] <= x2 + 1 and y1 - 1 <= d.point[1] <= y2 + 1
    by_mask = Detector.from_checkpoint(result.best, score_thresh=0.0, device="cpu", tips="mask")
    assert by_mask.tips_from == "mask"
    from ravencam.errors import ConfigError

    with pytest.raises(ConfigError, match="tips = 'sideways': use auto, keypoint or mask"):
        Detector.from_checkpoint(result.best, device="cpu", tips="sideways")


def test_a_checkpoint_without_the_branch_loads_detects_and_seeds_one_with_it(rendered, tmp_path):
    data = load_annotations(rendered)
    plain = train(
        tiny_config(epochs=1, steps_per_epoch=1, batch_size=1, min_size=180, max_size=320),
        data,
        None,
        tmp_path / "plain",
        progress=False,
    )
    ckpt = load_checkpoint(plain.best)
    assert "tip_keypoint" not in ckpt["model_kwargs"]
    model, _, _ = model_from_checkpoint(ckpt)
    assert not has_tip_keypoint(model)
    det = Detector.from_checkpoint(plain.best, score_thresh=0.0, device="cpu")
    assert det.tips_from == "mask"
    from ravencam.errors import ConfigError

    with pytest.raises(ConfigError, match="this model has no jaw-tip keypoint branch"):
        Detector.from_checkpoint(plain.best, device="cpu", tips="keypoint")
    left = cv2.imread(str(data.images[0].path))
    dets = det.detect_pair(left, left).left
    assert all(d.point is not None for d in dets if d.label.endswith("grasper"))  # from the masks

    # --init PATH of a checkpoint without the branch: its weights, and a fresh branch
    seeded = create_model("mobilenet_v3_fpn", 5, init=str(plain.best), **TINY_MODEL, tip_keypoint=True)
    assert has_tip_keypoint(seeded)
    state = seeded.state_dict()
    for k, v in ckpt["model"].items():
        assert torch.equal(state[k], v), k
