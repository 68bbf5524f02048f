"""Making a shippable model: the narrow box head, the cosine schedule, the half-precision export."""

from __future__ import annotations

import math

import pytest
import torch
from perception_shapes import TINY_MODEL

from ravencam.config import DEFAULT_CLASSES
from ravencam.errors import CheckpointError, ConfigError
from ravencam.perception.checkpoint import load_checkpoint, model_from_checkpoint, save_checkpoint
from ravencam.perception.default_model import export_checkpoint
from ravencam.perception.models import Preprocess, build_model
from ravencam.perception.train import TrainConfig, learning_rate

PRE = Preprocess(min_size=64, max_size=96)


def _params(model) -> int:
    return sum(p.numel() for p in model.parameters())


def test_box_head_size_narrows_the_head_and_round_trips(tmp_path):
    wide = build_model("mobilenet_v3_fpn", 5, preprocess=PRE)
    narrow = build_model("mobilenet_v3_fpn", 5, preprocess=PRE, box_head_size=256)
    assert narrow.roi_heads.box_head.fc7.out_features == 256
    assert narrow.roi_heads.box_predictor.cls_score.in_features == 256
    assert narrow.roi_heads.box_predictor.cls_score.out_features == 5
    # the box head is most of the MobileNet model: 256 wide takes about half the weights away
    assert _params(narrow) < 0.55 * _params(wide)
    path = save_checkpoint(
        tmp_path / "n.pt",
        narrow,
        arch="mobilenet_v3_fpn",
        classes=DEFAULT_CLASSES,
        preprocess=PRE,
        model_kwargs={"box_head_size": 256},
    )
    again, _, _ = model_from_checkpoint(load_checkpoint(path))
    assert again.roi_heads.box_head.fc6.out_features == 256


@pytest.mark.parametrize("bad", [0, -3, 2.5, "wide"])
def test_box_head_size_must_be_a_positive_integer(bad):
    with pytest.raises(CheckpointError, match=rf"box_head_size = {bad!r} must be a positive integer"):
        build_model("mobilenet_v3_fpn", 5, preprocess=PRE, box_head_size=bad)


def test_box_head_size_is_refused_for_the_convolutional_head():
    with pytest.raises(CheckpointError, match="resnet50_fpn_v2 has a convolutional box head"):
        build_model("resnet50_fpn_v2", 5, preprocess=PRE, box_head_size=256)


def test_cosine_schedule_warms_up_then_decays_to_zero():
    cfg = TrainConfig(lr=0.02, epochs=4, steps_per_epoch=25, warmup_steps=10, lr_schedule="cosine")
    lrs = [learning_rate(cfg, s) for s in range(100)]
    assert lrs[0] == pytest.approx(0.02 * 0.1 * 0.5 * (1 + math.cos(0.0)))
    assert lrs[9] == pytest.approx(0.02 * 0.5 * (1 + math.cos(math.pi * 9 / 100)))
    assert lrs[50] == pytest.approx(0.01)  # half way: half the rate
    assert all(a >= b for a, b in zip(lrs[9:], lrs[10:]))  # falls after the warm-up
    assert lrs[-1] < 1e-4 * 0.02 * 100
    flat = TrainConfig(lr=0.02, epochs=4, steps_per_epoch=25)
    assert {learning_rate(flat, s) for s in range(100)} == {0.02}


def test_unknown_schedule_is_refused():
    with pytest.raises(ConfigError, match="--lr-schedule 'step': use constant or cosine"):
        TrainConfig(lr_schedule="step")


def test_export_halves_the_weights_drops_the_optimiser_and_still_detects(tmp_path):
    torch.manual_seed(3)
    model = build_model("mobilenet_v3_fpn", 5, preprocess=PRE, **TINY_MODEL).eval()
    opt = torch.optim.SGD(model.parameters(), lr=0.1, momentum=0.9)
    source = save_checkpoint(
        tmp_path / "last.pt",
        model,
        arch="mobilenet_v3_fpn",
        classes=DEFAULT_CLASSES,
        preprocess=PRE,
        model_kwargs=TINY_MODEL,
        train={"step": 9, "optimizer": opt.state_dict()},
    )
    target = export_checkpoint(source, tmp_path / "ship.pt", provenance={"recipe": "make model"})
    ckpt = load_checkpoint(target)
    floats = [v for v in ckpt["model"].values() if v.is_floating_point()]
    assert floats and all(v.dtype == torch.float16 for v in floats)
    assert "optimizer" not in ckpt["train"] and ckpt["train"]["step"] == 9
    assert ckpt["train"]["provenance"] == {"recipe": "make model"}
    assert target.stat().st_size < 0.6 * source.stat().st_size
    again, classes, _ = model_from_checkpoint(ckpt)
    assert classes == DEFAULT_CLASSES and next(again.parameters()).dtype == torch.float32
    x = [torch.rand(3, 64, 96, generator=torch.Generator().manual_seed(0))]
    model.roi_heads.score_thresh = again.roi_heads.score_thresh = 0.0
    with torch.no_grad():
        a, b = model(x)[0], again.eval()(x)[0]
    # half precision moves the outputs by rounding only
    n = min(len(a["scores"]), len(b["scores"]), 5)
    assert n > 0 and torch.allclose(a["boxes"][:n], b["boxes"][:n], atol=0.5)


def test_export_of_a_foreign_file_names_it(tmp_path):
    bad = tmp_path / "x.pt"
    torch.save({"weights": 1}, bad)
    with pytest.raises(CheckpointError, match=r"x\.pt: not a ravencam checkpoint"):
        export_checkpoint(bad, tmp_path / "y.pt")
