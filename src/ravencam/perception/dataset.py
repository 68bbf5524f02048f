"""The torch ``Dataset`` of annotated images, in torchvision's detection target format."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import torch
from pycocotools import mask as mask_utils
from torch.utils.data import Dataset

from ravencam.errors import DatasetError
from ravencam.perception.annotations import AnnotatedImage, Annotations, Instance
from ravencam.perception.augment import Augment, Sample, boxes_from_masks

__all__ = ["DetectionDataset", "collate", "decode_rle", "instance_mask", "load_sample", "read_rgb"]


def decode_rle(rle: dict[str, Any]) -> np.ndarray:
    """A COCO RLE (``counts`` bytes, str or a list) as an ``(H, W)`` uint8 mask."""
    if isinstance(rle["counts"], list):
        rle = mask_utils.frPyObjects(rle, *rle["size"])
    elif isinstance(rle["counts"], str):
        rle = {"size": rle["size"], "counts": rle["counts"].encode("ascii")}
    with warnings.catch_warnings():  # pycocotools' C extension predates numpy 2's __array__(copy=)
        warnings.simplefilter("ignore", DeprecationWarning)
        return mask_utils.decode(rle).astype(np.uint8)


def read_rgb(path: Any) -> np.ndarray:
    """An image file as ``(H, W, 3)`` uint8 RGB; grayscale is expanded, 16-bit scaled to 8 bits, alpha
    dropped. Unreadable files raise DatasetError."""
    from ravencam.sources.images import read_image  # the one image reader

    return read_image(path, DatasetError)


def instance_mask(inst: Instance, height: int, width: int) -> np.ndarray:
    """The ``(H, W)`` uint8 binary mask of one annotated object."""
    if inst.polygons:
        rles = mask_utils.frPyObjects([list(p) for p in inst.polygons], height, width)
        return decode_rle(mask_utils.merge(rles))
    if inst.rle is not None:
        return decode_rle(inst.rle)
    mask = np.zeros((height, width), dtype=np.uint8)
    x1, y1, x2, y2 = inst.rect  # type: ignore[misc]
    mask[max(0, round(y1)) : max(0, round(y2)), max(0, round(x1)) : max(0, round(x2))] = 1
    return mask


def load_sample(image: AnnotatedImage, classes_index: dict[str, int]) -> Sample:
    """Read one image and rasterise its objects (crowd regions are left out of training targets)."""
    rgb = read_rgb(image.path)
    h, w = rgb.shape[:2]
    if image.width is not None and (image.width, image.height) != (w, h):
        raise DatasetError(
            f"{image.path}: image is {w} × {h} px but the annotations say {image.width} × {image.height}"
        )
    insts = [i for i in image.instances if not i.iscrowd]
    masks = np.stack([instance_mask(i, h, w) for i in insts]) if insts else np.zeros((0, h, w), np.uint8)
    labels = np.array([classes_index[i.label] for i in insts], dtype=np.int64)
    points = np.array(
        [i.point if i.point is not None else (np.nan, np.nan) for i in insts], dtype=np.float64
    ).reshape(-1, 2)
    keep = masks.reshape(len(masks), h * w).any(axis=1)  # a polygon entirely outside the image
    return Sample(image=rgb, masks=masks[keep], labels=labels[keep], points=points[keep])


class DetectionDataset(Dataset):
    """Annotated images as ``(image, target)`` pairs for torchvision's Mask R-CNN.

    ``image`` is ``(3, H, W)`` float32 in [0, 1]; ``target`` holds ``boxes`` ``(N, 4)`` float32 px,
    ``labels`` ``(N,)`` int64 (1-based, class order of ``annotations.classes``), ``masks`` ``(N, H, W)``
    uint8, ``points`` ``(N, 2)`` float32 px (NaN where absent) and ``image_id`` (the index).

    Args:
        annotations: loaded annotation file(s).
        augment: training augmentation, or None for evaluation.
        seed: seed of the augmentation; item ``i`` of epoch ``e`` draws from ``(seed, e, i)``, so runs
            repeat, workers do not share streams, and a resumed run sees fresh draws.
    """

    def __init__(self, annotations: Annotations, augment: Augment | None = None, seed: int = 0) -> None:
        self.annotations = annotations
        self.images = annotations.images
        self.augment = augment
        self.seed = seed
        self.epoch = 0
        self.index = {cid: annotations.classes.index_of(cid) for cid in annotations.classes.ids}

    def __len__(self) -> int:
        return len(self.images)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def sample(self, i: int) -> Sample:
        s = load_sample(self.images[i], self.index)
        if self.augment is not None:
            s = self.augment(s, np.random.default_rng((self.seed, self.epoch, i)))
        return s

    def __getitem__(self, i: int) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        s = self.sample(i)
        image = torch.from_numpy(np.ascontiguousarray(s.image)).permute(2, 0, 1).float().div_(255.0)
        boxes = boxes_from_masks(s.masks)
        keep = (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
        target = {
            "boxes": torch.from_numpy(boxes[keep]).reshape(-1, 4),
            "labels": torch.from_numpy(s.labels[keep]),
            "masks": torch.from_numpy(np.ascontiguousarray(s.masks[keep])),
            "points": torch.from_numpy(s.points[keep].astype(np.float32)).reshape(-1, 2),
            "image_id": torch.tensor(i),
        }
        return image, target


def collate(batch: list) -> tuple[list, list]:
    """Batch as lists (images differ in size and object count)."""
    images, targets = zip(*batch)
    return list(images), list(targets)
