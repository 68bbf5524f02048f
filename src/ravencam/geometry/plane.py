"""Weighted centroid and the image plane through it (paper eqs. 5–6).

The plane passes through the (weighted) centroid of the objects, spanned by h and v; its origin O is
where the optical axis meets it, O = C + d_cam·n with d_cam = n·(p_centroid − p_camera) (eq. 5).
Objects are projected onto it centrally, through the camera — what the image shows — or along n
(``paper``, as the original code did). In-plane coordinates (u, v) are mm along h and v from O.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ravencam.errors import GeometryError
from ravencam.geometry.pose import CameraPose

__all__ = ["ImagePlane", "weighted_centroid", "image_plane", "image_plane_batch", "visible_half_height"]


def _points_and_weights(points, weights) -> tuple[np.ndarray, np.ndarray, float]:
    """``(N, 3)`` points, ``(N,)`` weights and their positive sum, checked once for both callers."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        raise GeometryError("the centroid of zero points is undefined")
    w = np.ones(len(points)) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.shape != (len(points),):
        raise GeometryError(f"weights {w.shape} must be ({len(points)},), one per point")
    if not np.isfinite(points).all():
        raise GeometryError("points must be finite")
    if not (np.isfinite(w).all() and (w >= 0).all()):
        raise GeometryError(f"weights must be finite and ≥ 0, got {w.tolist()}")
    total = float(w.sum())
    if total <= 0:
        raise GeometryError("weights sum to zero: no object counts toward the centroid")
    return points, w, total


def weighted_centroid(points: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Σ wᵢ pᵢ / Σ wᵢ of ``(N, 3)`` points with ``(N,)`` weights ≥ 0 (equal weights: the mean).

    Raises:
        GeometryError: no points, non-finite points, a negative weight, or weights that sum to zero.
    """
    points, w, total = _points_and_weights(points, weights)
    return w @ points / total


def visible_half_height(
    d_cam_mm: np.ndarray | float,
    mode: Literal["paper", "intrinsics"],
    half_fov_deg: float = 30.0,
    cy_px: float = 360.0,
    fy_px: float = 700.0,
) -> np.ndarray | float:
    """Half height of the plane in view, centre to top edge (eq. 6: d_cam·tan 30°, or d_cam·cy/fy)."""
    if mode == "paper":
        return d_cam_mm * np.tan(np.radians(half_fov_deg))  # eq. 6
    return d_cam_mm * cy_px / fy_px


@dataclass(frozen=True)
class ImagePlane:
    """The image plane of one frame and the objects projected on it.

    ``uv_mm`` ``(N, 2)`` object coordinates along (h, v) from the origin O; ``centroid_uv_mm`` ``(2,)``;
    ``d_cam_mm`` the camera-to-plane distance (eq. 5); ``origin_arm`` ``(3,)`` O in the arm frame;
    ``mean_radius_mm`` the weighted mean distance of the projected objects from the centroid;
    ``depth_mm`` ``(N,)`` each object's depth along n.
    """

    d_cam_mm: float
    origin_arm: np.ndarray
    centroid_arm: np.ndarray
    centroid_uv_mm: np.ndarray
    uv_mm: np.ndarray
    mean_radius_mm: float
    depth_mm: np.ndarray


def image_plane(
    points_arm: np.ndarray,
    pose: CameraPose | None = None,
    weights: np.ndarray | None = None,
    projection: Literal["central", "paper"] = "central",
) -> ImagePlane:
    """Project ``(N, 3)`` arm-frame object positions onto the image plane through their centroid.

    Raises:
        GeometryError: no points, bad weights, or an object not in front of the camera (depth ≤ 0)
            when projecting centrally.
    """
    pose = pose or CameraPose.identity()
    points, w, total = _points_and_weights(points_arm, weights)
    c, rows = pose.position_mm, pose.rows
    centroid = w @ points / total
    along = (points - c) @ rows.T  # (N, 3): each object along h, v, n from the camera
    centroid_along = (centroid - c) @ rows.T
    d_cam = float(centroid_along[2])  # eq. 5
    if d_cam <= 0:
        raise GeometryError(
            f"the centroid lies {d_cam:.3f} mm along the optical axis: not in front of the camera"
        )
    origin = c + d_cam * rows[2]
    depth = along[:, 2]
    if projection == "central":
        if np.any(depth <= 0):
            bad = int(np.flatnonzero(depth <= 0)[0])
            raise GeometryError(
                f"object {bad} lies {depth[bad]:.3f} mm along the optical axis: not in front of the camera"
            )
        uv = (
            along[:, :2] * (d_cam / depth)[:, None]
        )  # the ray C → p meets the plane at C + (d_cam/depth)·(p − C)
    else:
        uv = along[:, :2].copy()  # along n: (p − O)·h = (p − C)·h since n ⟂ h, v
    centroid_uv = centroid_along[:2]
    radii = np.hypot(uv[:, 0] - centroid_uv[0], uv[:, 1] - centroid_uv[1])
    mean_radius = float(w @ radii / total)
    return ImagePlane(d_cam, origin, centroid, centroid_uv, uv, mean_radius, depth)


def image_plane_batch(
    points_arm: np.ndarray,
    valid: np.ndarray,
    weights: np.ndarray,
    positions_mm: np.ndarray,
    bases: np.ndarray,
    projection: Literal["central", "paper"] = "central",
) -> dict[str, np.ndarray]:
    """:func:`image_plane` over F frames of up to N objects, vectorised.

    Args:
        points_arm: ``(F, N, 3)`` mm; valid: ``(F, N)`` bool; weights: ``(F, N)``;
        positions_mm: ``(F, 3)``; bases: ``(F, 3, 3)`` rows (h, v, n).

    Returns:
        A dict of arrays: ``ok`` ``(F,)`` (frame has a positive weight sum and every counted object in
        front of the camera), ``d_cam_mm`` ``(F,)``, ``centroid_uv_mm`` ``(F, 2)``, ``mean_radius_mm``
        ``(F,)``, ``nearest_depth_mm`` ``(F,)``; frames that are not ok hold zeros.
    """
    points = np.asarray(points_arm, dtype=np.float64)
    w = np.where(valid, np.asarray(weights, dtype=np.float64), 0.0)
    total = w.sum(axis=1)
    has = total > 0
    safe_total = np.where(has, total, 1.0)
    centroid = (w[..., None] * points).sum(axis=1) / safe_total[:, None]
    h, v, n = bases[:, 0], bases[:, 1], bases[:, 2]
    c = np.asarray(positions_mm, dtype=np.float64)
    d_cam = np.einsum("fk,fk->f", n, centroid - c)  # eq. 5
    rel = points - c[:, None, :]
    depth = np.einsum("fnk,fk->fn", rel, n)
    counted = valid & (w > 0)
    in_front = np.where(counted, depth > 0, True).all(axis=1) & (d_cam > 0)
    ok = has & in_front
    origin = c + d_cam[:, None] * n
    if projection == "central":
        scale = np.where(counted & (depth > 0), d_cam[:, None] / np.where(depth > 0, depth, 1.0), 0.0)
        u = np.einsum("fnk,fk->fn", rel, h) * scale
        vv = np.einsum("fnk,fk->fn", rel, v) * scale
    else:
        rel_o = points - origin[:, None, :]
        u = np.einsum("fnk,fk->fn", rel_o, h)
        vv = np.einsum("fnk,fk->fn", rel_o, v)
    cu = np.einsum("fk,fk->f", centroid - origin, h)
    cv = np.einsum("fk,fk->f", centroid - origin, v)
    radii = np.hypot(u - cu[:, None], vv - cv[:, None])
    mean_radius = (w * radii).sum(axis=1) / safe_total
    nearest = np.where(valid, depth, np.inf).min(
        axis=1, initial=np.inf
    )  # guard: every object, weighted or not
    zero = np.zeros_like(d_cam)
    return {
        "ok": ok,
        "d_cam_mm": np.where(ok, d_cam, zero),
        "centroid_uv_mm": np.where(ok[:, None], np.stack([cu, cv], axis=-1), 0.0),
        "mean_radius_mm": np.where(ok, mean_radius, zero),
        "nearest_depth_mm": np.where(ok, nearest, zero),
    }
