"""Reading weight files without running code: ``torch.load(weights_only=True)`` and torchvision's hashes.

A pickle can hold any Python call, run when it is loaded. Every weight file ravencam reads (its
checkpoints, ``--init PATH``, torchvision's cached COCO weights) goes through :func:`load_weights`, which
loads tensors and plain containers only and refuses anything else in one sentence. torchvision's COCO files
are also checked against the SHA-256 prefix their names carry (``…_coco-bf2d0c1e.pth``), the check
torch.hub makes only when it downloads: a damaged, truncated or swapped file in the cache is refused.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

import torch

from ravencam.errors import CheckpointError

__all__ = [
    "HASH_PREFIX",
    "StateShape",
    "check_finite",
    "expected_hash_prefix",
    "file_sha256",
    "first_mismatch",
    "load_verified_weights",
    "load_weights",
    "state_shape",
]

HASH_PREFIX = re.compile(r"-([a-f0-9]{8,64})\.")  # torch.hub's naming convention (its HASH_REGEX)

_TORCH_ADVICE = ("Weights only load failed", "Please file an issue", "Check the documentation", "In PyTorch")


def _reason(err: BaseException) -> str:
    """What went wrong in unpickling, without torch's advice to retry with ``weights_only=False``."""
    text = str(err)
    blocked = re.search(r"GLOBAL ([\w.]+)", text)
    if blocked:
        return f"it holds the Python object {blocked.group(1)}, which loading would call; refused"
    unpickler = re.search(r"WeightsUnpickler error:\s*(.+)", text, re.DOTALL)
    lines = (unpickler.group(1) if unpickler else text).splitlines()
    core = [ln.strip() for ln in lines if ln.strip() and not ln.strip().startswith(_TORCH_ADVICE)]
    return (core[0] if core else "unreadable").rstrip(".")


def load_weights(path: str | Path, *, what: str = "checkpoint") -> Any:
    """The object in the torch file ``path``, loaded with ``weights_only=True`` onto the CPU: no code runs.

    Raises:
        CheckpointError: the file is missing, or is not a weights-only torch file (a pickle holding other
            objects, a damaged zip, not torch at all), in one sentence naming the file.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such {what} file")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # unpickling fails in many ways on a foreign or damaged file
        raise CheckpointError(
            f"{path}: not a weights-only torch {what} ({type(err).__name__}: {_reason(err)})"
        ) from err


def expected_hash_prefix(name: str) -> str | None:
    """The SHA-256 prefix a torchvision weight file's name carries (``…-bf2d0c1e.pth`` → ``bf2d0c1e``)."""
    match = HASH_PREFIX.search(name)
    return match.group(1) if match else None


def file_sha256(path: Path, chunk_bytes: int = 1 << 20) -> str:
    """The hex SHA-256 of the file ``path``, read in chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk_bytes):
            digest.update(block)
    return digest.hexdigest()


def load_verified_weights(path: str | Path, *, what: str) -> dict[str, torch.Tensor]:
    """The state dict in torchvision's weight file ``path``, after checking the hash its name carries.

    The file's SHA-256 must start with the hex digits after the last ``-`` of its name (torch.hub's
    convention); then it is loaded as :func:`load_weights` does.

    Raises:
        CheckpointError: the name carries no hash, the hash differs, the file is not weights-only, or it
            holds no state dict of tensors.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such {what} file")
    prefix = expected_hash_prefix(path.name)
    if prefix is None:
        raise CheckpointError(f"{path}: the {what} file's name carries no hash to check it by")
    try:
        actual = file_sha256(path)
    except OSError as err:
        raise CheckpointError(f"{path}: cannot read the {what} file ({err.strerror or err})") from err
    if not actual.startswith(prefix):
        raise CheckpointError(
            f"{path}: refused, its SHA-256 starts {actual[: len(prefix)]} where its name says {prefix}, "
            f"so it is not torchvision's {what} file (damaged or replaced; delete it)"
        )
    state = load_weights(path, what=f"{what} file")
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise CheckpointError(f"{path}: the {what} file holds no state dict of tensors")
    check_finite(state, path)
    return state


def check_finite(state: Mapping[str, torch.Tensor], source: str | Path) -> None:
    """Refuse a state dict with a NaN or infinite weight (a diverged run's weights detect nothing).

    Raises:
        CheckpointError: naming ``source``, the first such tensor and how many of its values are bad.
    """
    for key, tensor in state.items():
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            bad = int((~torch.isfinite(tensor)).sum())
            raise CheckpointError(
                f"{source}: the weights are damaged, {key} holds {bad} of {tensor.numel()} values that are "
                "NaN or infinite (a diverged training run?), and would detect nothing"
            )


class StateShape(NamedTuple):
    """What a Mask R-CNN state dict is, read from its keys and shapes alone."""

    arch: str  # one of the architectures, or "unknown"
    classes: int | None  # object classes, background not counted
    box_head: int | None  # width of the box head's fully connected layers (None: convolutional or absent)

    def describe(self) -> str:
        classes = "an unknown number of classes" if self.classes is None else f"{self.classes} classes"
        head = f", box head {self.box_head}" if self.box_head is not None else ""
        return f"{self.arch} with {classes}{head}"


def state_shape(state: Mapping[str, torch.Tensor]) -> StateShape:
    """The architecture, class count and box-head width a state dict's tensors have."""
    if any(k.startswith("roi_heads.box_head.0.") for k in state):
        arch = "resnet50_fpn_v2"
    elif "backbone.body.layer1.0.conv1.weight" in state:
        arch = "resnet50_fpn"
    elif "backbone.body.0.0.weight" in state:
        arch = "mobilenet_v3_fpn"
    else:
        arch = "unknown"
    score = state.get("roi_heads.box_predictor.cls_score.weight")
    fc7 = state.get("roi_heads.box_head.fc7.weight")
    return StateShape(
        arch,
        None if score is None else int(score.shape[0]) - 1,
        None if fc7 is None else int(fc7.shape[0]),
    )


def first_mismatch(err: BaseException) -> str:
    """The first problem of a ``load_state_dict`` error, past torch's "Error(s) in loading…" heading."""
    lines = [ln.strip() for ln in str(err).splitlines() if ln.strip()]
    detail = [ln for ln in lines if not ln.startswith("Error(s) in loading state_dict")]
    text = (detail or lines or ["weights do not fit"])[0]
    return re.sub(r"torch\.Size\((\[[^\]]*\])\)", r"\1", text).rstrip(".")
