"""Inference: a stereo pair in, per-eye :class:`~ravencam.geometry.detections.Detection` out."""

from __future__ import annotations

import logging
import math
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from pycocotools import mask as mask_utils
from torchvision.models.detection import MaskRCNN
from torchvision.models.detection.image_list import ImageList

from ravencam.config import ClassList
from ravencam.errors import ConfigError, InputError
from ravencam.geometry.detections import Detection, StereoDetections
from ravencam.perception.checkpoint import load_checkpoint, model_from_checkpoint
from ravencam.perception.models import Preprocess, fuse_batch_norm
from ravencam.perception.tips import jaw_tip

__all__ = [
    "CompiledBackbone",
    "Detector",
    "bgr_to_rgb",
    "cpu_has_bf16",
    "default_device",
    "detect_pair",
    "encode_mask",
    "nested_keep",
    "paste_masks",
]


def encode_mask(mask: np.ndarray) -> dict[str, Any]:
    """A binary mask ``(H, W)`` as a JSON-ready COCO RLE (``counts`` a string)."""
    rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    return {"size": [int(v) for v in rle["size"]], "counts": rle["counts"].decode("ascii")}


def bgr_to_rgb(image: np.ndarray, what: str = "image") -> np.ndarray:
    """An OpenCV image (BGR, BGRA, grayscale; 8 or 16 bit) as ``(H, W, 3)`` uint8 RGB."""
    from ravencam.sources.images import to_rgb  # the one image conversion

    return to_rgb(image, what)


NATIVE_TOLERANCE = 0.15  # relative difference of short sides up to which auto runs at native size

NESTED_INSIDE = 0.7  # the share of a weaker box inside a stronger one above which it is a part of it


def nested_keep(
    boxes_px: np.ndarray, scores: np.ndarray, labels: np.ndarray, inside: float = NESTED_INSIDE
) -> np.ndarray:
    """Indices of the detections to keep when a part is detected beside its whole: a detection whose box
    lies at least ``inside`` (a share of its area) within the box of a stronger detection of its class is
    dropped (strongest first, as NMS goes). NMS alone keeps such a pair whenever the part is small enough
    for their IoU to stay under its threshold (a grasper cut by the image border: its whole box and the
    box of its jaws, IoU 0.48, in most of the demo's frames). A weaker box that holds a stronger one
    stays: it may be the whole of a stronger part, or a loose box around two objects, whose own boxes
    must not be lost to it.

    ``boxes_px`` ``(N, 4)`` ``x0, y0, x1, y1``; ``scores``, ``labels`` ``(N,)``. Returns ``(K,)`` indices
    in decreasing score.
    """
    boxes = np.asarray(boxes_px, dtype=np.float64).reshape(-1, 4)
    order = np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")
    area = np.clip(boxes[:, 2] - boxes[:, 0], 0, None) * np.clip(boxes[:, 3] - boxes[:, 1], 0, None)
    kept: list[int] = []
    for i in order:
        inner = False
        for k in kept:
            if labels[k] != labels[i]:
                continue
            w = min(boxes[i, 2], boxes[k, 2]) - max(boxes[i, 0], boxes[k, 0])
            h = min(boxes[i, 3], boxes[k, 3]) - max(boxes[i, 1], boxes[k, 1])
            if w > 0 and h > 0 and area[i] > 0 and w * h >= inside * area[i]:
                inner = True
                break
        if not inner:
            kept.append(int(i))
    return np.asarray(kept, dtype=np.int64)


def paste_masks(
    mask_probs: torch.Tensor, boxes_px: torch.Tensor, height: int, width: int, thresh: float = 0.5
) -> list[np.ndarray]:
    """The RoI mask branch's ``(N, 1, M, M)`` probabilities as ``(H, W)`` bool masks of the image, one per
    box ``(N, 4)`` px (``x0, y0, x1, y1``): torchvision's ``paste_masks_in_image`` then ``> thresh``, the
    same pixels, but each mask resized and thresholded on its own box only: torchvision builds an
    ``(H, W)`` float image per mask and stacks them, and all of it was then compared (three masks at
    1280 × 720 on one thread: 5.1 ms that way, 1.0 ms this)."""
    from torchvision.models.detection.roi_heads import expand_boxes, expand_masks

    if len(mask_probs) == 0:
        return []
    padded, scale = expand_masks(mask_probs, padding=1)  # torchvision's one-cell border, and its scale
    boxes = expand_boxes(boxes_px.to(padded.dtype), scale).to(dtype=torch.int64).tolist()
    out = []
    for prob, (x0, y0, x1, y1) in zip(padded[:, 0], boxes):
        h, w = max(y1 - y0 + 1, 1), max(x1 - x0 + 1, 1)  # paste_mask_in_image's TO_REMOVE
        crop = torch.nn.functional.interpolate(
            prob[None, None], size=(h, w), mode="bilinear", align_corners=False
        )
        mask = np.zeros((height, width), dtype=bool)
        cy0, cy1, cx0, cx1 = max(y0, 0), min(y1 + 1, height), max(x0, 0), min(x1 + 1, width)
        if cy1 > cy0 and cx1 > cx0:
            mask[cy0:cy1, cx0:cx1] = (
                (crop[0, 0, cy0 - y0 : cy1 - y0, cx0 - x0 : cx1 - x0] > thresh).cpu().numpy()
            )
        out.append(mask)
    return out


@contextmanager
def _quiet_cpp_extension() -> Iterator[None]:
    """torch's C++ builder warns on a CPU-only machine that it found no CUDA runtime: not the user's news."""
    logger = logging.getLogger("torch.utils.cpp_extension")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


class CompiledBackbone(torch.nn.Module):
    """A backbone through ``torch.compile`` (inductor, its weights frozen into the compiled code as
    constants, which lets it fold and prepack them: 0.89-0.94x the time of a detection with the shipped
    model on one thread, the same boxes within 0.5 px), and the eager one it runs when compiling
    fails (no C++ compiler, an inductor error: ``log`` is told once). Compiling happens on the first call
    and again for each new input size."""

    def __init__(self, eager: torch.nn.Module, *, log: Callable[[str], None] | None = None) -> None:
        super().__init__()
        self.eager = eager
        self.out_channels = eager.out_channels  # what MaskRCNN's heads read of a backbone
        self.failed = False
        self._ran = False
        self._log = log
        object.__setattr__(self, "_compiled", torch.compile(eager, dynamic=False))  # not a second copy

    def forward(self, x: torch.Tensor) -> Any:
        if self.failed:
            return self.eager(x)
        import torch._inductor.config as inductor_config

        try:
            # read when a graph compiles; one compiling thread: no pool of worker processes that outlives
            # the compile (2 cores gain little from it)
            with inductor_config.patch(freezing=True, compile_threads=1), _quiet_cpp_extension():
                out = self._compiled(x)
        except Exception as err:  # noqa: BLE001 - any failure to compile leaves the eager backbone
            if self._ran:
                raise  # compiled and run before: an error of the network, as the eager one would raise it
            self.failed = True
            first = str(err).strip().splitlines()[0] if str(err).strip() else ""
            if self._log is not None:
                self._log(
                    f"torch.compile of the backbone failed ({type(err).__name__}: {first[:200]}); it runs uncompiled"
                )
            return self.eager(x)
        self._ran = True
        return out


def default_device() -> str:
    """The device ``device="auto"`` picks: ``cuda`` when torch sees one, else ``cpu``."""
    return "cuda" if torch.cuda.is_available() else "cpu"


def cpu_has_bf16() -> bool:
    """Whether this CPU computes bfloat16 natively (AVX512-BF16 or AMX), where bfloat16 autocast speeds up
    the convolutions (1.8× on a 64-channel 3 × 3 convolution, AVX512-BF16); elsewhere oneDNN emulates it,
    up to 10× slower than float32 (docs/model-card.md)."""
    checks = ("_is_avx512_bf16_supported", "_is_amx_tile_supported")  # torch.cpu's, private since 2.1
    return any(bool(getattr(torch.cpu, name, lambda: False)()) for name in checks)


def _check_unit(name: str, value: float) -> None:
    """Refuse a threshold outside [0, 1], naming it."""
    if not 0.0 <= value <= 1.0:
        raise ConfigError(f"{name} = {value} must lie in [0, 1]")


class _ClassThresholds:
    """torchvision's ``RoIHeads.postprocess_detections``, then each class's own score threshold (the
    detector's, by label): before the mask and tip branches, which run on what it returns. NMS is per
    class, so keeping a class's boxes over its threshold after NMS keeps what the threshold before NMS
    would."""

    def __init__(self, postprocess: Callable[..., Any], detector: Detector) -> None:
        self.postprocess, self.detector = postprocess, detector

    def __call__(self, *args: Any) -> tuple[list[torch.Tensor], list[torch.Tensor], list[torch.Tensor]]:
        boxes, scores, labels = self.postprocess(*args)
        thresholds = self.detector._label_thresh  # by label
        if thresholds is None:
            return boxes, scores, labels
        keep = [s > thresholds[lab] for s, lab in zip(scores, labels)]  # as torchvision: over the threshold
        return (
            [b[k] for b, k in zip(boxes, keep)],
            [s[k] for s, k in zip(scores, keep)],
            [lab[k] for lab, k in zip(labels, keep)],
        )


class Detector:
    """A trained Mask R-CNN that detects in both eyes of a stereo pair with one batched forward pass.

    Args:
        model: the network (its heads match ``classes``).
        classes: class list of the model's labels.
        preprocess: the model's preprocessing (used when ``native_resolution`` is off).
        device: ``"auto"`` (CUDA when present), ``"cpu"``, ``"cuda:0"``…
        score_thresh: detections scoring below are dropped.
        class_score_thresh: per class id, the threshold of that class instead of ``score_thresh``
            (:attr:`class_score_thresh`).
        nms_iou: IoU above which the weaker of two same-class detections is suppressed (per class).
        nested_inside: a detection whose box lies this share of its area inside a stronger same-class
            detection's box is dropped too (:func:`nested_keep`: a part detected beside its whole); None
            keeps them.
        mask_thresh: mask probability above which a pixel belongs to the object.
        max_detections: most detections per image.
        proposals: RPN proposals kept per image for the box head (None: the model's own, torchvision's
            1000); a scene of a few objects needs far fewer, and the box head's cost scales with them.
        native_resolution: run at the images' own size instead of the training resize (faster at 720p,
            and the masks need no rescaling). ``None`` (auto): native when the images' short side is
            within ``NATIVE_TOLERANCE`` of the training ``min_size`` (objects keep the scale the model
            learnt; the training's scale augmentation covers ±20 %), else the training resize.
        channels_last: keep the convolution weights in channels-last memory order (oneDNN's and
            cuDNN's faster layout; the results are the same).
        with_masks: attach each detection's mask as COCO RLE.
        bf16: run the network under bfloat16 autocast (CPUs with AVX512-BF16 / AMX, and CUDA); boxes,
            masks and keypoints come out in float32.
        tips: where the graspers' jaw tips come from: ``"auto"`` (the keypoint branch when the model has
            one, else the masks), ``"keypoint"`` (an error for a model without the branch) or ``"mask"``.
        short_side_px: work at this short side instead of the training ``min_size`` (the long side
            scaled alike): fewer pixels for the backbone, smaller objects for the heads
            (``bench/default_model.py`` measures both). ``native_resolution`` still applies when the
            images' short side is within ``NATIVE_TOLERANCE`` of it.
        fuse_bn: fold the BatchNorms into the convolutions before them
            (:func:`~ravencam.perception.models.fuse_batch_norm`; the same detections, faster). The
            model is then for inference only.
    """

    def __init__(
        self,
        model: MaskRCNN,
        classes: ClassList,
        *,
        preprocess: Preprocess = Preprocess(),
        device: str | torch.device = "auto",
        score_thresh: float = 0.5,
        class_score_thresh: dict[str, float] | None = None,
        nms_iou: float = 0.5,
        nested_inside: float | None = NESTED_INSIDE,
        mask_thresh: float = 0.5,
        max_detections: int = 50,
        proposals: int | None = None,
        native_resolution: bool | None = None,
        channels_last: bool = True,
        with_masks: bool = True,
        bf16: bool = False,
        tips: str = "auto",
        short_side_px: int | None = None,
        fuse_bn: bool = True,
    ) -> None:
        for name, v in (("score_thresh", score_thresh), ("nms_iou", nms_iou), ("mask_thresh", mask_thresh)):
            _check_unit(name, v)
        if nested_inside is not None and not 0.0 < nested_inside <= 1.0:
            raise ConfigError(
                f"nested_inside = {nested_inside} must lie in (0, 1] (or None: keep nested boxes)"
            )
        self.nested_inside = nested_inside
        if max_detections < 1:
            raise ConfigError(f"max_detections = {max_detections} must be ≥ 1")
        if proposals is not None and proposals < max_detections:
            raise ConfigError(f"proposals = {proposals} must be ≥ max_detections = {max_detections}")
        if short_side_px is not None:
            if not 64 <= short_side_px <= 4096:
                raise ConfigError(f"short_side_px = {short_side_px} must lie in [64, 4096] px")
            # the long side keeps the trained proportion (960 / 540 for the shipped model)
            long_px = round(preprocess.max_size * short_side_px / preprocess.min_size)
            preprocess = replace(preprocess, min_size=short_side_px, max_size=long_px)
        if device == "auto":
            device = default_device()
        self.device = torch.device(device)
        self.model = model.eval().to(self.device)
        if fuse_bn:
            fuse_batch_norm(self.model)
        if channels_last:
            self.model.to(memory_format=torch.channels_last)
        self.model.roi_heads.nms_thresh = nms_iou
        self.model.roi_heads.detections_per_img = max_detections
        if proposals is not None:
            self.model.rpn._post_nms_top_n["testing"] = proposals  # torchvision keeps it in this dict
        self.classes, self.preprocess = classes, preprocess
        self._score_thresh, self._class_thresh = float(score_thresh), {}
        # the threshold by the model's label (1 … K, 0 the background), where a class's differs
        self._label_thresh: torch.Tensor | None = None
        postprocess = self.model.roi_heads.postprocess_detections
        if isinstance(postprocess, _ClassThresholds):  # another detector's model: this one's hold now
            postprocess = postprocess.postprocess
        self.model.roi_heads.postprocess_detections = _ClassThresholds(postprocess, self)
        self.class_score_thresh = class_score_thresh or {}
        self.mask_thresh, self.native_resolution, self.with_masks = mask_thresh, native_resolution, with_masks
        self.bf16 = bf16
        self.int8 = False
        """Whether the network runs in int8 (:meth:`quantize`)."""
        mean = torch.tensor(self.model.transform.image_mean, dtype=torch.float32).view(3, 1, 1)
        std = torch.tensor(self.model.transform.image_std, dtype=torch.float32).view(3, 1, 1)
        self._scale_c, self._offset_c = 1.0 / (255.0 * std), mean / std
        self._tip_labels = set(classes.members("grasper"))
        if tips not in ("auto", "keypoint", "mask"):
            raise ConfigError(f"tips = {tips!r}: use auto, keypoint or mask")
        if tips == "keypoint" and not model.roi_heads.has_keypoint():
            raise ConfigError(
                "tips = 'keypoint': this model has no jaw-tip keypoint branch (use auto or mask)"
            )
        has_kp = model.roi_heads.has_keypoint()
        self.tips_from = "keypoint" if has_kp and tips != "mask" else "mask"
        """Where the graspers' jaw tips come from: the model's keypoint branch, or the masks."""

    @classmethod
    def from_checkpoint(
        cls, path: str | Path, *, classes: ClassList | None = None, **kwargs: Any
    ) -> Detector:
        """Load a ravencam checkpoint; ``classes`` remaps the heads by class id (see
        :func:`~ravencam.perception.checkpoint.model_from_checkpoint`)."""
        model, classes, preprocess = model_from_checkpoint(load_checkpoint(path), classes)
        return cls(model, classes, preprocess=preprocess, **kwargs)

    @property
    def score_thresh(self) -> float:
        """Detections scoring below are dropped, in the classes :attr:`class_score_thresh` does not name
        (it may change between detections)."""
        return self._score_thresh

    @score_thresh.setter
    def score_thresh(self, value: float) -> None:
        _check_unit("score_thresh", value)
        self._score_thresh = float(value)
        self._set_thresholds()

    @property
    def class_score_thresh(self) -> dict[str, float]:
        """Per class id, the score below which that class's detections are dropped instead of
        :attr:`score_thresh` (in the loop's ``left+match``, ``perception.one_look_min_score_grasper`` /
        ``_block``; it may change between detections). Applied before the mask and tip branches, so a
        dropped box costs them nothing."""
        return dict(self._class_thresh)

    @class_score_thresh.setter
    def class_score_thresh(self, value: dict[str, float]) -> None:
        for label, v in value.items():
            if label not in self.classes.ids:
                raise ConfigError(
                    f"class_score_thresh names the class {label!r}; the model's classes are "
                    f"{list(self.classes.ids)}"
                )
            _check_unit(f"class_score_thresh[{label!r}]", v)
        self._class_thresh = {label: float(v) for label, v in value.items()}
        self._set_thresholds()

    def _set_thresholds(self) -> None:
        """torchvision's box head keeps what scores over its one threshold: the lowest of them all; each
        class's own is then applied by :class:`_ClassThresholds`."""
        thresholds = [self._class_thresh.get(label, self._score_thresh) for label in self.classes.ids]
        self.model.roi_heads.score_thresh = min(thresholds, default=self._score_thresh)
        differs = any(b != self.model.roi_heads.score_thresh for b in thresholds)
        self._label_thresh = (
            torch.tensor([0.0, *thresholds], device=self.device) if differs else None  # index 0: background
        )

    @contextmanager
    def keeping_every_box(self) -> Iterator[None]:
        """Within: every box the box head makes reaches the mask and tip branches, whatever its score
        (int8 calibration records their activations)."""
        saved_thresh, saved_labels = self.model.roi_heads.score_thresh, self._label_thresh
        self.model.roi_heads.score_thresh, self._label_thresh = 0.0, None
        try:
            yield
        finally:
            self.model.roi_heads.score_thresh, self._label_thresh = saved_thresh, saved_labels

    @property
    def precision(self) -> str:
        """What the network computes in: ``float32``, ``bfloat16`` (autocast) or ``int8``."""
        return "int8" if self.int8 else "bfloat16" if self.bf16 else "float32"

    def quantize(self, ranges: Any, *, source: str = "the int8 ranges") -> None:
        """Run the network in int8 from now on, from the activation ranges ``ranges`` (an
        :class:`~ravencam.perception.int8.Int8Ranges`; ``source`` names them in errors; CPU only)."""
        from ravencam.perception.int8 import quantize_detector

        if self.bf16:
            raise ConfigError("a detector runs in bfloat16 or in int8, not both")
        quantize_detector(self, ranges, source=source)
        self.int8 = True

    @property
    def compiled(self) -> bool:
        """The backbone runs through torch.compile (:meth:`compile`), and compiling has not failed."""
        backbone = self.model.backbone
        return isinstance(backbone, CompiledBackbone) and not backbone.failed

    def compile(self, *, log: Callable[[str], None] | None = None) -> None:
        """Run the backbone through ``torch.compile`` from now on (:class:`CompiledBackbone`: compiled on
        the next detection, which takes some seconds; ``log`` is told if compiling fails)."""
        if not isinstance(self.model.backbone, CompiledBackbone):
            self.model.backbone = CompiledBackbone(self.model.backbone, log=log)

    def detect_pair(self, left_bgr: np.ndarray, right_bgr: np.ndarray) -> StereoDetections:
        """Detections of both eyes of a rectified pair (OpenCV images, same size), one forward pass."""
        if left_bgr.shape[:2] != right_bgr.shape[:2]:
            raise InputError(
                f"left image is {left_bgr.shape[1]} × {left_bgr.shape[0]} px, right image "
                f"{right_bgr.shape[1]} × {right_bgr.shape[0]} px; a stereo pair has one size"
            )
        left, right = self.detect([bgr_to_rgb(left_bgr, "left image"), bgr_to_rgb(right_bgr, "right image")])
        return StereoDetections(left=left, right=right)

    @torch.inference_mode()
    def detect(self, images_rgb: Sequence[np.ndarray]) -> list[tuple[Detection, ...]]:
        """Detections of each ``(H, W, 3)`` uint8 RGB image, all in one batch."""
        if not images_rgb:
            return []
        sizes = {im.shape[:2] for im in images_rgb}
        native = self.native_resolution
        if native is None:
            short = min(min(hw) for hw in sizes)
            native = abs(short / self.preprocess.min_size - 1.0) <= NATIVE_TOLERANCE
        if native and len(sizes) != 1:
            raise InputError(
                f"images of one batch must share a size for native resolution, got {sorted(sizes)}"
            )
        images = self._batch(images_rgb, native)
        originals = [tuple(im.shape[:2]) for im in images_rgb]
        if self.bf16:
            with torch.autocast(self.device.type, dtype=torch.bfloat16):
                outputs = self._forward(images, originals)
            outputs = [{k: v.float() if v.is_floating_point() else v for k, v in o.items()} for o in outputs]
        else:
            outputs = self._forward(images, originals)
        return [self._detections(o, hw) for o, hw in zip(outputs, originals)]

    def _batch(self, images_rgb: Sequence[np.ndarray], native: bool) -> ImageList:
        """The network's input: each image resized by torchvision's rule (short side ``min_size`` unless
        the long side would pass ``max_size``; none when ``native``) while still uint8, then normalised
        into one zero-padded batch (sides multiples of 32) in channels-last order. torchvision's own
        transform does the same on float images, after the conversion: three times the memory traffic
        (the same pixels up to the uint8 rounding of the resize)."""
        work = []
        for im in images_rgb:
            h, w = im.shape[:2]
            if not native:
                scale = min(self.preprocess.min_size / min(h, w), self.preprocess.max_size / max(h, w))
                size = (int(math.floor(w * scale)), int(math.floor(h * scale)))  # torchvision's floor
                if size != (w, h):
                    im = cv2.resize(im, size, interpolation=cv2.INTER_LINEAR)
            work.append(np.ascontiguousarray(im))
        div = self.model.transform.size_divisible
        height = max(im.shape[0] for im in work)
        width = max(im.shape[1] for im in work)
        height, width = -(-height // div) * div, -(-width // div) * div
        batch = torch.zeros((len(work), height, width, 3), device=self.device).permute(0, 3, 1, 2)
        scale_c = self._scale_c.to(self.device)
        offset_c = self._offset_c.to(self.device)
        for k, im in enumerate(work):
            h, w = im.shape[:2]
            view = batch[k, :, :h, :w]
            view.copy_(torch.from_numpy(im).to(self.device).permute(2, 0, 1))
            view.mul_(scale_c).sub_(offset_c)  # (x / 255 − mean) / std
        return ImageList(batch, [tuple(im.shape[:2]) for im in work])

    def _forward(self, images: ImageList, originals: list[tuple[int, int]]) -> list[dict[str, torch.Tensor]]:
        """torchvision's ``GeneralizedRCNN.forward`` after its transform: boxes and keypoints in the pixels
        of the ``originals`` ``(H, W)``, and the mask branch's ``(N, 1, M, M)`` ``mask_probs``."""
        model = self.model
        features = model.backbone(images.tensors)
        if isinstance(features, torch.Tensor):
            features = OrderedDict([("0", features)])
        proposals, _ = model.rpn(images, features)
        detections, _ = model.roi_heads(features, proposals, images.image_sizes)
        for d in detections:  # pasted by _detections, on each box only (paste_masks)
            if "masks" in d:
                d["mask_probs"] = d.pop("masks")
        return model.transform.postprocess(detections, images.image_sizes, originals)

    def _detections(self, out: dict[str, torch.Tensor], size: tuple[int, int]) -> tuple[Detection, ...]:
        """The detections of one image of ``size`` ``(H, W)`` from :meth:`_forward`'s output."""
        boxes = out["boxes"].cpu().numpy().astype(np.float64)
        labels = out["labels"].cpu().numpy()
        scores = out["scores"].cpu().numpy().astype(np.float64)
        # the keypoint branch's jaw tip where the model has one (continuous px); else from the mask
        tips = (
            out["keypoints"][:, 0, :2].cpu().numpy().astype(np.float64)
            if "keypoints" in out and self.tips_from == "keypoint"
            else None
        )
        dets = []
        keep = list(range(len(boxes)))
        if self.nested_inside is not None:
            keep = sorted(nested_keep(boxes, scores, labels, self.nested_inside))  # in torchvision's order
        masks = None  # pasted for the detections kept, where a mask is wanted
        if "mask_probs" in out and (self.with_masks or tips is None) and keep:
            idx = torch.as_tensor(keep, device=out["boxes"].device)
            pasted = paste_masks(out["mask_probs"][idx], out["boxes"][idx], *size, self.mask_thresh)
            masks = dict(zip(keep, pasted))
        for k in keep:
            label = self.classes.ids[int(labels[k]) - 1]
            x1, y1, x2, y2 = (float(v) for v in boxes[k])
            if not (x2 > x1 and y2 > y1):
                continue
            point = None
            if label in self._tip_labels:
                if tips is not None:
                    point = (float(tips[k, 0]), float(tips[k, 1]))
                elif masks is not None:
                    point = jaw_tip(masks[k])
            rle = encode_mask(masks[k]) if masks is not None and self.with_masks else None
            dets.append(
                Detection(label=label, score=float(scores[k]), box=(x1, y1, x2, y2), point=point, mask=rle)
            )
        return tuple(dets)


def detect_pair(
    left_bgr: np.ndarray, right_bgr: np.ndarray, weights: str | Path, **kwargs: Any
) -> StereoDetections:
    """One-shot convenience: load ``weights`` and detect in one pair (keep a :class:`Detector` for video)."""
    return Detector.from_checkpoint(weights, **kwargs).detect_pair(left_bgr, right_bgr)
