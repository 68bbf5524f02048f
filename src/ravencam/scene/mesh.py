"""Convex polyhedra, the one primitive the renderer draws, and their constructors.

Every object of a scene is a union of convex parts. A convex part seen from outside shows its front
faces without overlap, so the rasteriser can draw one part without sorting its faces and needs the
depth buffer only between parts.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ravencam.geometry.pose import rotation_of_vector

__all__ = ["ConvexPart", "prism", "loft", "box", "cylinder", "rotation_about", "frame_from_axis"]


@dataclass(frozen=True)
class ConvexPart:
    """A convex polyhedron in some frame (mm).

    ``vertices_mm`` is ``(V, 3)``; ``faces`` a tuple of vertex index arrays, one planar convex polygon
    each (any winding); ``normals`` ``(F, 3)`` unit outward normals and ``face_centres_mm`` ``(F, 3)``,
    both computed on construction.
    """

    vertices_mm: np.ndarray
    faces: tuple[np.ndarray, ...]
    normals: np.ndarray
    face_centres_mm: np.ndarray

    @classmethod
    def from_faces(cls, vertices_mm: np.ndarray, faces: list[list[int]]) -> ConvexPart:
        """A part from its vertices ``(V, 3)`` and faces (vertex index lists, any winding)."""
        verts = np.asarray(vertices_mm, dtype=np.float64)
        centre = verts.mean(axis=0)
        normals = np.empty((len(faces), 3))
        centres = np.empty((len(faces), 3))
        by_size: dict[int, list[int]] = {}
        for i, face in enumerate(faces):
            by_size.setdefault(len(face), []).append(i)
        for members in by_size.values():  # faces of one vertex count at once
            poly = verts[np.array([faces[i] for i in members])]  # (m, k, 3)
            # Newell's method (the sum of edge cross products): robust for any planar polygon.
            a, b = poly, np.roll(poly, -1, axis=1)
            n = np.stack(
                [
                    (a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]).sum(axis=1),
                    (a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]).sum(axis=1),
                    (a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]).sum(axis=1),
                ],
                axis=1,
            )
            n /= np.linalg.norm(n, axis=1, keepdims=True)
            mid = poly.mean(axis=1)
            n *= np.where(np.einsum("ij,ij->i", n, mid - centre) < 0, -1.0, 1.0)[:, None]  # outward
            normals[members] = n
            centres[members] = mid
        for arr in (verts, normals, centres):
            arr.flags.writeable = False  # constructors are cached: parts are shared
        return cls(verts, tuple(np.asarray(f, dtype=np.intp) for f in faces), normals, centres)

    def transformed(self, rotation: np.ndarray, translation_mm: np.ndarray) -> ConvexPart:
        """The part moved by ``x ↦ R x + t`` (``R`` a ``(3, 3)`` rotation)."""
        rot = np.asarray(rotation, dtype=np.float64)
        t = np.asarray(translation_mm, dtype=np.float64)
        return ConvexPart(
            self.vertices_mm @ rot.T + t, self.faces, self.normals @ rot.T, self.face_centres_mm @ rot.T + t
        )

    @property
    def centroid_mm(self) -> np.ndarray:
        """Centroid of the solid ``(3,)`` mm (exact for prisms and lofts of similar outlines)."""
        return self.vertices_mm.mean(axis=0)


def loft(
    outline_a: np.ndarray,
    outline_b: np.ndarray,
    z_a_mm: float,
    z_b_mm: float,
    caps: tuple[bool, bool] = (True, True),
) -> ConvexPart:
    """The convex solid between two convex outlines ``(K, 2)`` (x, y) at heights ``z_a`` and ``z_b``.

    Both outlines list corresponding vertices in the same order (a tapered prism). ``caps`` leaves
    out the end faces of a piece that continues into another (no seam where two pieces meet).
    """
    a = np.asarray(outline_a, dtype=np.float64)
    b = np.asarray(outline_b, dtype=np.float64)
    k = len(a)
    verts = np.vstack([np.column_stack([a, np.full(k, z_a_mm)]), np.column_stack([b, np.full(k, z_b_mm)])])
    faces = [f for f, keep in zip([list(range(k)), list(range(k, 2 * k))], caps) if keep]
    faces += [[i, (i + 1) % k, k + (i + 1) % k, k + i] for i in range(k)]
    return ConvexPart.from_faces(verts, faces)


def prism(outline: np.ndarray, height_mm: float) -> ConvexPart:
    """A convex outline ``(K, 2)`` extruded along z from ``-height/2`` to ``+height/2``."""
    return loft(outline, outline, -0.5 * height_mm, 0.5 * height_mm)


@lru_cache(maxsize=512)
def box(
    size_x_mm: float, size_y_mm: float, size_z_mm: float, caps: tuple[bool, bool] = (True, True)
) -> ConvexPart:
    """An axis-aligned box centred at the origin (cached: parts are immutable); ``caps``: its z ends."""
    hx, hy = 0.5 * size_x_mm, 0.5 * size_y_mm
    outline = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    return loft(outline, outline, -0.5 * size_z_mm, 0.5 * size_z_mm, caps)


@lru_cache(maxsize=512)
def cylinder(
    radius_mm: float, z0_mm: float, z1_mm: float, sides: int = 12, caps: tuple[bool, bool] = (True, True)
) -> ConvexPart:
    """A regular ``sides``-gon prism approximating a cylinder along z from ``z0`` to ``z1`` (cached)."""
    ang = np.linspace(0.0, 2.0 * np.pi, sides, endpoint=False)
    outline = radius_mm * np.column_stack([np.cos(ang), np.sin(ang)])
    return loft(outline, outline, z0_mm, z1_mm, caps)


def rotation_about(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """``(3, 3)`` rotation by ``angle_rad`` about the unit ``axis`` (right-handed)."""
    k = np.asarray(axis, dtype=np.float64)
    return rotation_of_vector(angle_rad * k / np.linalg.norm(k))


def frame_from_axis(axis: np.ndarray, roll_rad: float = 0.0) -> np.ndarray:
    """A rotation whose third column is ``axis`` and whose first column is horizontal before ``roll``.

    Used to place parts built along local z (shafts, jaws) in the arm frame (+y up).
    """
    z = np.asarray(axis, dtype=np.float64)
    z = z / np.linalg.norm(z)
    x = np.cross(np.array([0.0, 1.0, 0.0]), z)
    if np.linalg.norm(x) < 1e-9:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    rot = np.column_stack([x, y, z])
    return rot @ rotation_about(np.array([0.0, 0.0, 1.0]), roll_rad)
