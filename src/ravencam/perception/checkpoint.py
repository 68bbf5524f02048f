"""ravencam checkpoints: weights plus what is needed to use them (architecture, classes, preprocessing).

A checkpoint is a plain dict of strings, numbers, lists and tensors, written atomically (a temporary file
in the same folder, then ``os.replace``) and read with ``torch.load(weights_only=True)``: loading one never
executes code. ``model`` is a torchvision state dict, so the file also serves as ``--init PATH``.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import torch
from torchvision.models.detection import MaskRCNN

from ravencam.config import ClassList, ObjectClass
from ravencam.errors import CheckpointError
from ravencam.perception.models import ARCHITECTURES, Preprocess, build_model, remap_heads
from ravencam.perception.weights import load_weights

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
    """Write a checkpoint dict (as :func:`save_checkpoint` builds it) to ``path`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(state, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read and check a ravencam checkpoint (no code runs: ``weights_only=True``)."""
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
    return ckpt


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
        raise CheckpointError(
            f"checkpoint weights do not fit a {ckpt['arch']} model: {str(err).splitlines()[0]}"
        ) from err
    return model, classes, preprocess
