"""torchvision's cached COCO weights: hash checked against the file's name, loaded weights-only, no code run."""

from __future__ import annotations

import hashlib
import re

import pytest
import torch
from torchvision.models.detection import MaskRCNN_ResNet50_FPN_Weights, maskrcnn_resnet50_fpn
from typer.testing import CliRunner

from ravencam.cli import app
from ravencam.errors import CheckpointError
from ravencam.perception.checkpoint import load_checkpoint
from ravencam.perception.models import (
    ARCHITECTURES,
    _freeze_batch_norm,
    build_model,
    coco_weights_path,
    create_model,
    load_state_dict,
)
from ravencam.perception.weights import expected_hash_prefix, load_verified_weights, load_weights

runner = CliRunner()


class _Exploit:
    """Unpickling this calls ``open(marker, "w")``: what a planted weights file does."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def _plant(path, marker):
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"backbone.body.0.weight": torch.zeros(1), "x": _Exploit(marker)}, path)


def _one_sentence(message: str) -> None:
    assert "\n" not in message.strip() and "Traceback" not in message
    assert not re.search(r"\.\s+[A-Z]", message), message
    assert "weights_only" not in message and "trusted source" not in message, message


@pytest.mark.parametrize("arch", ARCHITECTURES)
def test_a_planted_coco_file_is_refused_by_its_hash_and_runs_no_code(arch, tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    marker = tmp_path / "executed"
    path = coco_weights_path(arch)
    _plant(path, marker)
    with pytest.raises(CheckpointError) as info:
        create_model(arch, 5, init="coco")
    message = str(info.value)
    _one_sentence(message)
    assert message.startswith(f"{path}: refused, its SHA-256 starts ")
    assert f"where its name says {expected_hash_prefix(path.name)}" in message
    assert not marker.exists()


def test_train_init_coco_with_a_planted_file_is_one_line_and_runs_no_code(shapes_data, tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    marker = tmp_path / "executed"
    _plant(coco_weights_path("mobilenet_v3_fpn"), marker)
    args = ["train", str(shapes_data[0]), "--out", str(tmp_path / "run"), "--arch", "mobilenet_v3_fpn"]
    res = runner.invoke(app, [*args, "--init", "coco", "--no-progress"])
    assert res.exit_code == 2, res.output
    assert len(res.output.strip().splitlines()) == 1 and "refused, its SHA-256 starts" in res.output
    _one_sentence(res.output)
    assert not marker.exists() and not (tmp_path / "run" / "last.pt").exists()


def _named_by_hash(tmp_path, obj, stem="fasterrcnn_mobilenet_v3_large_fpn"):
    raw = tmp_path / "raw.pth"
    torch.save(obj, raw)
    digest = hashlib.sha256(raw.read_bytes()).hexdigest()
    path = tmp_path / f"{stem}-{digest[:8]}.pth"
    raw.rename(path)
    return path


def test_a_code_bearing_file_whose_hash_matches_is_refused_weights_only(tmp_path):
    marker = tmp_path / "executed"
    path = _named_by_hash(tmp_path, {"w": torch.zeros(1), "x": _Exploit(marker)})
    with pytest.raises(CheckpointError) as info:
        load_verified_weights(path, what="COCO weights for mobilenet_v3_fpn")
    message = str(info.value)
    _one_sentence(message)
    assert re.fullmatch(
        re.escape(
            f"{path}: not a weights-only torch COCO weights for mobilenet_v3_fpn file (UnpicklingError: "
        )
        + r"it holds the Python object [\w.]*open, which loading would call; refused\)",
        message,
    ), message
    assert not marker.exists()


def test_a_file_with_the_right_hash_loads_its_tensors(tmp_path):
    torch.manual_seed(0)
    state = {k: v for k, v in build_model("mobilenet_v3_fpn", 91).state_dict().items() if "mask_" not in k}
    path = _named_by_hash(tmp_path, state)
    loaded = load_verified_weights(path, what="COCO weights for mobilenet_v3_fpn")
    assert loaded.keys() == state.keys() and all(torch.equal(loaded[k], state[k]) for k in state)
    nohash = path.with_name("nohash.pth")
    nohash.write_bytes(path.read_bytes())
    with pytest.raises(CheckpointError, match=r"the COCO weights file's name carries no hash to check"):
        load_verified_weights(nohash, what="COCO weights")
    tensor = _named_by_hash(tmp_path, torch.zeros(3), stem="x")
    with pytest.raises(CheckpointError, match=r"holds no state dict of tensors"):
        load_verified_weights(tensor, what="COCO weights")


def test_the_coco_model_is_built_as_torchvisions_builder_builds_it(tmp_path, monkeypatch):
    """Our ResNet-50 FPN for COCO weights has torchvision's modules (frozen batch norm, eps 0) and keys."""
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    ours = maskrcnn_resnet50_fpn(weights=None, weights_backbone=None, num_classes=91, progress=False)
    _freeze_batch_norm(ours.backbone.body, eps=0.0)
    path = coco_weights_path("resnet50_fpn")
    path.parent.mkdir(parents=True)
    torch.save(ours.state_dict(), path)  # a benign file of our own, which torchvision loads unchecked
    theirs = maskrcnn_resnet50_fpn(weights=MaskRCNN_ResNet50_FPN_Weights.COCO_V1, progress=False)
    assert ours.state_dict().keys() == theirs.state_dict().keys()
    pairs = list(zip(ours.named_modules(), theirs.named_modules(), strict=True))
    for (name_a, a), (name_b, b) in pairs:
        assert name_a == name_b and type(a) is type(b), name_a
        assert getattr(a, "eps", None) == getattr(b, "eps", None), name_a


def test_a_missing_coco_file_says_where_it_may_go_and_that_it_is_checked(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    path = coco_weights_path("resnet50_fpn")
    with pytest.raises(CheckpointError) as info:
        create_model("resnet50_fpn", 5, init="coco")
    message = str(info.value)
    _one_sentence(message)
    assert message == (
        "COCO weights for resnet50_fpn are not on this machine: torchvision's file "
        "maskrcnn_resnet50_fpn_coco-bf2d0c1e.pth (https://download.pytorch.org/models/"
        f"maskrcnn_resnet50_fpn_coco-bf2d0c1e.pth) may be put at {path} (torchvision's cache, $TORCH_HOME), "
        "where its SHA-256 is checked against its name and it is loaded as weights only, or use --init none "
        "or --init PATH"
    )


@pytest.mark.parametrize("reader", [load_weights, load_state_dict, load_checkpoint])
def test_refusals_do_not_quote_torchs_advice(reader, tmp_path):
    marker = tmp_path / "executed"
    torch.save({"format": "ravencam.maskrcnn/1", "model": {"x": _Exploit(marker)}}, tmp_path / "evil.pt")
    with pytest.raises(CheckpointError) as info:
        reader(tmp_path / "evil.pt")
    _one_sentence(str(info.value))
    assert re.search(r"the Python object [\w.]*open, which loading would call; refused", str(info.value))
    (tmp_path / "junk.pt").write_bytes(b"\x80\x02junk")
    with pytest.raises(CheckpointError, match=r"junk.pt: not a weights-only torch checkpoint") as info:
        reader(tmp_path / "junk.pt")
    _one_sentence(str(info.value))
    assert not marker.exists()
