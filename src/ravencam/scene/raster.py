"""Depth-buffered rasterisation of convex parts into a face-id buffer (numpy + OpenCV).

Pixel convention (as COCO and docs/design.md's ``cx = width / 2`` (Stereo)): pixel ``(i, j)`` covers
``[i, i + 1) × [j, j + 1)`` and its centre is ``(i + 0.5, j + 0.5)``. A point in the eye's OpenCV
camera coordinates ``(X, Y, Z)`` lands at ``u = fx·X/Z + cx``, ``v = fy·Y/Z + cy``.

Depth test on inverse depth ``1/Z``: on a plane it is affine in ``(u, v)``, so each face carries
three coefficients and a part's pixels get their exact depth from one gather, with no interpolation
across vertices. Within one convex part the front faces never overlap, so each part is filled with
its face labels by ``cv2.fillConvexPoly`` and tested against the buffer once.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ravencam.config import StereoCamera
from ravencam.geometry.projection import pinhole_px

__all__ = ["PartCoverage", "RasterResult", "rasterise", "clip_near", "NEAR_MM"]

NEAR_MM = 2.0
_SHIFT = 4  # fractional bits of polygon coordinates handed to OpenCV
_SCALE = float(1 << _SHIFT)


@dataclass(frozen=True)
class PartCoverage:
    """Where one part would show with nothing but the floor there: ``mask`` over ``box`` (x0, y0, x1, y1)."""

    box: tuple[int, int, int, int]
    mask: np.ndarray


@dataclass(frozen=True)
class RasterResult:
    """``face_ids`` ``(H, W)`` int16 or int32 (-1: floor plane, else a global face index), ``instance_map``
    ``(H, W)`` int16 (the part's instance id, 0 for the floor and background parts), the inverse depth
    ``inv_depth`` ``(H, W)`` float32 1/mm (0 where nothing is hit); ``coverage`` per part (or None);
    ``drawn_box`` where any part was drawn (None: nowhere)."""

    face_ids: np.ndarray
    instance_map: np.ndarray
    inv_depth: np.ndarray
    coverage: list[PartCoverage | None]
    drawn_box: tuple[int, int, int, int] | None  # union of the parts' boxes (x0, y0, x1, y1)


def clip_near(poly_cam: np.ndarray, near_mm: float = NEAR_MM) -> np.ndarray:
    """Sutherland–Hodgman clip of a convex polygon ``(K, 3)`` (camera coordinates) to ``Z ≥ near``."""
    out = []
    k = len(poly_cam)
    for i in range(k):
        a, b = poly_cam[i], poly_cam[(i + 1) % k]
        a_in, b_in = a[2] >= near_mm, b[2] >= near_mm
        if a_in:
            out.append(a)
        if a_in != b_in:
            t = (near_mm - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out) if out else np.zeros((0, 3))


def _fixed(points_px: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """``(K, 2)`` px → int32 with ``_SHIFT`` fractional bits, relative to ``offset``."""
    fixed = np.round((points_px - offset) * _SCALE)
    if np.abs(fixed).max() > 2**30:  # only near the near plane; keeps OpenCV's int32 sane
        np.clip(fixed, -(2**30), 2**30, out=fixed)
    return fixed.astype(np.int32)


def rasterise(
    camera: StereoCamera,
    points_cam: np.ndarray,
    faces: list[np.ndarray],
    normals_cam: np.ndarray,
    part_faces: list[tuple[int, int]],
    part_vertices: list[tuple[int, int]],
    part_instance: list[int],
    floor_plane: tuple[float, float, float],
    face_rgb: np.ndarray,
    image: np.ndarray,
    *,
    want_coverage: bool = False,
    near_mm: float = NEAR_MM,
) -> RasterResult:
    """Rasterise convex parts over a floor plane, painting their faces' colours into ``image``.

    Args:
        points_cam: ``(N, 3)`` mm, all vertices in the eye's OpenCV camera coordinates.
        faces: global face list, vertex indices into ``points_cam``.
        normals_cam: ``(F, 3)`` outward unit normals in camera coordinates.
        part_faces: per part, the ``[start, stop)`` range of its faces.
        part_vertices: per part, the ``[start, stop)`` range of its vertices.
        part_instance: per part, its instance id (0: background).
        floor_plane: ``(a, b, c)``: the floor's inverse depth is ``a·i + b·j + c`` 1/mm at pixel index
            ``(i, j)`` (clamped at 0: above the horizon nothing is hit).
        face_rgb: ``(F, 3)`` uint8 colour of each face.
        image: ``(H, W, 3)`` uint8, the floor as seen; the parts are painted into it in place.
        want_coverage: also return each part's unoccluded in-image mask (in front of the floor).
    """
    height, width = camera.height, camera.width
    fx, fy, cx, cy = camera.fx, camera.fy, camera.cx, camera.cy
    fa, fb, fc = (np.float32(x) for x in floor_plane)
    us_all = np.arange(width, dtype=np.float32)[None, :]
    vs_all = np.arange(height, dtype=np.float32)[:, None]
    zbuf = fa * us_all + (fb * vs_all + fc)
    np.maximum(zbuf, 0.0, out=zbuf)
    face_ids = np.full((height, width), -1, dtype=np.int16 if len(faces) < 2**15 else np.int32)
    instance_map = np.zeros((height, width), dtype=np.int16)
    coverage: list[PartCoverage | None] = []
    drawn = [width, height, 0, 0]

    z = points_cam[:, 2]
    safe_z = np.where(z > near_mm, z, np.inf)
    # Pixel coordinates shifted by -0.5: OpenCV fills around integer pixel centres.
    uv = pinhole_px(np.column_stack([points_cam[:, :2], safe_z]), camera) - 0.5

    # Plane of each face, n·X = d; front-facing where the eye (origin) is on the outer side (d < 0).
    first = np.array([f[0] for f in faces], dtype=np.intp) if faces else np.zeros(0, np.intp)
    d = np.einsum("ij,ij->i", normals_cam, points_cam[first]) if faces else np.zeros(0)
    front = d < -1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        # 1/Z = (n·r)/d with r = ((u - cx)/fx, (v - cy)/fy, 1), u, v at pixel centres (i + 0.5).
        coef_u = normals_cam[:, 0] / (fx * d)
        coef_v = normals_cam[:, 1] / (fy * d)
        coef_c = (normals_cam[:, 2] - normals_cam[:, 0] * cx / fx - normals_cam[:, 1] * cy / fy) / d
        coef_c = coef_c + 0.5 * (coef_u + coef_v)

    # Per-face lookup tables with a trailing entry for "no face" (index -1): zero depth, black.
    lut_u = np.append(coef_u, 0.0).astype(np.float32)
    lut_v = np.append(coef_v, 0.0).astype(np.float32)
    lut_c = np.append(coef_c, 0.0).astype(np.float32)
    lut_rgb = np.vstack([face_rgb.reshape(-1, 3), np.zeros((1, 3), np.uint8)])
    for (start, stop), (v0, v1), instance_id in zip(part_faces, part_vertices, part_instance):
        in_front = bool(np.all(z[v0:v1] >= near_mm))
        if in_front:
            # The whole part's box first: most pieces of a long shaft lie outside the image.
            pu, pv = uv[v0:v1, 0], uv[v0:v1, 1]
            x0 = max(0, int(np.floor(pu.min())))
            y0 = max(0, int(np.floor(pv.min())))
            x1 = min(width, int(np.ceil(pu.max())) + 1)
            y1 = min(height, int(np.ceil(pv.max())) + 1)
            polys = [(i, faces[i] - v0) for i in range(start, stop) if front[i]]  # the part's own vertices
        else:
            polys = []
            for i in range(start, stop):
                if front[i]:
                    clipped = clip_near(points_cam[faces[i]], near_mm)
                    if len(clipped) >= 3:
                        px = np.column_stack(
                            [
                                fx * clipped[:, 0] / clipped[:, 2] + cx - 0.5,
                                fy * clipped[:, 1] / clipped[:, 2] + cy - 0.5,
                            ]
                        )
                        polys.append((i, px))
            if polys:
                allpts = np.vstack([p for _, p in polys])
                x0 = max(0, int(np.floor(allpts[:, 0].min())))
                y0 = max(0, int(np.floor(allpts[:, 1].min())))
                x1 = min(width, int(np.ceil(allpts[:, 0].max())) + 1)
                y1 = min(height, int(np.ceil(allpts[:, 1].max())) + 1)
        if not polys or x1 <= x0 or y1 <= y0:
            coverage.append(None)
            continue
        drawn = [min(drawn[0], x0), min(drawn[1], y0), max(drawn[2], x1), max(drawn[3], y1)]
        labels = np.zeros((y1 - y0, x1 - x0), dtype=np.uint8)
        offset = np.array([x0, y0], dtype=np.float64)
        # fixed-point corners: once per part when every face's corners are its vertices, else per face
        part_fixed = _fixed(uv[v0:v1], offset) if in_front else None
        for k, (_, pts) in enumerate(polys, start=1):
            corners = part_fixed[pts] if part_fixed is not None else _fixed(pts, offset)
            cv2.fillConvexPoly(labels, corners, k, lineType=cv2.LINE_8, shift=_SHIFT)
        face_of_label = np.array([-1] + [i for i, _ in polys], dtype=face_ids.dtype)
        gids = np.take(face_of_label, labels)  # global face index per pixel; -1 takes the appended 0s
        inv = np.take(lut_u, gids) * us_all[:, x0:x1]
        inv += np.take(lut_v, gids) * vs_all[y0:y1]
        inv += np.take(lut_c, gids)
        zview = zbuf[y0:y1, x0:x1]
        win = inv > zview
        np.copyto(zview, inv, where=win)
        np.copyto(face_ids[y0:y1, x0:x1], gids, where=win)
        np.copyto(instance_map[y0:y1, x0:x1], np.int16(instance_id), where=win)
        cv2.copyTo(np.take(lut_rgb, gids, axis=0), win.view(np.uint8), image[y0:y1, x0:x1])
        if want_coverage:  # in front of the floor: a part standing on the board ends at its surface
            floor = fa * us_all[:, x0:x1] + (fb * vs_all[y0:y1] + fc)
            coverage.append(PartCoverage((x0, y0, x1, y1), inv > floor))
        else:
            coverage.append(None)
    box = tuple(drawn) if drawn[2] > drawn[0] else None
    return RasterResult(face_ids, instance_map, zbuf, coverage, box)
