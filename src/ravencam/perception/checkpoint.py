"""ravencam checkpoints: weights plus what is needed to use them (architecture, classes, preprocessing).

A checkpoint is a plain dict of strings, numbers, lists and tensors, written atomically (a temporary file
in the same folder, then ``os.replace``) and read with ``torch.load(weights_only=True)``: loading one never
executes code. ``model`` is a torchvision state dict, so the file also serves as ``--init PATH``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torchvision.models.detection import MaskRCNN

from ravencam.config import ClassList, ObjectClass
from ravencam.errors import CheckpointError
from ravencam.perception.models import ARCHITECTURES, Preprocess, build_model, remap_heads
from ravencam.perception.weights import StateShape, check_finite, first_mismatch, load_weights, state_shape

__all__ = [
    "CHECKPOINT_FORMAT",
    "checkpoint_classes",
    "load_checkpoint",
    "model_from_checkpoint",
    "remap_classes",
    "save_checkpoint",
    "save_checkpoint_dict",
]

CHECKPOINT_FORMAT = "ravencam.maskrcnn/1"


def save_checkpoint(
    path: str | Path,
    model: MaskRCNN,
    *,
    arch: str,
    classes: ClassList,
    preprocess: Preprocess,
    model_kwargs: dict[str, Any] | None = None,
    train: dict[str, Any] | None = None,
) -> Path:
    """Write ``model`` and its metadata to ``path`` atomically; ``train`` holds resumable training state."""
    path = Path(path)
    state = {
        "format": CHECKPOINT_FORMAT,
        "arch": arch,
        "classes": [c.model_dump() for c in classes.classes],
        "preprocess": preprocess.to_dict(),
        "model_kwargs": dict(model_kwargs or {}),
        "model": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "train": train or {},
    }
    return save_checkpoint_dict(path, state)


def save_checkpoint_dict(path: str | Path, state: dict[str, Any]) -> Path:
    """Write a checkpoint dict (as :func:`save_checkpoint` builds it) to ``path`` atomically.

    A checkpoint of the run replaces the previous one (``last.pt`` each epoch); a link at ``path`` is
    refused, and a full disk or a bad name is one :class:`~ravencam.errors.OutputError` sentence.
    """
    from ravencam.outputs import atomic_output, writing

    with (
        atomic_output(path, "wb", what="checkpoint", overwrite=True, parents=True) as f,
        writing(path, what="checkpoint"),
    ):
        torch.save(state, f)
    return Path(path)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read and check a ravencam checkpoint (no code runs: ``weights_only=True``).

    Besides the format and architecture, the weights are checked against what the file says they are
    (architecture, class count, box-head width) and for NaN or infinite values, so a damaged or
    assembled file is refused here, naming it, rather than detecting nothing later.
    """
    path = Path(path)
    ckpt = load_weights(path)
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        found = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise CheckpointError(
            f"{path}: not a ravencam checkpoint (format {found!r}, expected "
            f"{CHECKPOINT_FORMAT!r}); a bare torchvision state dict goes to --init PATH"
        )
    if ckpt.get("arch") not in ARCHITECTURES:
        raise CheckpointError(
            f"{path}: unknown architecture {ckpt.get('arch')!r}; known: {', '.join(ARCHITECTURES)}"
        )
    state = ckpt.get("model")
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise CheckpointError(f"{path}: the checkpoint holds no state dict of tensors under 'model'")
    classes = ckpt.get("classes")
    if not isinstance(classes, list) or not all(isinstance(c, dict) and "id" in c for c in classes):
        raise CheckpointError(f"{path}: the checkpoint's 'classes' is not a list of classes with ids")
    check_finite(state, path)
    found, expected = state_shape(state), _described_shape(ckpt)
    if (
        found.arch != expected.arch
        or found.classes != expected.classes
        or (
            found.box_head is not None
            and expected.box_head is not None
            and found.box_head != expected.box_head
        )
    ):
        raise CheckpointError(
            f"{path}: its weights are a {found.describe()}, but the checkpoint says {expected.describe()}; "
            "the file was altered or assembled from two models"
        )
    return ckpt


def _described_shape(ckpt: dict[str, Any]) -> StateShape:
    """What a checkpoint's metadata says its weights are (architecture, classes, box-head width)."""
    arch = ckpt["arch"]
    width = (ckpt.get("model_kwargs") or {}).get("box_head_size", 1024)
    return StateShape(arch, len(ckpt["classes"]), None if arch == "resnet50_fpn_v2" else width)


def checkpoint_classes(ckpt: dict[str, Any]) -> ClassList:
    """The class list a checkpoint was trained with."""
    return ClassList(classes=tuple(ObjectClass(**c) for c in ckpt["classes"]))


def remap_classes(state: dict[str, torch.Tensor], old: ClassList, new: ClassList) -> dict[str, torch.Tensor]:
    """The predictor rows of ``state`` reordered from class list ``old`` to ``new`` (same ids, any order).

    Fails, showing both lists, when the ids differ.
    """
    if sorted(old.ids) != sorted(new.ids):
        raise CheckpointError(
            f"the checkpoint's classes {list(old.ids)} differ from the configured classes "
            f"{list(new.ids)}; retrain, or configure the checkpoint's list"
        )
    return remap_heads(state, old.ids, new.ids)


def model_from_checkpoint(
    ckpt: dict[str, Any], classes: ClassList | None = None, **kwargs: Any
) -> tuple[MaskRCNN, ClassList, Preprocess]:
    """Rebuild the model of a checkpoint. With ``classes`` given and ordered differently from the
    checkpoint's, the heads are remapped by class id; different ids fail with both lists shown.
    ``kwargs`` override the stored MaskRCNN options (score thresholds, NMS)."""
    stored = checkpoint_classes(ckpt)
    state = ckpt["model"]
    if classes is not None and classes.ids != stored.ids:
        state = remap_classes(state, stored, classes)
    else:
        classes = stored
    preprocess = Preprocess.from_dict(ckpt["preprocess"])
    model = build_model(
        ckpt["arch"],
        len(classes.ids) + 1,
        preprocess=preprocess,
        **{**ckpt.get("model_kwargs", {}), **kwargs},
    )
    try:
        model.load_state_dict(state)
    except RuntimeError as err:
        expected = _described_shape(ckpt)._replace(classes=len(classes.ids))
        raise CheckpointError(
            f"the checkpoint's weights are a {state_shape(state).describe()} and do not fit the "
            f"{expected.describe()} it describes ({first_mismatch(err)})"
        ) from err
    return model, classes, preprocess
