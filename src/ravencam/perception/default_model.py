"""The model that ships inside the package, and how a training run becomes such a file.

The default model is a MobileNetV3 Mask R-CNN trained on ravencam's synthetic dry-lab scenes only
(docs/model-card.md: data, recipe, figures). It is what ``ravencam propose LEFT RIGHT``, ``ravencam
drive`` and ``ravencam demo`` use when no ``--weights`` are given. It has never seen a real endoscope
image: on real images, train on your own (docs/perception.md). Finding the file imports no torch.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

from ravencam.errors import CheckpointError

__all__ = ["DEFAULT_MODEL_FILE", "default_model_path", "export_checkpoint"]

DEFAULT_MODEL_FILE = "synthetic-mobilenet-v3.pt"


def default_model_path() -> Path:
    """Where the shipped checkpoint lies (inside the installed package).

    Raises:
        CheckpointError: the file is missing (a source tree or wheel built without it).
    """
    path = Path(str(resources.files("ravencam") / "data" / "models" / DEFAULT_MODEL_FILE))
    if not path.is_file():
        raise CheckpointError(
            f"the default model {path} is missing from this installation; give --weights W "
            "(a checkpoint from `ravencam train`), or rebuild it with `make model`"
        )
    return path


def export_checkpoint(
    source: str | Path, target: str | Path, *, half: bool = True, provenance: dict[str, Any] | None = None
) -> Path:
    """Write a deployable copy of the ravencam checkpoint ``source`` to ``target``.

    The copy keeps the weights and what is needed to use them (architecture, classes, preprocessing,
    model options) and drops the optimiser state; with ``half`` its floating-point tensors are stored
    in half precision (loading casts them back to float32; detections change by far less than a pixel).
    ``provenance`` (JSON-ready: data, recipe, figures) is stored under ``train.provenance``.
    """
    import torch

    from ravencam.perception.checkpoint import load_checkpoint, save_checkpoint_dict

    ckpt = load_checkpoint(source)
    if not all(isinstance(v, torch.Tensor) for v in ckpt["model"].values()):
        raise CheckpointError(f"{source}: its model entry is not a state dict of tensors")
    state = {k: (v.half() if half and v.is_floating_point() else v) for k, v in ckpt["model"].items()}
    train = {k: v for k, v in ckpt.get("train", {}).items() if k != "optimizer"}
    if provenance is not None:
        train["provenance"] = provenance
    return save_checkpoint_dict(target, {**ckpt, "model": state, "train": train})
