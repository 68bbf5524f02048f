"""Exact ground truth of a rendered pair: per instance its 3-D reference point, and per eye what is seen of it.

Pixel coordinates are continuous (pixel ``i`` spans ``[i, i + 1)``, its centre at ``i + 0.5``), so a
projected point and a box from a mask use the same convention as COCO and docs/design.md's principal point (Stereo).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ravencam.config import StereoCamera
from ravencam.errors import SceneError
from ravencam.geometry.detections import Detection, StereoDetections
from ravencam.geometry.pose import CameraPose
from ravencam.scene.model import Grasper, Scene
from ravencam.scene.raster import PartCoverage
from ravencam.scene.render import EyeRender, StereoRender, project_points
from ravencam.scene.rle import encode_rle

__all__ = ["EyeTruth", "ObjectTruth", "PairTruth", "pair_truth", "truth_detections"]


@dataclass(frozen=True)
class EyeTruth:
    """What one eye sees of one instance.

    ``centre_px`` / ``tip_px``: the exact projections ``(x, y)`` px of the instance's reference point and
    (graspers) jaw tip, whether or not that point is visible or inside the image. ``box``
    ``(x1, y1, x2, y2)`` px: the visible mask's bounds (pixel edges, COCO-like), None when nothing is
    visible. ``visible_px``: visible pixels; ``unoccluded_px``: pixels it would cover in this image with
    nothing in front of it; ``visible_fraction`` their ratio (0 when out of view); ``truncated``: its
    silhouette is cut by the image border. ``mask_columns``: the visible mask's columns ``[x0, x1)``
    (it lets the RLE encoder skip empty columns).
    """

    centre_px: tuple[float, float]
    tip_px: tuple[float, float] | None
    box: tuple[float, float, float, float] | None
    visible_px: int
    unoccluded_px: int
    visible_fraction: float
    truncated: bool
    mask_columns: tuple[int, int] | None = None

    @property
    def in_view(self) -> bool:
        """At least one pixel of the instance is visible in this eye."""
        return self.visible_px > 0

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"centre_px": list(self.centre_px)}
        if self.tip_px is not None:
            out["tip_px"] = list(self.tip_px)
        out.update(
            box=list(self.box) if self.box is not None else None,
            visible_px=self.visible_px,
            unoccluded_px=self.unoccluded_px,
            visible_fraction=self.visible_fraction,
            truncated=self.truncated,
        )
        return out


@dataclass(frozen=True)
class ObjectTruth:
    """One instance: id (its value in the eyes' ``instance_map``), class, 3-D truth, and both eyes.

    ``reference_mm`` ``(3,)`` arm frame: the reference point perception localises (docs/design.md,
    Reference point): a block's centroid, a grasper's jaw tip. ``tip_mm`` ``(3,)``: graspers only.
    ``depth_mm``: the reference point's distance along the optical axis (negative: behind the camera, where the eyes'
    ``centre_px`` mean nothing). The same ``instance_id`` in both eyes is the stereo correspondence.
    """

    instance_id: int
    label: str
    reference_mm: np.ndarray
    tip_mm: np.ndarray | None
    depth_mm: float
    left: EyeTruth
    right: EyeTruth

    def eye(self, name: str) -> EyeTruth:
        return {"left": self.left, "right": self.right}[name]

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "instance_id": self.instance_id,
            "label": self.label,
            "centre_mm": self.reference_mm.tolist(),  # the file format's name (docs/formats.md)
            "depth_mm": self.depth_mm,
        }
        if self.tip_mm is not None:
            out["tip_mm"] = self.tip_mm.tolist()
        out["left"] = self.left.to_json()
        out["right"] = self.right.to_json()
        return out


@dataclass(frozen=True)
class PairTruth:
    """Ground truth of one stereo pair, objects in instance-id order."""

    pose: CameraPose
    camera: StereoCamera
    objects: tuple[ObjectTruth, ...]

    def by_label(self, label: str) -> tuple[ObjectTruth, ...]:
        return tuple(o for o in self.objects if o.label == label)

    def to_json(self, render: StereoRender | None = None) -> dict[str, Any]:
        """JSON-ready truth; with ``render``, each eye also carries its visible mask as COCO RLE."""
        objects = []
        for obj in self.objects:
            entry = obj.to_json()
            if render is not None:
                for name, eye in (("left", render.left), ("right", render.right)):
                    et = obj.eye(name)
                    entry[name]["mask"] = encode_rle(eye.instance_map == obj.instance_id, et.mask_columns)
            objects.append(entry)
        return {"camera": self.camera.model_dump(), "pose": self.pose.to_json(), "objects": objects}


def _eye_truth(eye: EyeRender, instance_id: int, centre_px, tip_px, width: int, height: int) -> EyeTruth:
    cov: PartCoverage | None = eye.unoccluded.get(instance_id) if eye.unoccluded is not None else None
    if cov is None:
        return EyeTruth(centre_px, tip_px, None, 0, 0, 0.0, False, None)
    x0, y0, x1, y1 = cov.box
    unoccluded = int(cov.mask.sum())
    # What is visible lies inside the unoccluded silhouette, so look only inside its box.
    visible = eye.instance_map[y0:y1, x0:x1] == instance_id
    cols = np.flatnonzero(visible.any(axis=0))
    truncated = bool(
        (x0 == 0 and cov.mask[:, 0].any())
        or (y0 == 0 and cov.mask[0].any())
        or (x1 == width and cov.mask[:, -1].any())
        or (y1 == height and cov.mask[-1].any())
    )
    if cols.size == 0:
        return EyeTruth(centre_px, tip_px, None, 0, unoccluded, 0.0, truncated, None)
    rows = np.flatnonzero(visible.any(axis=1))
    box = (float(x0 + cols[0]), float(y0 + rows[0]), float(x0 + cols[-1] + 1), float(y0 + rows[-1] + 1))
    n_visible = int(visible.sum())
    return EyeTruth(
        centre_px,
        tip_px,
        box,
        n_visible,
        unoccluded,
        n_visible / max(1, unoccluded),
        truncated,
        (int(x0 + cols[0]), int(x0 + cols[-1] + 1)),
    )


def pair_truth(scene: Scene, render: StereoRender) -> PairTruth:
    """The truth of ``render``, a pair rendered from ``scene`` (with ``want_coverage``).

    Raises:
        SceneError: ``render`` was made with ``want_coverage=False`` (its visible fractions and
            truncation flags cannot be known).
    """
    if render.left.unoccluded is None or render.right.unoccluded is None:
        raise SceneError("pair_truth needs a render made with want_coverage=True")
    cam = render.camera
    objects = []
    for instance_id, obj in enumerate(scene.instances, start=1):
        if isinstance(obj, Grasper):
            tip = np.asarray(obj.tip_mm, float)
            reference = tip
        else:
            tip = None
            reference = np.asarray(obj.centre_mm, float)
        pts = np.vstack([reference, tip]) if tip is not None else reference[None, :]
        left_px, right_px, depth = project_points(pts, render.pose, cam)
        eyes = []
        for eye, px in ((render.left, left_px), (render.right, right_px)):
            centre_px = (float(px[0, 0]), float(px[0, 1]))
            tip_px = (float(px[1, 0]), float(px[1, 1])) if tip is not None else None
            eyes.append(_eye_truth(eye, instance_id, centre_px, tip_px, cam.width, cam.height))
        objects.append(ObjectTruth(instance_id, obj.label, reference, tip, float(depth[0]), eyes[0], eyes[1]))
    return PairTruth(render.pose, cam, tuple(objects))


def truth_detections(
    truth: PairTruth | Mapping[str, Any],
    *,
    min_visible_px: int = 20,
    block_points: bool = True,
    points_inside_only: bool = True,
) -> StereoDetections:
    """What a perfect detector reports for one pair: the one converter from truth to detections.

    ``truth`` is a :class:`PairTruth` or its JSON form (a ``truth.jsonl`` entry, docs/formats.md). Every
    instance with at least ``min_visible_px`` visible pixels in an eye is detected there, with score 1
    and its visible mask's box. Its point is the exact projection of its reference point (a grasper's
    jaw tip; a block's centroid unless ``block_points`` is False: then the box centre stands in, as for
    a model), left out where ``points_inside_only`` and it falls outside the image.

    Raises:
        KeyError: a JSON entry lacks a field (``box``, ``centre_px`` or ``label``); callers that read
            files name the file.
    """
    if isinstance(truth, PairTruth):
        camera: StereoCamera | None = truth.camera
        objects: Any = [o.to_json() for o in truth.objects]
    else:
        camera = StereoCamera(**truth["camera"]) if points_inside_only else None
        objects = truth["objects"]
    eyes: dict[str, list[Detection]] = {"left": [], "right": []}
    for obj in objects:
        for name in ("left", "right"):
            seen = obj[name]
            box, label = seen["box"], obj["label"]
            ref = seen.get("tip_px") or seen["centre_px"]
            if box is None or seen.get("visible_px", min_visible_px) < min_visible_px:
                continue
            point = None
            if seen.get("tip_px") is not None or block_points:
                x, y = float(ref[0]), float(ref[1])
                inside = camera is None or (0.0 <= x <= camera.width and 0.0 <= y <= camera.height)
                point = (x, y) if inside else None
            eyes[name].append(Detection(label, 1.0, tuple(float(c) for c in box), point))
    return StereoDetections(tuple(eyes["left"]), tuple(eyes["right"]))
