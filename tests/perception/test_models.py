"""Builders, trainable layers and initial weights (nothing is downloaded: weights=None everywhere)."""

from __future__ import annotations

import pytest
import torch

from ravencam.errors import CheckpointError
from ravencam.perception.models import (
    ARCHITECTURES,
    Preprocess,
    backbone_stages,
    build_model,
    coco_weights_path,
    create_model,
    parse_train_layers,
    set_trainable_layers,
)


@pytest.mark.parametrize("arch", ARCHITECTURES)
def test_builders_have_heads_for_our_classes(arch):
    model = build_model(arch, 5, preprocess=Preprocess(min_size=96, max_size=128))
    assert model.roi_heads.box_predictor.cls_score.out_features == 5
    assert model.roi_heads.box_predictor.bbox_pred.out_features == 20
    assert model.roi_heads.mask_predictor.mask_fcn_logits.out_channels == 5
    assert model.transform.min_size == (96,) and model.transform.max_size == 128
    assert len(backbone_stages(model)) >= 5


def test_train_layers_heads_all_and_n():
    model = build_model("mobilenet_v3_fpn", 3)
    stages = backbone_stages(model)

    def trainable(stage):
        return any(p.requires_grad for m in stage for p in m.parameters())

    set_trainable_layers(model, "heads")
    assert not any(trainable(s) for s in stages)
    assert all(p.requires_grad for p in model.backbone.fpn.parameters())
    assert all(p.requires_grad for p in model.roi_heads.parameters())
    assert all(p.requires_grad for p in model.rpn.parameters())
    set_trainable_layers(model, 2)
    assert [trainable(s) for s in stages] == [False] * (len(stages) - 2) + [True, True]
    set_trainable_layers(model, "all")
    assert all(p.requires_grad for p in model.parameters())
    with pytest.raises(CheckpointError, match=rf"--train-layers 99: use heads, all, tip or 0..{len(stages)}"):
        set_trainable_layers(model, 99)
    assert parse_train_layers("3") == 3 and parse_train_layers("heads") == "heads"
    with pytest.raises(CheckpointError, match=r"--train-layers 'some': use heads, all, tip or a number"):
        parse_train_layers("some")


def test_train_layers_tip_trains_the_keypoint_branch_alone():
    model = build_model("mobilenet_v3_fpn", 3, tip_keypoint=True)
    set_trainable_layers(model, "tip")
    trainable = {n for n, p in model.named_parameters() if p.requires_grad}
    assert trainable and all(n.startswith("roi_heads.keypoint_") for n in trainable)
    assert not any(p.requires_grad for p in model.roi_heads.box_predictor.parameters())
    assert parse_train_layers("tip") == "tip"
    with pytest.raises(
        CheckpointError, match=r"--train-layers tip: the model has no jaw-tip keypoint branch"
    ):
        set_trainable_layers(build_model("mobilenet_v3_fpn", 3), "tip")


def test_unknown_arch_and_too_few_classes():
    with pytest.raises(
        CheckpointError, match=r"unknown architecture 'vgg'; known: resnet50_fpn, resnet50_fpn_v2"
    ):
        build_model("vgg", 5)
    with pytest.raises(CheckpointError, match=r"num_classes = 1 must be ≥ 2"):
        build_model("mobilenet_v3_fpn", 1)


def test_init_coco_offline_says_where_to_put_the_file(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    path = coco_weights_path("resnet50_fpn")
    assert path.parent == tmp_path / "hub" / "checkpoints" and path.name.startswith(
        "maskrcnn_resnet50_fpn_coco"
    )
    with pytest.raises(
        CheckpointError,
        match=r"COCO weights for resnet50_fpn are not on this machine: torchvision's file "
        r"\S+ \(https://\S+\) may be put at " + str(path),
    ):
        create_model("resnet50_fpn", 5, init="coco")


def test_init_path_replaces_heads_when_class_count_differs(tmp_path):
    torch.manual_seed(0)
    source = build_model("mobilenet_v3_fpn", 7)
    torch.save(
        {"model": source.state_dict(), "epoch": 3}, tmp_path / "ref.pth"
    )  # torchvision references' format
    model = create_model("mobilenet_v3_fpn", 5, init=str(tmp_path / "ref.pth"))
    assert model.roi_heads.box_predictor.cls_score.out_features == 5
    assert torch.equal(model.backbone.body["0"][0].weight, source.backbone.body["0"][0].weight)
    torch.save(source.state_dict(), tmp_path / "bare.pth")
    same = create_model("mobilenet_v3_fpn", 7, init=str(tmp_path / "bare.pth"))
    assert torch.equal(
        same.roi_heads.box_predictor.cls_score.weight, source.roi_heads.box_predictor.cls_score.weight
    )


def test_init_path_errors(tmp_path):
    with pytest.raises(CheckpointError, match=r"nothing.pth: no such checkpoint file"):
        create_model("mobilenet_v3_fpn", 5, init=str(tmp_path / "nothing.pth"))
    torch.save({"a": torch.zeros(1)}, tmp_path / "other.pth")
    with pytest.raises(CheckpointError, match=r"other.pth: not a torchvision Mask R-CNN state dict"):
        create_model("mobilenet_v3_fpn", 5, init=str(tmp_path / "other.pth"))
    torch.save(build_model("mobilenet_v3_fpn", 5).state_dict(), tmp_path / "mobile.pth")
    with pytest.raises(
        CheckpointError,
        match=r"mobile.pth: its weights are a mobilenet_v3_fpn with 4 classes, box head 1024 and do not fit "
        r"a resnet50_fpn Mask R-CNN \(.*\); pass --arch mobilenet_v3_fpn$",
    ):
        create_model("resnet50_fpn", 5, init=str(tmp_path / "mobile.pth"))


def test_init_from_a_ravencam_checkpoint_maps_heads_by_class_id(tmp_path):
    from ravencam.config import DEFAULT_CLASSES
    from ravencam.perception.checkpoint import save_checkpoint

    torch.manual_seed(0)
    source = build_model("mobilenet_v3_fpn", 5)
    save_checkpoint(
        tmp_path / "run.pt", source, arch="mobilenet_v3_fpn", classes=DEFAULT_CLASSES, preprocess=Preprocess()
    )
    w = source.roi_heads.box_predictor.cls_score.weight
    reordered = tuple(reversed(DEFAULT_CLASSES.ids))
    model = create_model("mobilenet_v3_fpn", 5, init=str(tmp_path / "run.pt"), class_ids=reordered)
    got = model.roi_heads.box_predictor.cls_score.weight
    assert torch.equal(got[0], w[0]) and torch.equal(got[1], w[4]) and torch.equal(got[4], w[1])
    other = ("needle", "thread", "tissue", "clip")
    fresh = create_model("mobilenet_v3_fpn", 5, init=str(tmp_path / "run.pt"), class_ids=other)
    assert not torch.equal(fresh.roi_heads.box_predictor.cls_score.weight, w)  # other classes: new heads
    assert torch.equal(fresh.backbone.body["0"][0].weight, source.backbone.body["0"][0].weight)
