"""3-D error of stereo detections against the renderer's truth, through the geometry layer.

Each pair's detections go through the pipeline's own path, :func:`ravencam.pipeline.frame.analyze_frame`
(pairing, triangulation with ``triangulation.row`` and the other settings), with the pair's camera model
and its true camera pose (the camera's own, so the arm's mount is not applied again); each triangulated
object is matched to the true object of its class whose reference point (a grasper's jaw tip, a block's
centroid) lies nearest. The same figures from the truth's own detections
(:func:`ravencam.scene.truth_detections`) give the floor that geometry alone leaves.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ravencam.config.camera import StereoCamera
from ravencam.config.settings import Settings
from ravencam.geometry.detections import StereoDetections
from ravencam.geometry.pose import CameraPose
from ravencam.pipeline.frame import analyze_frame

__all__ = ["StereoReport", "stereo_errors"]

DEPTH_RANGE_MM = (120.0, 350.0)  # the working range of the targets (docs/design.md)


@dataclass(frozen=True)
class StereoReport:
    """Per matched object: its class, true depth and 3-D error; ``expected`` counts the true objects in
    view in both eyes within ``depth_range_mm`` (the denominator of ``found``)."""

    labels: tuple[str, ...]
    depth_mm: tuple[float, ...]
    error_mm: tuple[float, ...]
    expected: int
    depth_range_mm: tuple[float, float] = DEPTH_RANGE_MM

    def summary(self) -> dict[str, Any]:
        """Median, mean, 90th percentile and count of the 3-D errors (mm), overall and per class."""

        def stats(errors: Sequence[float]) -> dict[str, Any]:
            e = np.asarray(errors, dtype=np.float64)
            if not len(e):
                return {"count": 0, "median": None, "mean": None, "p90": None}
            return {
                "count": int(len(e)),
                "median": float(np.median(e)),
                "mean": float(np.mean(e)),
                "p90": float(np.percentile(e, 90)),
            }

        per_class = {
            label: stats([e for lb, e in zip(self.labels, self.error_mm) if lb == label])
            for label in sorted(set(self.labels))
        }
        return {
            "depth_range_mm": list(self.depth_range_mm),
            "expected": self.expected,
            "found": len(self.error_mm) / self.expected if self.expected else None,
            "error_mm": stats(self.error_mm),
            "per_class": per_class,
        }


def _reference_mm(obj: dict[str, Any]) -> np.ndarray:
    return np.asarray(obj.get("tip_mm", obj["centre_mm"]), dtype=np.float64)


def _eye_reference_px(eye: dict[str, Any]) -> list[float]:
    return eye["tip_px"] if eye.get("tip_px") is not None else eye["centre_px"]


def _inside(px: Sequence[float], camera: StereoCamera) -> bool:
    return 0.0 <= px[0] <= camera.width and 0.0 <= px[1] <= camera.height


def stereo_errors(
    entries: Sequence[dict[str, Any]],
    detections: Sequence[StereoDetections],
    settings: Settings = Settings(),
    *,
    depth_range_mm: tuple[float, float] = DEPTH_RANGE_MM,
    match_mm: float = 30.0,
) -> StereoReport:
    """The 3-D errors of ``detections[i]``, the detections of pair ``entries[i]`` (``truth.jsonl``).

    A true object counts when its reference point projects inside both images, no border cuts a block,
    and its depth lies in ``depth_range_mm``. Triangulated objects and true objects of one class are
    matched nearest first; a match farther than ``match_mm`` counts as not found.
    """
    if len(entries) != len(detections):
        raise ValueError(f"{len(entries)} truth entries but {len(detections)} detection pairs")
    labels: list[str] = []
    depths: list[float] = []
    errors: list[float] = []
    expected = 0
    lo, hi = depth_range_mm
    for entry, dets in zip(entries, detections):
        camera = StereoCamera(**entry["camera"])
        pose = CameraPose(
            np.asarray(entry["pose"]["position_mm"], dtype=np.float64),
            np.asarray(entry["pose"]["optical_axis"], dtype=np.float64),
            np.asarray(entry["pose"]["horizontal"]) if entry["pose"].get("horizontal") else None,
        )
        wanted = [
            o
            for o in entry["objects"]
            if lo <= o["depth_mm"] <= hi
            and all(_inside(_eye_reference_px(o[e]), camera) for e in ("left", "right"))
            and ("tip_mm" in o or not (o["left"]["truncated"] or o["right"]["truncated"]))
        ]
        expected += len(wanted)
        if not wanted:
            continue
        analysis = analyze_frame(
            dets, settings=settings.model_copy(update={"camera": camera}), camera_pose=pose
        )
        pairing, tri = analysis.pairing, analysis.triangulation
        candidates = []
        for k, pair in enumerate(pairing.pairs):
            if not tri.valid[k]:
                continue
            for t, obj in enumerate(wanted):
                if obj["label"] == pair.label:
                    d = float(np.linalg.norm(tri.points_arm[k] - _reference_mm(obj)))
                    if d <= match_mm:
                        candidates.append((d, k, t))
        used_k: set[int] = set()
        used_t: set[int] = set()
        for d, k, t in sorted(candidates):
            if k in used_k or t in used_t:
                continue
            used_k.add(k)
            used_t.add(t)
            labels.append(wanted[t]["label"])
            depths.append(float(wanted[t]["depth_mm"]))
            errors.append(d)
    return StereoReport(tuple(labels), tuple(depths), tuple(errors), expected, depth_range_mm)
