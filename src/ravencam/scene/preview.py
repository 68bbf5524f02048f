"""Pictures for people: rendered pairs with their ground truth drawn over them."""

from __future__ import annotations

import cv2
import numpy as np

from ravencam.scene.config import SceneConfig
from ravencam.scene.dataset import render_pair
from ravencam.scene.render import Renderer, StereoRender
from ravencam.scene.truth import PairTruth, pair_truth

__all__ = ["draw_truth", "preview_sheet", "CLASS_COLOURS"]

CLASS_COLOURS = {
    "left_grasper": (255, 200, 0),
    "right_grasper": (0, 200, 255),
    "red_block": (255, 60, 60),
    "green_block": (60, 255, 60),
}
"""Overlay colour per class, RGB."""


def draw_truth(render: StereoRender, truth: PairTruth) -> np.ndarray:
    """``(H, 2W, 3)`` uint8 RGB: left | right with tinted visible masks, boxes, centres (+) and tips (o).

    A box is dashed-looking thin when the object is truncated by the border; its label shows the class,
    the instance id and the visible fraction.
    """
    sides = []
    for name, eye in (("left", render.left), ("right", render.right)):
        img = eye.image.copy()
        tint = img.copy()
        for obj in truth.objects:
            colour = CLASS_COLOURS.get(obj.label, (255, 255, 255))
            tint[eye.instance_map == obj.instance_id] = colour
        img = cv2.addWeighted(tint, 0.35, img, 0.65, 0)
        for obj in truth.objects:
            seen = obj.eye(name)
            colour = CLASS_COLOURS.get(obj.label, (255, 255, 255))
            if seen.box is not None:
                x1, y1, x2, y2 = (int(round(c)) for c in seen.box)
                cv2.rectangle(
                    img, (x1, y1), (x2 - 1, y2 - 1), colour, 1 if seen.truncated else 2, cv2.LINE_AA
                )
                flag = " T" if seen.truncated else ""
                text = f"{obj.label}#{obj.instance_id} {seen.visible_fraction:.2f}{flag}"
                cv2.putText(
                    img,
                    text,
                    (x1 + 2, max(12, y1 - 4)),
                    cv2.FONT_HERSHEY_SIMPLEX,
                    0.45,
                    colour,
                    1,
                    cv2.LINE_AA,
                )
            cx, cy = seen.centre_px
            if seen.in_view:
                cv2.drawMarker(img, (int(cx), int(cy)), colour, cv2.MARKER_CROSS, 12, 2, cv2.LINE_AA)
            if seen.tip_px is not None and seen.in_view:
                cv2.circle(img, (int(seen.tip_px[0]), int(seen.tip_px[1])), 6, colour, 2, cv2.LINE_AA)
        cv2.putText(img, name, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 2, cv2.LINE_AA)
        sides.append(img)
    return np.hstack(sides)


def preview_sheet(
    config: SceneConfig | None = None, seed: int = 0, pairs: int = 3, width_px: int = 1280
) -> np.ndarray:
    """``(N·h, width_px, 3)`` uint8 RGB: the dataset's first ``pairs`` pairs with their truth, scaled."""
    cfg = config if config is not None else SceneConfig()
    renderer = Renderer(cfg.camera)
    rows = []
    for i in range(pairs):
        scene, render = render_pair(renderer, cfg, seed, i)
        row = draw_truth(render, pair_truth(scene, render))
        scale = width_px / row.shape[1]
        rows.append(
            cv2.resize(
                row, (width_px, max(1, int(round(row.shape[0] * scale)))), interpolation=cv2.INTER_AREA
            )
        )
    return np.vstack(rows)
