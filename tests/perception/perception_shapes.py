"""Tiny synthetic detection datasets drawn with OpenCV, written as COCO or VIA files.

Graspers are grey bars with a two-jaw tip, entering from their own side (left grasper from the left
border); blocks are red or green squares. Every object's polygon is exactly what is drawn.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

__all__ = ["CLASS_NAMES", "TINY_MODEL", "draw_scene", "tiny_config", "write_dataset"]

CLASS_NAMES = {
    "left_grasper": "Left Grasper",
    "right_grasper": "Right Grasper",
    "red_block": "Red Block",
    "green_block": "Green Block",
}
_COLOURS_BGR = {
    "left_grasper": (200, 200, 200),
    "right_grasper": (150, 150, 150),
    "red_block": (30, 30, 220),
    "green_block": (30, 200, 30),
}


def _grasper(rng: np.random.Generator, w: int, h: int, side: str) -> tuple[np.ndarray, tuple[float, float]]:
    y0 = rng.uniform(0.25, 0.75) * h
    tip = np.array([rng.uniform(0.3, 0.45) * w, rng.uniform(0.3, 0.7) * h])
    if side == "right":
        tip[0] = w - tip[0]
    x0 = 0.0 if side == "left" else float(w)
    d = tip - (x0, y0)
    n = np.array([-d[1], d[0]]) / np.linalg.norm(d) * 6.0
    # shaft then an open jaw: a polygon from the border to the tip
    poly = np.array([(x0, y0) + n, tip + n * 1.6, tip, tip - n * 1.6, (x0, y0) - n])
    return poly, (float(tip[0]), float(tip[1]))


def draw_scene(
    rng: np.random.Generator, w: int = 160, h: int = 120, block_px: tuple[float, float] = (10, 18)
) -> tuple[np.ndarray, list[dict]]:
    """One BGR image and its objects ``{"label", "polygon": (K, 2), "tip"?}``; blocks' sides drawn
    uniformly in ``block_px``."""
    img = np.full((h, w, 3), (60, 40, 90), dtype=np.uint8)
    img = cv2.add(img, rng.integers(0, 20, size=img.shape, dtype=np.uint8))
    objects = []
    for label in ("red_block", "green_block"):
        for _ in range(int(rng.integers(1, 3))):
            s = rng.uniform(*block_px)
            cx, cy = rng.uniform(0.2, 0.8) * w, rng.uniform(0.55, 0.85) * h
            poly = np.array(
                [
                    (cx - s / 2, cy - s / 2),
                    (cx + s / 2, cy - s / 2),
                    (cx + s / 2, cy + s / 2),
                    (cx - s / 2, cy + s / 2),
                ]
            )
            objects.append({"label": label, "polygon": poly})
    for side in ("left", "right"):
        poly, tip = _grasper(rng, w, h, side)
        objects.append({"label": f"{side}_grasper", "polygon": poly, "tip": tip})
    for o in objects:  # later objects occlude earlier ones; graspers are drawn last, over the blocks
        cv2.fillPoly(img, [np.round(o["polygon"] - 0.5).astype(np.int32)], _COLOURS_BGR[o["label"]])
    return img, objects


def write_dataset(
    root: Path,
    n: int,
    *,
    seed: int = 0,
    fmt: str = "coco",
    w: int = 160,
    h: int = 120,
    block_px: tuple[float, float] = (10, 18),
) -> Path:
    """Write ``n`` images under ``root/images`` and one annotation file; returns the file's path.

    ``fmt``: ``coco``, ``via1`` (regions a dict), ``via2`` (regions a list) or ``via2-project``.
    """
    rng = np.random.default_rng(seed)
    (root / "images").mkdir(parents=True, exist_ok=True)
    coco = {
        "images": [],
        "annotations": [],
        "categories": [{"id": i + 1, "name": c} for i, c in enumerate(CLASS_NAMES)],
    }
    via: dict = {}
    for k in range(n):
        img, objects = draw_scene(rng, w, h, block_px)
        name = f"images/{k:03d}.png"
        cv2.imwrite(str(root / name), img)
        coco["images"].append({"id": k, "file_name": name, "width": w, "height": h})
        regions = []
        for o in objects:
            p = o["polygon"]
            x1, y1 = p.min(axis=0)
            x2, y2 = p.max(axis=0)
            ann = {
                "id": len(coco["annotations"]) + 1,
                "image_id": k,
                "category_id": list(CLASS_NAMES).index(o["label"]) + 1,
                "segmentation": [p.reshape(-1).tolist()],
                "bbox": [x1, y1, x2 - x1, y2 - y1],
                "area": float((x2 - x1) * (y2 - y1)),
                "iscrowd": 0,
            }
            if "tip" in o:
                ann["keypoints"] = [o["tip"][0], o["tip"][1], 2]
            coco["annotations"].append(ann)
            regions.append(
                {
                    "shape_attributes": {
                        "name": "polygon",
                        "all_points_x": p[:, 0].tolist(),
                        "all_points_y": p[:, 1].tolist(),
                    },
                    "region_attributes": {"class": CLASS_NAMES[o["label"]]},
                }
            )
        size = (root / name).stat().st_size
        via[f"{name}{size}"] = {
            "filename": name,
            "size": size,
            "file_attributes": {},
            "regions": regions if fmt != "via1" else {str(i): r for i, r in enumerate(regions)},
        }
    if fmt == "coco":
        data, file = coco, root / "coco.json"
    elif fmt == "via2-project":
        data, file = (
            {"_via_settings": {}, "_via_img_metadata": via, "_via_attributes": {}},
            root / "project.json",
        )
    else:
        data, file = via, root / "via.json"
    file.write_text(json.dumps(data))
    return file


# A MobileNetV3 Mask R-CNN small enough to train on two shared CPU cores: few proposals and sampled
# regions (the mask head runs on every positive region; torchvision's 512 per image dominate the step).
TINY_MODEL = {
    "box_batch_size_per_image": 32,
    "rpn_batch_size_per_image": 64,
    "rpn_pre_nms_top_n_train": 200,
    "rpn_post_nms_top_n_train": 64,
    "rpn_pre_nms_top_n_test": 200,
    "rpn_post_nms_top_n_test": 64,
}


def tiny_config(**overrides):
    """A TrainConfig for the tiny model on 160 × 120 px images."""
    from ravencam.perception.train import TrainConfig

    kw = dict(
        arch="mobilenet_v3_fpn",
        init="none",
        train_layers="all",
        epochs=3,
        steps_per_epoch=10,
        batch_size=2,
        min_size=120,
        max_size=160,
        augment=False,
        model_kwargs=TINY_MODEL,
    )
    kw.update(overrides)
    return TrainConfig(**kw)
