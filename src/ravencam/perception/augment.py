"""Training augmentation on numpy samples: flips that swap laterality, Canny blending, colour jitter,
scale and small rotations.

A :class:`Sample` holds an RGB image, one binary mask per object, the objects' labels and optional
reference points. Geometric steps move the image, the masks and the points with one transform; boxes are
never transformed, they are recomputed from the masks (:func:`boxes_from_masks`), so masks, boxes and
points always agree. Objects whose mask leaves the image are dropped.

Coordinates are continuous pixels: pixel ``(i, j)`` covers ``[j, j+1) × [i, i+1)``, so a mask spanning
columns 3..5 has box x1 = 3, x2 = 6, and a horizontal flip maps x to ``W - x``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from ravencam.config import ClassList

__all__ = [
    "Augment",
    "Sample",
    "affine",
    "boxes_from_masks",
    "canny_blend",
    "color_jitter",
    "hflip",
    "laterality_swap",
]


@dataclass(frozen=True)
class Sample:
    """One training image.

    ``image`` ``(H, W, 3)`` uint8 RGB; ``masks`` ``(N, H, W)`` uint8 in {0, 1}; ``labels`` ``(N,)`` int64
    model labels (1-based); ``points`` ``(N, 2)`` float64 px, NaN where an object has none.
    """

    image: np.ndarray
    masks: np.ndarray
    labels: np.ndarray
    points: np.ndarray

    @property
    def boxes(self) -> np.ndarray:
        """``(N, 4)`` float32 ``x1, y1, x2, y2`` px, the tight boxes of the masks."""
        return boxes_from_masks(self.masks)


def boxes_from_masks(masks: np.ndarray) -> np.ndarray:
    """Tight boxes ``(N, 4)`` float32 px of masks ``(N, H, W)``; an empty mask gives a zero box."""
    boxes = np.zeros((len(masks), 4), dtype=np.float32)
    for k, m in enumerate(masks):
        rows, cols = np.any(m, axis=1), np.any(m, axis=0)
        if rows.any():
            y = np.flatnonzero(rows)
            x = np.flatnonzero(cols)
            boxes[k] = (x[0], y[0], x[-1] + 1, y[-1] + 1)
    return boxes


def laterality_swap(classes: ClassList) -> np.ndarray:
    """Label permutation of a mirror image: ``left_X`` ↔ ``right_X``, others unchanged.

    Returns ``(K + 1,)`` int64, indexed by model label (0 is background).
    """
    perm = np.arange(len(classes.ids) + 1, dtype=np.int64)
    for cid in classes.ids:
        if cid.startswith("left_") and ("right_" + cid[5:]) in classes.ids:
            a, b = classes.index_of(cid), classes.index_of("right_" + cid[5:])
            perm[a], perm[b] = b, a
    return perm


def hflip(sample: Sample, swap: np.ndarray) -> Sample:
    """Mirror left ↔ right; labels go through the permutation ``swap`` (:func:`laterality_swap`).

    A mirrored left grasper looks like a right one; flipping without the swap would teach the model that
    laterality cannot be seen.
    """
    w = sample.image.shape[1]
    points = sample.points.copy()
    points[:, 0] = w - points[:, 0]
    return Sample(
        image=np.ascontiguousarray(sample.image[:, ::-1]),
        masks=np.ascontiguousarray(sample.masks[:, :, ::-1]),
        labels=swap[sample.labels],
        points=points,
    )


def canny_blend(sample: Sample, alpha: float, low: int = 100, high: int = 200) -> Sample:
    """Blend the image with its Canny edges (the paper's augmentation): ``(1 − α)·I + α·edges``."""
    gray = cv2.cvtColor(sample.image, cv2.COLOR_RGB2GRAY)
    edges = cv2.Canny(gray, low, high)
    blended = (1.0 - alpha) * sample.image.astype(np.float32) + alpha * edges[:, :, None].astype(np.float32)
    return replace(sample, image=np.clip(blended + 0.5, 0, 255).astype(np.uint8))


def color_jitter(
    sample: Sample,
    brightness: float = 0.0,
    contrast: float = 0.0,
    saturation: float = 0.0,
    hue_deg: float = 0.0,
) -> Sample:
    """Scale brightness, contrast and saturation by ``1 + value`` and rotate hue by ``hue_deg`` degrees.

    Keep ``hue_deg`` small: red and green blocks differ by hue alone.
    """
    img = sample.image.astype(np.float32) * (1.0 + brightness)
    mean = img.mean()
    img = (img - mean) * (1.0 + contrast) + mean
    img = np.clip(img, 0, 255).astype(np.uint8)
    if saturation or hue_deg:
        hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV).astype(np.float32)  # OpenCV hue: 0..180 for 0..360°
        hsv[:, :, 0] = np.mod(hsv[:, :, 0] + hue_deg / 2.0, 180.0)
        hsv[:, :, 1] = np.clip(hsv[:, :, 1] * (1.0 + saturation), 0, 255)
        img = cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2RGB)
    return replace(sample, image=img)


def affine(sample: Sample, angle_deg: float, scale: float, fill: int = 114) -> Sample:
    """Rotate by ``angle_deg`` (counter-clockwise on screen) and scale by ``scale`` about the image centre,
    keeping the canvas size. Masks use nearest-neighbour sampling; objects that leave the image are
    dropped, and so are points that do (they become NaN)."""
    h, w = sample.image.shape[:2]
    # OpenCV puts pixel centres at integers; our continuous coordinates put them at +0.5.
    m = cv2.getRotationMatrix2D(((w - 1) / 2.0, (h - 1) / 2.0), angle_deg, scale)
    image = cv2.warpAffine(
        sample.image,
        m,
        (w, h),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=(fill, fill, fill),
    )
    masks = (
        np.stack(
            [cv2.warpAffine(mk, m, (w, h), flags=cv2.INTER_NEAREST, borderValue=0) for mk in sample.masks]
        )
        if len(sample.masks)
        else sample.masks.copy()
    )
    pts = sample.points - 0.5
    pts = pts @ m[:, :2].T + m[:, 2] + 0.5
    outside = (pts[:, 0] < 0) | (pts[:, 0] > w) | (pts[:, 1] < 0) | (pts[:, 1] > h)
    pts[outside] = np.nan
    keep = masks.reshape(len(masks), -1).any(axis=1) if len(masks) else np.zeros(0, dtype=bool)
    return Sample(image=image, masks=masks[keep], labels=sample.labels[keep], points=pts[keep])


class Augment:
    """The training augmentation, each step drawn independently per sample.

    Args:
        classes: the class list (for the laterality swap of flips).
        flip_p: probability of a horizontal flip (labels swapped).
        canny_p: probability of a Canny blend, α uniform in ``canny_alpha``.
        jitter_p: probability of colour jitter within ± ``brightness``, ``contrast``, ``saturation``,
            ``hue_deg``.
        affine_p: probability of a rotation within ± ``max_rotation_deg`` and a scale in ``scale_range``.
    """

    def __init__(
        self,
        classes: ClassList,
        *,
        flip_p: float = 0.5,
        canny_p: float = 0.25,
        canny_alpha: tuple[float, float] = (0.2, 0.6),
        jitter_p: float = 0.5,
        brightness: float = 0.2,
        contrast: float = 0.2,
        saturation: float = 0.2,
        hue_deg: float = 4.0,
        affine_p: float = 0.5,
        max_rotation_deg: float = 10.0,
        scale_range: tuple[float, float] = (0.8, 1.2),
    ) -> None:
        self.swap = laterality_swap(classes)
        self.flip_p, self.canny_p, self.canny_alpha = flip_p, canny_p, canny_alpha
        self.jitter_p = jitter_p
        self.jitter = (brightness, contrast, saturation, hue_deg)
        self.affine_p, self.max_rotation_deg, self.scale_range = affine_p, max_rotation_deg, scale_range

    def __call__(self, sample: Sample, rng: np.random.Generator) -> Sample:
        steps: Sequence[tuple[float, Callable[[Sample], Sample]]] = (
            (self.flip_p, lambda s: hflip(s, self.swap)),
            (
                self.affine_p,
                lambda s: affine(
                    s, rng.uniform(-1, 1) * self.max_rotation_deg, rng.uniform(*self.scale_range)
                ),
            ),
            (self.jitter_p, lambda s: color_jitter(s, *(rng.uniform(-1, 1) * v for v in self.jitter))),
            (self.canny_p, lambda s: canny_blend(s, rng.uniform(*self.canny_alpha))),
        )
        for p, step in steps:
            if rng.random() < p:
                sample = step(sample)
        return sample
