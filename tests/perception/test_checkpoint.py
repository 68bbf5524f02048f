"""Checkpoints: atomic, weights-only, round-trip exactly, remap classes by id."""

from __future__ import annotations

import pytest
import torch
from perception_shapes import TINY_MODEL

from ravencam.config import DEFAULT_CLASSES, ClassList, ObjectClass
from ravencam.errors import CheckpointError
from ravencam.perception.checkpoint import load_checkpoint, model_from_checkpoint, save_checkpoint
from ravencam.perception.models import Preprocess, build_model

PRE = Preprocess(min_size=64, max_size=96)


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    torch.manual_seed(1)
    model = build_model("mobilenet_v3_fpn", 5, preprocess=PRE, **TINY_MODEL).eval()
    path = save_checkpoint(
        tmp_path_factory.mktemp("ckpt") / "m.pt",
        model,
        arch="mobilenet_v3_fpn",
        classes=DEFAULT_CLASSES,
        preprocess=PRE,
        model_kwargs=TINY_MODEL,
        train={"step": 7},
    )
    return model, path


def test_round_trip_gives_the_same_outputs(saved):
    model, path = saved
    assert [p.name for p in path.parent.iterdir()] == ["m.pt"]  # no temporary file left behind
    ckpt = load_checkpoint(path)
    assert ckpt["train"]["step"] == 7 and ckpt["preprocess"]["min_size"] == 64
    again, classes, pre = model_from_checkpoint(ckpt)
    assert classes == DEFAULT_CLASSES and pre == PRE
    x = [torch.rand(3, 64, 96, generator=torch.Generator().manual_seed(0))]
    model.roi_heads.score_thresh = again.roi_heads.score_thresh = 0.0
    with torch.no_grad():
        a, b = model(x)[0], again.eval()(x)[0]
    assert torch.equal(a["boxes"], b["boxes"]) and torch.equal(a["scores"], b["scores"])


def test_classes_remapped_by_id_or_refused(saved):
    model, path = saved
    ckpt = load_checkpoint(path)
    reordered = ClassList(classes=tuple(reversed(DEFAULT_CLASSES.classes)))
    again, classes, _ = model_from_checkpoint(ckpt, reordered)
    assert classes.ids == reordered.ids
    w_old = model.roi_heads.box_predictor.cls_score.weight
    w_new = again.roi_heads.box_predictor.cls_score.weight
    assert torch.equal(w_new[1], w_old[DEFAULT_CLASSES.index_of(reordered.ids[0])])
    assert torch.equal(w_new[0], w_old[0])
    b_old = model.roi_heads.box_predictor.bbox_pred.weight
    b_new = again.roi_heads.box_predictor.bbox_pred.weight
    k = DEFAULT_CLASSES.index_of(reordered.ids[0])
    assert torch.equal(b_new[4:8], b_old[4 * k : 4 * k + 4])
    other = ClassList(classes=(ObjectClass(id="needle", name="Needle", group="needle"),))
    with pytest.raises(
        CheckpointError,
        match=r"the checkpoint's classes \['left_grasper', 'right_grasper', "
        r"'red_block', 'green_block'\] differ from the configured classes "
        r"\['needle'\]",
    ):
        model_from_checkpoint(ckpt, other)


class _Exploit:
    """Unpickling this would run ``open(marker, "w")``: what a malicious checkpoint does."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def test_loading_never_executes_code(tmp_path):
    marker = tmp_path / "executed"
    torch.save({"format": "ravencam.maskrcnn/1", "x": _Exploit(marker)}, tmp_path / "evil.pt")
    with pytest.raises(
        CheckpointError, match=r"evil.pt: not a weights-only torch checkpoint \(UnpicklingError"
    ):
        load_checkpoint(tmp_path / "evil.pt")
    assert not marker.exists()


def test_foreign_files_are_refused(tmp_path):
    torch.save({"model": {}}, tmp_path / "tv.pth")
    with pytest.raises(
        CheckpointError,
        match=r"tv.pth: not a ravencam checkpoint \(format None, expected "
        r"'ravencam.maskrcnn/1'\); a bare torchvision state dict goes to --init PATH",
    ):
        load_checkpoint(tmp_path / "tv.pth")
    (tmp_path / "junk.pt").write_bytes(b"\x00junk")
    with pytest.raises(CheckpointError, match=r"junk.pt: not a weights-only torch checkpoint"):
        load_checkpoint(tmp_path / "junk.pt")
    with pytest.raises(CheckpointError, match=r"none.pt: no such checkpoint file"):
        load_checkpoint(tmp_path / "none.pt")


def _rewritten(path, tmp_path, change):
    ckpt = torch.load(path, weights_only=True)
    change(ckpt)
    out = tmp_path / "changed.pt"
    torch.save(ckpt, out)
    return out


def test_nan_weights_are_refused_naming_the_tensor(saved, tmp_path):
    _, path = saved

    def poison(ckpt):
        ckpt["model"]["roi_heads.box_predictor.cls_score.weight"][0, :3] = float("nan")

    bad = _rewritten(path, tmp_path, poison)
    with pytest.raises(CheckpointError) as err:
        load_checkpoint(bad)
    assert str(err.value) == (
        f"{bad}: the weights are damaged, roi_heads.box_predictor.cls_score.weight holds 3 of "
        f"{load_checkpoint(path)['model']['roi_heads.box_predictor.cls_score.weight'].numel()} values that "
        "are NaN or infinite (a diverged training run?), and would detect nothing"
    )


def test_nan_weights_are_refused_as_init_path_too(saved, tmp_path):
    from ravencam.perception.models import create_model

    _, path = saved

    def poison(ckpt):
        ckpt["model"]["backbone.body.0.0.weight"].view(-1)[5] = float("inf")

    bad = _rewritten(path, tmp_path, poison)
    with pytest.raises(
        CheckpointError, match=r"changed.pt: the weights are damaged, backbone.body.0.0.weight holds 1 of"
    ):
        create_model("mobilenet_v3_fpn", 5, init=str(bad))


def test_weights_that_contradict_the_checkpoint_say_what_they_are_and_what_was_expected(saved, tmp_path):
    _, path = saved
    other = build_model("mobilenet_v3_fpn", 8, preprocess=PRE, **{**TINY_MODEL, "box_head_size": 64})

    def swap(ckpt):
        ckpt["model"] = other.state_dict()

    bad = _rewritten(path, tmp_path, swap)
    with pytest.raises(CheckpointError) as err:
        load_checkpoint(bad)
    width = TINY_MODEL.get("box_head_size", 1024)
    assert str(err.value) == (
        f"{bad}: its weights are a mobilenet_v3_fpn with 7 classes, box head 64, but the checkpoint says "
        f"mobilenet_v3_fpn with 4 classes, box head {width}; the file was altered or assembled from two models"
    )
    assert "Error(s) in loading state_dict" not in str(err.value)


def test_a_model_that_does_not_fit_says_what_it_has_and_expected(saved):
    _, path = saved
    ckpt = load_checkpoint(path)
    ckpt["model_kwargs"] = {**ckpt["model_kwargs"], "box_head_size": 32}  # past load_checkpoint's check
    with pytest.raises(CheckpointError) as err:
        model_from_checkpoint(ckpt)
    message = str(err.value)
    assert (
        message.startswith("the checkpoint's weights are a mobilenet_v3_fpn with 4 classes, box head ")
        and "do not fit the mobilenet_v3_fpn with 4 classes, box head 32 it describes (size mismatch for"
        in message
    )
    assert "Error(s) in loading state_dict" not in message and "torch.Size" not in message
