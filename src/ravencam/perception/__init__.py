"""Perception: datasets, augmentation, torchvision Mask R-CNN build / train / infer, and metrics.

The only package of ravencam that imports torch. Its submodules are imported on first use, so
``import ravencam.perception`` stays cheap until a model is needed:

- :mod:`~ravencam.perception.annotations`: VIA 1.x / 2.x and COCO loaders (no torch)
- :mod:`~ravencam.perception.augment`: flips with laterality swap, Canny blend, jitter, scale, rotation
- :mod:`~ravencam.perception.dataset`: the torch ``Dataset`` in torchvision's target format
- :mod:`~ravencam.perception.models`: ``resnet50_fpn``, ``resnet50_fpn_v2``, ``mobilenet_v3_fpn``
- :mod:`~ravencam.perception.checkpoint`: weights-only checkpoints with classes and preprocessing
- :mod:`~ravencam.perception.train`: fine-tuning, early stopping, resume, torchrun DDP
- :mod:`~ravencam.perception.detector`: :class:`Detector`, a stereo pair in, per-eye detections out
- :mod:`~ravencam.perception.metrics`, :mod:`~ravencam.perception.evaluate`: the paper's and COCO's measures
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "Augment",
    "DetectionDataset",
    "Detector",
    "PerceptionReport",
    "TrainConfig",
    "build_model",
    "create_model",
    "detect_pair",
    "evaluate_detector",
    "load_annotations",
    "train",
]

_WHERE = {
    "load_annotations": "annotations",
    "DetectionDataset": "dataset",
    "Augment": "augment",
    "build_model": "models",
    "create_model": "models",
    "TrainConfig": "train",
    "train": "train",
    "Detector": "detector",
    "detect_pair": "detector",
    "PerceptionReport": "metrics",
    "evaluate_detector": "evaluate",
    "stereo_errors": "stereo",
    "export_checkpoint": "default_model",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f"ravencam.perception.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'ravencam.perception' has no attribute {name!r}")
