"""Mask R-CNN builders: the paper's ResNet-50 FPN, its v2, and a MobileNetV3 FPN for the CPU.

Every builder returns a torchvision :class:`~torchvision.models.detection.MaskRCNN` with heads for our
classes (``num_classes`` counts the background). Initial weights come from torchvision's weights API
(``init="coco"``, from the local cache only: nothing is downloaded; the file's hash is checked and it is
loaded weights-only, see :mod:`ravencam.perception.weights`), from a torchvision-format file
(``init=PATH``) or nowhere (``init="none"``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal
from urllib.parse import urlparse

import torch
from torch import nn
from torchvision.models.detection import (
    FasterRCNN_MobileNet_V3_Large_FPN_Weights,
    MaskRCNN,
    MaskRCNN_ResNet50_FPN_V2_Weights,
    MaskRCNN_ResNet50_FPN_Weights,
    maskrcnn_resnet50_fpn,
    maskrcnn_resnet50_fpn_v2,
)
from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.backbone_utils import mobilenet_backbone
from torchvision.models.detection.faster_rcnn import FastRCNNPredictor, TwoMLPHead
from torchvision.models.detection.keypoint_rcnn import KeypointRCNNHeads, KeypointRCNNPredictor
from torchvision.models.detection.mask_rcnn import MaskRCNNPredictor
from torchvision.ops import MultiScaleRoIAlign
from torchvision.ops import misc as misc_ops

from ravencam.errors import CheckpointError
from ravencam.perception.weights import (
    check_finite,
    first_mismatch,
    load_verified_weights,
    load_weights,
    state_shape,
)

__all__ = [
    "ARCHITECTURES",
    "COCO_WEIGHTS",
    "Preprocess",
    "TIP_KEYPOINT_LAYERS",
    "TrainLayers",
    "add_tip_keypoint",
    "fuse_batch_norm",
    "backbone_stages",
    "has_tip_keypoint",
    "build_model",
    "coco_state_dict",
    "coco_weights_path",
    "create_model",
    "parse_train_layers",
    "load_state_dict",
    "remap_heads",
    "replace_heads",
    "set_trainable_layers",
]

ARCHITECTURES = ("resnet50_fpn", "resnet50_fpn_v2", "mobilenet_v3_fpn")

COCO_WEIGHTS = {
    "resnet50_fpn": MaskRCNN_ResNet50_FPN_Weights.COCO_V1,
    "resnet50_fpn_v2": MaskRCNN_ResNet50_FPN_V2_Weights.COCO_V1,
    # torchvision has no MobileNet Mask R-CNN: its COCO Faster R-CNN fills all but the mask head.
    "mobilenet_v3_fpn": FasterRCNN_MobileNet_V3_Large_FPN_Weights.COCO_V1,
}

TrainLayers = Literal["heads", "all", "tip"] | int

TIP_KEYPOINT_LAYERS = (128, 128, 128, 128)
"""Widths of the jaw-tip keypoint head's 3 × 3 convolutions on 14 × 14 RoI features. torchvision's
person-keypoint head has eight of 512: ten times the work, which a CPU step cannot afford."""


@dataclass(frozen=True)
class Preprocess:
    """What the model does to an image before the backbone; stored in every checkpoint.

    Images are resized so their short side is ``min_size`` px unless the long side would exceed
    ``max_size`` (torchvision's rule), then normalised with ``image_mean`` / ``image_std`` (RGB in [0, 1]).
    """

    min_size: int = 800
    max_size: int = 1333
    image_mean: tuple[float, float, float] = (0.485, 0.456, 0.406)
    image_std: tuple[float, float, float] = (0.229, 0.224, 0.225)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["image_mean"], d["image_std"] = list(self.image_mean), list(self.image_std)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Preprocess:
        return cls(
            min_size=int(d["min_size"]),
            max_size=int(d["max_size"]),
            image_mean=tuple(float(v) for v in d["image_mean"]),  # type: ignore[arg-type]
            image_std=tuple(float(v) for v in d["image_std"]),
        )  # type: ignore[arg-type]


def build_model(
    arch: str,
    num_classes: int,
    *,
    preprocess: Preprocess = Preprocess(),
    weights: Any = None,
    weights_backbone: Any = None,
    **kwargs: Any,
) -> MaskRCNN:
    """A Mask R-CNN of ``arch`` with ``num_classes`` outputs (background included).

    ``weights`` is ``COCO_WEIGHTS[arch]`` or None (tests pass None): with it the model is built at COCO's
    91 classes, loaded from torchvision's cached file by :func:`coco_state_dict` (hash checked, weights
    only; never through torch.hub, which loads a cached file unchecked with ``weights_only=False``), and its
    heads replaced. ``weights_backbone`` must be None: torchvision would load it through torch.hub.
    ``kwargs`` go to :class:`MaskRCNN` (``box_score_thresh``, ``rpn_batch_size_per_image``, …), except
    ``box_head_size``: the width of the box head's two fully connected layers (torchvision's 1024 when
    absent). The box head holds most of a MobileNet model's weights: 256 makes a 22 MB half-precision
    checkpoint instead of 43 MB. A head of another width starts fresh, also from COCO weights. And
    ``tip_keypoint`` (bool, default False): add the jaw-tip keypoint branch (:func:`add_tip_keypoint`);
    a checkpoint's ``model_kwargs`` carry it, so a model rebuilds with or without it as it was trained.
    """
    if arch not in ARCHITECTURES:
        raise CheckpointError(f"unknown architecture {arch!r}; known: {', '.join(ARCHITECTURES)}")
    box_head_size = kwargs.pop("box_head_size", None)
    tip_keypoint = bool(kwargs.pop("tip_keypoint", False))
    if box_head_size is not None and (not isinstance(box_head_size, int) or box_head_size < 1):
        raise CheckpointError(f"box_head_size = {box_head_size!r} must be a positive integer")
    if box_head_size is not None and arch == "resnet50_fpn_v2":
        raise CheckpointError("box_head_size: resnet50_fpn_v2 has a convolutional box head of fixed width")
    if num_classes < 2:
        raise CheckpointError(f"num_classes = {num_classes} must be ≥ 2 (background and one class)")
    if weights is not None and weights is not COCO_WEIGHTS[arch]:
        raise CheckpointError(f"weights {weights} are not {arch}'s COCO weights {COCO_WEIGHTS[arch]}")
    if weights_backbone is not None:
        raise CheckpointError("weights_backbone is not supported: torchvision would load it unchecked")
    kw = dict(
        min_size=preprocess.min_size,
        max_size=preprocess.max_size,
        image_mean=list(preprocess.image_mean),
        image_std=list(preprocess.image_std),
        **kwargs,
    )
    n_build = 91 if weights is not None else num_classes
    if arch == "resnet50_fpn":
        model = maskrcnn_resnet50_fpn(
            weights=None, weights_backbone=None, num_classes=n_build, progress=False, **kw
        )
    elif arch == "resnet50_fpn_v2":
        model = maskrcnn_resnet50_fpn_v2(
            weights=None, weights_backbone=None, num_classes=n_build, progress=False, **kw
        )
    else:
        model = _maskrcnn_mobilenet_v3(weights is not None, n_build, kw)
    if weights is not None:
        _load_coco(model, arch)
    if box_head_size is not None and box_head_size != model.roi_heads.box_head.fc7.out_features:
        in_features = model.roi_heads.box_head.fc6.in_features
        model.roi_heads.box_head = TwoMLPHead(in_features, box_head_size)
        model.roi_heads.box_predictor = FastRCNNPredictor(box_head_size, n_build)
    if n_build != num_classes:
        replace_heads(model, num_classes)
    if tip_keypoint:
        add_tip_keypoint(model)
    set_trainable_layers(model, "all")
    return model


def add_tip_keypoint(model: MaskRCNN) -> None:
    """Add a one-keypoint branch (the grasper's jaw tip) to the RoI heads, beside the mask branch.

    torchvision's RoIHeads runs it like Keypoint R-CNN's: on the positive proposals in training (its
    ``loss_keypoint``, cross-entropy over a 56 × 56 heatmap of each box; objects without a visible tip
    carry visibility 0 and add nothing), on the final detections at inference (``keypoints`` ``(N, 1, 3)``).
    """
    heads = model.roi_heads
    names = (
        list(heads.mask_roi_pool.featmap_names) if heads.mask_roi_pool is not None else ["0", "1", "2", "3"]
    )
    heads.keypoint_roi_pool = MultiScaleRoIAlign(featmap_names=names, output_size=14, sampling_ratio=2)
    channels = model.backbone.out_channels
    heads.keypoint_head = KeypointRCNNHeads(channels, TIP_KEYPOINT_LAYERS)
    heads.keypoint_predictor = KeypointRCNNPredictor(TIP_KEYPOINT_LAYERS[-1], 1)


def has_tip_keypoint(model: MaskRCNN) -> bool:
    """Whether ``model`` has the jaw-tip keypoint branch."""
    return bool(model.roi_heads.has_keypoint())


def _maskrcnn_mobilenet_v3(trained: bool, num_classes: int, kw: dict) -> MaskRCNN:
    # As torchvision's fasterrcnn_mobilenet_v3_large_fpn, plus the standard mask branch.
    norm_layer = misc_ops.FrozenBatchNorm2d if trained else nn.BatchNorm2d
    backbone = mobilenet_backbone(
        backbone_name="mobilenet_v3_large",
        weights=None,
        fpn=True,
        norm_layer=norm_layer,
        trainable_layers=6,
    )
    anchor_sizes = ((32, 64, 128, 256, 512),) * 3
    anchors = AnchorGenerator(anchor_sizes, ((0.5, 1.0, 2.0),) * len(anchor_sizes))
    kw = {"rpn_score_thresh": 0.05, **kw}
    return MaskRCNN(backbone, num_classes=num_classes, rpn_anchor_generator=anchors, **kw)


def _load_coco(model: MaskRCNN, arch: str) -> None:
    """Fill ``model`` (built at 91 classes) with torchvision's COCO weights of ``arch``, as its builders do."""
    if arch == "resnet50_fpn":
        # torchvision builds a COCO-trained ResNet with frozen batch norm, eps 0 for these weights
        _freeze_batch_norm(model.backbone.body, eps=0.0)
    path = coco_weights_path(arch)
    state = coco_state_dict(arch)
    missing, unexpected = model.load_state_dict(state, strict=False)
    # torchvision has no MobileNet Mask R-CNN: its Faster R-CNN weights leave the mask head fresh
    allowed = "roi_heads.mask_" if arch == "mobilenet_v3_fpn" else None
    if unexpected or any(allowed is None or not k.startswith(allowed) for k in missing):
        raise CheckpointError(
            f"{path}: the COCO weights do not fit the {arch} Mask R-CNN "
            f"(missing {missing[:3]}, unexpected {unexpected[:3]})"
        )


def fuse_batch_norm(model: nn.Module) -> int:
    """Fold every BatchNorm that follows a convolution into that convolution's weights, for inference
    (the same arithmetic in fewer passes over memory: the shipped model's 46 BatchNorms took 10–15 % of a
    CPU detection, ``bench/default_model.py``); returns how many were folded. The model must be in eval
    mode and is not trainable afterwards."""
    from torch.nn.utils.fusion import fuse_conv_bn_weights
    from torchvision.ops.misc import FrozenBatchNorm2d

    if model.training:
        raise CheckpointError("fuse_batch_norm: put the model in eval mode first (it is for inference)")
    folded = 0
    for parent in model.modules():
        names = list(parent._modules)
        for a, b in zip(names, names[1:]):
            conv, norm = parent._modules[a], parent._modules[b]
            if not (isinstance(conv, nn.Conv2d) and isinstance(norm, (nn.BatchNorm2d, FrozenBatchNorm2d))):
                continue
            if norm.running_mean is None:  # a BatchNorm without running statistics cannot be folded
                continue
            weight, bias = fuse_conv_bn_weights(
                conv.weight, conv.bias, norm.running_mean, norm.running_var, norm.eps, norm.weight, norm.bias
            )
            conv.weight, conv.bias = weight, bias
            parent._modules[b] = nn.Identity()
            folded += 1
    return folded


def _freeze_batch_norm(module: nn.Module, eps: float) -> None:
    for name, child in module.named_children():
        if isinstance(child, nn.BatchNorm2d):
            setattr(module, name, misc_ops.FrozenBatchNorm2d(child.num_features, eps=eps))
        else:
            _freeze_batch_norm(child, eps)


def replace_heads(model: MaskRCNN, num_classes: int) -> None:
    """New box and mask predictors for ``num_classes`` (background included), freshly initialised."""
    box = model.roi_heads.box_predictor
    model.roi_heads.box_predictor = FastRCNNPredictor(box.cls_score.in_features, num_classes)
    mask = model.roi_heads.mask_predictor
    model.roi_heads.mask_predictor = MaskRCNNPredictor(
        mask.conv5_mask.in_channels, mask.conv5_mask.out_channels, num_classes
    )


def backbone_stages(model: MaskRCNN) -> list[list[nn.Module]]:
    """The backbone body's stages from the input on (ResNet: stem, layer1…4; MobileNetV3: its strided
    blocks), the units ``--train-layers N`` counts from the output end."""
    body = model.backbone.body
    if hasattr(body, "layer1"):
        return [[body.conv1, body.bn1]] + [[getattr(body, f"layer{i}")] for i in range(1, 5)]
    blocks = list(body.children())
    starts = [0] + [i for i, b in enumerate(blocks) if getattr(b, "_is_cn", False)]
    ends = starts[1:] + [len(blocks)]
    return [blocks[a:b] for a, b in zip(starts, ends) if b > a]


def set_trainable_layers(model: MaskRCNN, layers: TrainLayers) -> None:
    """Choose what trains: ``"heads"`` (the paper: FPN, RPN and ROI heads; the backbone body frozen),
    ``"all"``, ``N`` — the heads and the last ``N`` backbone stages — or ``"tip"``: the jaw-tip keypoint
    branch alone, a warm-up for a fresh branch on a trained model (docs/model-card.md) so that its first,
    large gradients cannot disturb the trained weights."""
    if layers == "tip":
        if not has_tip_keypoint(model):
            raise CheckpointError(
                "--train-layers tip: the model has no jaw-tip keypoint branch; add --tip-keypoint"
            )
        for name, p in model.named_parameters():
            p.requires_grad_(name.startswith(("roi_heads.keypoint_head.", "roi_heads.keypoint_predictor.")))
        return
    stages = backbone_stages(model)
    n = {"heads": 0, "all": len(stages)}.get(layers, layers)  # type: ignore[call-overload]
    if not isinstance(n, int) or not 0 <= n <= len(stages):
        raise CheckpointError(f"--train-layers {layers!r}: use heads, all, tip or 0..{len(stages)}")
    for p in model.parameters():
        p.requires_grad_(True)
    for stage in stages[: len(stages) - n]:
        for module in stage:
            for p in module.parameters():
                p.requires_grad_(False)


def parse_train_layers(text: str) -> TrainLayers:
    """``heads``, ``all`` or a non-negative integer, as typed on the command line."""
    if text in ("heads", "all", "tip"):
        return text  # type: ignore[return-value]
    if text.isdigit():
        return int(text)
    raise CheckpointError(f"--train-layers {text!r}: use heads, all, tip or a number of backbone stages")


def coco_weights_path(arch: str) -> Path:
    """Where torchvision's weights API looks for the COCO weights of ``arch`` (its hub cache)."""
    url = COCO_WEIGHTS[arch].url
    return Path(torch.hub.get_dir()) / "checkpoints" / Path(urlparse(url).path).name


def coco_state_dict(arch: str) -> dict[str, torch.Tensor]:
    """torchvision's COCO weights of ``arch`` from its cache: hash checked, loaded weights-only.

    Raises:
        CheckpointError: the file is not on this machine, its SHA-256 differs from the prefix in its
            name, or it holds anything but tensors (one sentence each).
    """
    return load_verified_weights(_coco_file(arch), what=f"COCO weights for {arch}")


def _coco_file(arch: str) -> Path:
    path = coco_weights_path(arch)
    if not path.is_file():
        raise CheckpointError(
            f"COCO weights for {arch} are not on this machine: torchvision's file {path.name} "
            f"({COCO_WEIGHTS[arch].url}) may be put at {path} (torchvision's cache, $TORCH_HOME), where "
            "its SHA-256 is checked against its name and it is loaded as weights only, "
            "or use --init none or --init PATH"
        )
    return path


def create_model(
    arch: str,
    num_classes: int,
    *,
    init: str = "none",
    preprocess: Preprocess = Preprocess(),
    class_ids: Sequence[str] | None = None,
    **kwargs: Any,
) -> MaskRCNN:
    """Build a model for training from ``init``: ``"coco"``, ``"none"`` or the path of a
    torchvision-format checkpoint (a state dict, or a dict with one under ``"model"``, as torchvision's
    reference scripts and ravencam write).

    From a PATH the heads are kept when they fit, replaced (fresh) when the class count differs; from a
    ravencam checkpoint whose classes are ``class_ids`` in another order they are reordered by id, and
    replaced when the ids differ.
    """
    if arch not in ARCHITECTURES:
        raise CheckpointError(f"unknown architecture {arch!r}; known: {', '.join(ARCHITECTURES)}")
    if init == "none":
        return build_model(arch, num_classes, preprocess=preprocess, **kwargs)
    if init == "coco":
        _coco_file(arch)  # a missing file is refused before the model is built
        return build_model(arch, num_classes, preprocess=preprocess, weights=COCO_WEIGHTS[arch], **kwargs)
    state, stored_ids = load_state_dict(Path(init))
    key = "roi_heads.box_predictor.cls_score.weight"
    if key not in state:
        raise CheckpointError(f"{init}: not a torchvision Mask R-CNN state dict (no {key})")
    same_set = stored_ids is not None and class_ids is not None and sorted(stored_ids) == sorted(class_ids)
    if same_set and tuple(stored_ids) != tuple(class_ids):
        state = remap_heads(state, stored_ids, class_ids)
    model = build_model(arch, int(state[key].shape[0]), preprocess=preprocess, **kwargs)
    try:
        # a model with the tip keypoint branch starts it fresh from a checkpoint trained without it
        missing, unexpected = model.load_state_dict(state, strict=False)
        if unexpected or any(not k.startswith("roi_heads.keypoint_") for k in missing):
            raise RuntimeError(f"missing keys {missing[:3]}, unexpected keys {unexpected[:3]}")
    except RuntimeError as err:
        found = state_shape(state)
        hint = f"; pass --arch {found.arch}" if found.arch in ARCHITECTURES and found.arch != arch else ""
        raise CheckpointError(
            f"{init}: its weights are a {found.describe()} and do not fit a {arch} Mask R-CNN "
            f"({first_mismatch(err)}){hint}"
        ) from err
    known_other = stored_ids is not None and class_ids is not None and not same_set
    if int(state[key].shape[0]) != num_classes or known_other:
        replace_heads(model, num_classes)
    return model


def remap_heads(
    state: dict[str, torch.Tensor], old_ids: Sequence[str], new_ids: Sequence[str]
) -> dict[str, torch.Tensor]:
    """The predictor rows of ``state`` reordered from class order ``old_ids`` to ``new_ids`` (the same
    ids); label 0, the background, stays first and each class keeps its 4 box deltas."""
    order = [0] + [list(old_ids).index(cid) + 1 for cid in new_ids]  # new label j ← old label order[j]
    idx = torch.tensor(order)
    out = dict(state)
    for key in (
        "roi_heads.box_predictor.cls_score.weight",
        "roi_heads.box_predictor.cls_score.bias",
        "roi_heads.mask_predictor.mask_fcn_logits.weight",
        "roi_heads.mask_predictor.mask_fcn_logits.bias",
    ):
        out[key] = state[key][idx]
    box_idx = (idx[:, None] * 4 + torch.arange(4)).reshape(-1)
    for key in ("roi_heads.box_predictor.bbox_pred.weight", "roi_heads.box_predictor.bbox_pred.bias"):
        out[key] = state[key][box_idx]
    return out


def load_state_dict(path: Path) -> tuple[dict[str, torch.Tensor], tuple[str, ...] | None]:
    """A state dict from ``path`` (bare, or under ``"model"``), loaded without executing code, and the
    class ids it was trained on when the file says (a ravencam checkpoint's ``classes``)."""
    obj = load_weights(path)
    ids = None
    if isinstance(obj, dict) and isinstance(obj.get("model"), dict):
        classes = obj.get("classes")
        if isinstance(classes, list) and all(isinstance(c, dict) and "id" in c for c in classes):
            ids = tuple(c["id"] for c in classes)
        obj = obj["model"]
    if not isinstance(obj, dict) or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise CheckpointError(f"{path}: holds no state dict of tensors")
    check_finite(obj, path)
    return obj, ids
