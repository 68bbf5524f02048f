"""The paper's single-frame rules (Section II-C), with ravencam's choices and guards (docs/design.md, Rules).

Zoom: the weighted mean radius r of the projected objects around their centroid against the desired
ring R = ring·h_visible with band B = band·h_visible: r > R + B → out, r < R − B → in, unless one zoom
step would take the nearest object inside the minimum working distance. Pan/tilt: the centroid's
(u, v) on the image plane against T = tolerance·h_visible, per axis (``axes``: |u| > T → pan,
|v| > T → tilt) or as the paper's disk (``disk``: outside the disk of radius T, move on each axis whose
component exceeds T/√2). u > 0 (centroid right of centre) → pan right; v > 0 (above) → tilt up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ravencam.config.camera import StereoCamera
from ravencam.config.rules import ControlRules
from ravencam.control.proposal import Proposal
from ravencam.geometry.plane import ImagePlane, image_plane, image_plane_batch, visible_half_height
from ravencam.geometry.pose import CameraPose

__all__ = ["decide", "propose", "BatchProposals", "propose_batch", "ZOOM_CODES", "TILT_CODES", "PAN_CODES"]

ZOOM_CODES = ("none", "in", "out")
TILT_CODES = ("none", "up", "down")
PAN_CODES = ("none", "left", "right")


def _half_height(d_cam_mm, rules: ControlRules, camera: StereoCamera):
    return visible_half_height(d_cam_mm, rules.visible_height, rules.half_fov_deg, camera.cy, camera.fy)


def decide(
    plane: ImagePlane, rules: ControlRules = ControlRules(), camera: StereoCamera = StereoCamera()
) -> Proposal:
    """The move the rules propose for objects already on their image plane."""
    n_objects = len(plane.uv_mm)
    if n_objects == 0:
        return Proposal(note="no objects")
    hv = float(_half_height(plane.d_cam_mm, rules, camera))  # eq. 6
    ring, band, tol = rules.ring * hv, rules.band * hv, rules.tolerance * hv
    r = plane.mean_radius_mm
    u, v = float(plane.centroid_uv_mm[0]), float(plane.centroid_uv_mm[1])
    nearest = float(plane.depth_mm.min())
    zoom, guarded = "none", False
    if r > ring + band:
        zoom = "out"
    elif r < ring - band:
        guarded = nearest - rules.zoom_step_mm < rules.min_working_distance_mm
        zoom = "none" if guarded else "in"
    move_u, move_v = _outside(u, v, tol, rules.tolerance_shape)
    return Proposal(
        zoom=zoom,
        tilt=("up" if v > 0 else "down") if move_v else "none",
        pan=("right" if u > 0 else "left") if move_u else "none",
        n_objects=n_objects,
        centroid_uv_mm=(u, v),
        mean_radius_mm=r,
        d_cam_mm=plane.d_cam_mm,
        h_visible_mm=hv,
        ring_mm=ring,
        band_mm=band,
        tolerance_mm=tol,
        nearest_depth_mm=nearest,
        zoom_guarded=guarded,
        min_working_distance_mm=rules.min_working_distance_mm,
        tolerance_shape=rules.tolerance_shape,
    )


def _outside(u, v, tol, shape):
    """Which axes leave the tolerance region: per axis, or the paper's disk."""
    if shape == "disk":
        outside = np.hypot(u, v) > tol
        return outside & (np.abs(u) > tol / math.sqrt(2)), outside & (np.abs(v) > tol / math.sqrt(2))
    return np.abs(u) > tol, np.abs(v) > tol


def propose(
    points_arm: np.ndarray,
    pose: CameraPose | None = None,
    weights: np.ndarray | None = None,
    rules: ControlRules = ControlRules(),
    camera: StereoCamera = StereoCamera(),
) -> Proposal:
    """Proposal for ``(N, 3)`` arm-frame object positions seen from ``pose``; no objects → no move."""
    points = np.asarray(points_arm, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        return Proposal(note="no objects")
    if weights is not None and float(np.sum(weights)) <= 0:
        return Proposal(note="every object has weight 0")
    plane = image_plane(points, pose, weights, rules.projection)
    return decide(plane, rules, camera)


@dataclass(frozen=True)
class BatchProposals:
    """Proposals of F frames as code arrays: ``zoom`` ``(F,)`` indexes :data:`ZOOM_CODES`, likewise
    ``tilt`` and ``pan``; ``n_objects`` ``(F,)``; the deciding numbers ``(F,)`` / ``(F, 2)`` mm."""

    zoom: np.ndarray
    tilt: np.ndarray
    pan: np.ndarray
    n_objects: np.ndarray
    centroid_uv_mm: np.ndarray
    mean_radius_mm: np.ndarray
    h_visible_mm: np.ndarray

    def __len__(self) -> int:
        return len(self.zoom)

    def axes(self, i: int) -> tuple[str, str, str]:
        """(zoom, tilt, pan) words of frame ``i``."""
        return ZOOM_CODES[self.zoom[i]], TILT_CODES[self.tilt[i]], PAN_CODES[self.pan[i]]


def propose_batch(
    points_arm: np.ndarray,
    valid: np.ndarray,
    positions_mm: np.ndarray,
    bases: np.ndarray,
    weights: np.ndarray | None = None,
    rules: ControlRules = ControlRules(),
    camera: StereoCamera = StereoCamera(),
) -> BatchProposals:
    """:func:`propose` for F frames of up to N objects at once (the replay case).

    Args:
        points_arm: ``(F, N, 3)`` mm; valid: ``(F, N)``; positions_mm ``(F, 3)``; bases ``(F, 3, 3)``
            rows (h, v, n); weights ``(F, N)`` (default 1).
    """
    valid = np.asarray(valid, dtype=bool)
    w = np.ones(valid.shape) if weights is None else np.asarray(weights, dtype=np.float64)
    plane = image_plane_batch(points_arm, valid, w, positions_mm, bases, rules.projection)
    ok = plane["ok"]
    hv = _half_height(plane["d_cam_mm"], rules, camera)  # eq. 6
    ring, band, tol = rules.ring * hv, rules.band * hv, rules.tolerance * hv
    r = plane["mean_radius_mm"]
    guard = plane["nearest_depth_mm"] - rules.zoom_step_mm < rules.min_working_distance_mm
    zoom = np.where(r > ring + band, 2, np.where((r < ring - band) & ~guard, 1, 0))
    u, v = plane["centroid_uv_mm"][:, 0], plane["centroid_uv_mm"][:, 1]
    move_u, move_v = _outside(u, v, tol, rules.tolerance_shape)
    pan = np.where(move_u, np.where(u > 0, 2, 1), 0)
    tilt = np.where(move_v, np.where(v > 0, 1, 2), 0)
    zero = np.zeros(len(ok), dtype=np.int8)
    return BatchProposals(
        zoom=np.where(ok, zoom, zero).astype(np.int8),
        tilt=np.where(ok, tilt, zero).astype(np.int8),
        pan=np.where(ok, pan, zero).astype(np.int8),
        n_objects=np.where(ok, valid.sum(axis=1), 0),
        centroid_uv_mm=plane["centroid_uv_mm"],
        mean_radius_mm=r,
        h_visible_mm=np.where(ok, hv, 0.0),
    )
