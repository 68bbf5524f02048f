"""Stereo triangulation of paired pixel points (paper eqs. 1–4, generalised to fx, fy, cx, cy)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ravencam.config.camera import StereoCamera
from ravencam.geometry.pose import CameraPose

__all__ = ["Triangulation", "triangulate", "triangulate_batch", "MIN_DISPARITY_PX"]

# Pairs with less disparity than this are reported invalid instead of being divided by.
MIN_DISPARITY_PX = 1e-6


@dataclass(frozen=True)
class Triangulation:
    """Triangulated pairs; rows where ``valid`` is False hold zeros, never NaN or inf.

    ``points_arm`` ``(..., N, 3)`` mm in the arm frame; ``depth_mm`` ``(..., N)`` along n (eq. 1);
    ``disparity_px`` ``(..., N)`` = L_px − R_px; ``valid`` ``(..., N)`` bool.
    """

    points_arm: np.ndarray
    depth_mm: np.ndarray
    disparity_px: np.ndarray
    valid: np.ndarray


def _camera_coordinates(
    left_px: np.ndarray, right_px: np.ndarray, camera: StereoCamera, row: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(d, d_h, d_v, disparity, valid) for ``(..., N, 2)`` pixel arrays, all ``(..., N)``."""
    left_px = np.asarray(left_px, dtype=np.float64)
    right_px = np.asarray(right_px, dtype=np.float64)
    if left_px.shape != right_px.shape or left_px.shape[-1:] != (2,):
        raise ValueError(f"left_px {left_px.shape} and right_px {right_px.shape} must both be (..., N, 2)")
    s = camera.baseline_mm
    disparity = left_px[..., 0] - right_px[..., 0]
    y = right_px[..., 1] if row == "right" else 0.5 * (left_px[..., 1] + right_px[..., 1])
    # a NaN or inf in any coordinate makes the disparity or the row non-finite
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(disparity) & np.isfinite(y) & (disparity > MIN_DISPARITY_PX)
    everything = bool(valid.all())
    safe = disparity if everything else np.where(valid, disparity, 1.0)  # never divide by ≤ 0 or NaN
    d = camera.fx * s / safe  # eq. 1
    d_h = s * (0.5 + (right_px[..., 0] - camera.cx) / safe)  # eq. 2
    d_v = d * (camera.cy - y) / camera.fy  # eq. 3 (d·(cy − y)/fy = S·(cy − y)/disparity when fx = fy)
    if everything:
        return d, d_h, d_v, disparity, valid
    zero = np.zeros_like(d)
    with np.errstate(invalid="ignore"):
        return (
            np.where(valid, d, zero),
            np.where(valid, d_h, zero),
            np.where(valid, d_v, zero),
            np.where(np.isfinite(disparity), disparity, zero),
            valid,
        )


def triangulate(
    left_px: np.ndarray,
    right_px: np.ndarray,
    camera: StereoCamera,
    pose: CameraPose | None = None,
    row: Literal["mean", "right"] = "mean",
) -> Triangulation:
    """Arm-frame positions of paired points of a rectified stereo pair.

    Args:
        left_px, right_px: ``(N, 2)`` px, the same physical point in each eye.
        camera: the rectified stereo camera.
        pose: camera pose in the arm frame; ``None`` uses the camera frame (C = 0, n = +x, h = +z).
        row: which image row stands for the pair: ``mean`` of both eyes, or the paper's ``right``.

    Returns:
        A :class:`Triangulation`; pairs with zero, negative or non-finite disparity are invalid.
    """
    pose = pose or CameraPose.identity()
    d, d_h, d_v, disparity, valid = _camera_coordinates(left_px, right_px, camera, row)
    offsets = np.stack([d_h, d_v, d], axis=-1)  # (N, 3) along (h, v, n)
    points = pose.position_mm + offsets @ pose.rows  # eq. 4: P = C + d·n + d_h·h + d_v·v
    points[~valid] = 0.0
    return Triangulation(points, d, disparity, valid)


def triangulate_batch(
    left_px: np.ndarray,
    right_px: np.ndarray,
    camera: StereoCamera,
    positions_mm: np.ndarray,
    bases: np.ndarray,
    row: Literal["mean", "right"] = "mean",
) -> Triangulation:
    """:func:`triangulate` over many frames at once.

    Args:
        left_px, right_px: ``(F, N, 2)`` px (pad missing pairs with NaN; they come back invalid).
        positions_mm: ``(F, 3)`` camera positions C in the arm frame.
        bases: ``(F, 3, 3)`` rows (h, v, n) per frame, as :func:`stack_bases` builds them.
    """
    d, d_h, d_v, disparity, valid = _camera_coordinates(left_px, right_px, camera, row)
    bases = np.asarray(bases, dtype=np.float64)
    offsets = np.stack([d_h, d_v, d], axis=-1)  # (F, N, 3) in (h, v, n)
    points = np.asarray(positions_mm, dtype=np.float64)[:, None, :] + offsets @ bases  # eq. 4, per frame
    points = np.where(valid[..., None], points, 0.0)
    return Triangulation(points, d, disparity, valid)
