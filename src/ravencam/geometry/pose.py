"""Camera pose in the arm frame and the camera basis (h, v, n) of docs/design.md, Camera basis."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ravencam.errors import DegenerateBasisError, GeometryError

__all__ = ["CameraPose", "camera_basis", "stack_bases", "rotation_of_vector", "VERTICAL_LIMIT"]

# |n_y| above this: the camera looks (nearly) straight up or down and h ∝ (−n_z, 0, n_x) is undefined.
VERTICAL_LIMIT = 0.999


def _unit(vec: np.ndarray, name: str) -> np.ndarray:
    vec = np.asarray(vec, dtype=np.float64).reshape(-1)
    if vec.shape != (3,) or not np.all(np.isfinite(vec)):
        raise GeometryError(f"{name} must be three finite numbers, got {vec.tolist()}")
    norm = float(np.linalg.norm(vec))
    if norm < 1e-12:
        raise GeometryError(f"{name} must not be the zero vector")
    return vec / norm


def camera_basis(
    optical_axis: np.ndarray, horizontal: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The camera basis ``(h, v, n)`` in the arm frame, each ``(3,)`` unit.

    ``n`` is the optical axis; ``h`` horizontal (no y component when derived), pointing to the image's
    right; ``v = h × n``, pointing to the image's top. (h, v, n) is left-handed.

    If ``horizontal`` is given it is made orthogonal to ``n`` (Gram–Schmidt) and used; otherwise
    ``h ∝ (−n_z, 0, n_x)``, which is undefined when ``|n_y| > 0.999``.

    Raises:
        DegenerateBasisError: ``horizontal`` is missing and the camera looks straight up or down, or
            ``horizontal`` is parallel to ``n``.
    """
    n = _unit(optical_axis, "optical_axis")
    if horizontal is None:
        if abs(n[1]) > VERTICAL_LIMIT:
            raise DegenerateBasisError(
                f"optical_axis {np.round(n, 6).tolist()} has |n_y| = {abs(n[1]):.6f} > {VERTICAL_LIMIT}: "
                "the camera looks straight up or down, so 'horizontal' must be given"
            )
        h = np.array([-n[2], 0.0, n[0]])
    else:
        h = np.asarray(horizontal, dtype=np.float64).reshape(-1)
        if h.shape != (3,) or not np.all(np.isfinite(h)):
            raise GeometryError(f"horizontal must be three finite numbers, got {h.tolist()}")
        if np.linalg.norm(h - np.dot(h, n) * n) < 1e-9 * max(1.0, np.linalg.norm(h)):
            raise DegenerateBasisError(f"horizontal {h.tolist()} is parallel to optical_axis {n.tolist()}")
        h = h - np.dot(h, n) * n
    h = h / np.linalg.norm(h)
    v = np.cross(h, n)
    return h, v, n


@dataclass(frozen=True)
class CameraPose:
    """Where the stereo camera is and where it looks, in the arm frame (mm).

    ``position_mm`` is the midpoint between the eyes (C); ``optical_axis`` the viewing direction (n);
    ``horizontal`` optional (h), given by the arm from its pan angle. Without a pose the camera frame
    itself is used: ``CameraPose.identity()`` has C = 0, n = +x, h = +z.
    """

    position_mm: np.ndarray
    optical_axis: np.ndarray
    horizontal: np.ndarray | None = None
    _basis: tuple[np.ndarray, np.ndarray, np.ndarray] = field(init=False, repr=False, compare=False)
    _rows: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        c = np.asarray(self.position_mm, dtype=np.float64).reshape(-1)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise GeometryError(f"position_mm must be three finite numbers, got {c.tolist()}")
        h, v, n = camera_basis(self.optical_axis, self.horizontal)
        object.__setattr__(self, "position_mm", c)
        object.__setattr__(self, "optical_axis", n)
        if self.horizontal is not None:
            object.__setattr__(self, "horizontal", h)
        object.__setattr__(self, "_basis", (h, v, n))
        rows = np.stack([h, v, n])
        rows.flags.writeable = False
        object.__setattr__(self, "_rows", rows)

    @classmethod
    def identity(cls) -> CameraPose:
        return cls(np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]))

    @property
    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(h, v, n)``, each ``(3,)`` unit, in the arm frame."""
        return self._basis

    @property
    def rows(self) -> np.ndarray:
        """``(3, 3)`` read-only, rows (h, v, n): ``(p − C) @ rows.T`` gives coordinates along h, v, n."""
        return self._rows

    @property
    def cam_from_arm(self) -> np.ndarray:
        """``(3, 3)`` rotation taking arm-frame vectors to OpenCV camera axes (x right, y down, z fwd)."""
        h, v, n = self._basis
        return np.stack([h, -v, n])

    def to_camera(self, points_arm: np.ndarray) -> np.ndarray:
        """``(N, 3)`` arm-frame points → ``(N, 3)`` OpenCV camera coordinates of the midpoint camera."""
        return (np.asarray(points_arm, dtype=np.float64) - self.position_mm) @ self.cam_from_arm.T

    def to_arm(self, points_cam: np.ndarray) -> np.ndarray:
        """``(N, 3)`` OpenCV camera coordinates → ``(N, 3)`` arm-frame points."""
        return np.asarray(points_cam, dtype=np.float64) @ self.cam_from_arm + self.position_mm

    def eye_positions_mm(self, baseline_mm: float) -> tuple[np.ndarray, np.ndarray]:
        """Left and right eye centres: C ∓ (S/2)·h."""
        h = self._basis[0]
        return self.position_mm - 0.5 * baseline_mm * h, self.position_mm + 0.5 * baseline_mm * h

    def with_mount(self, translation_mm, rotation_rad) -> CameraPose:
        """The pose of the stereo camera given the arm's reported pose and a mount offset.

        Both vectors are in the reported basis (h, v, n); the rotation is a rotation vector.
        """
        if not any(translation_mm) and not any(rotation_rad):  # the default mount: nothing to do, fast
            return self
        t = np.asarray(translation_mm, dtype=np.float64)
        r = np.asarray(rotation_rad, dtype=np.float64)
        h, v, n = self._basis
        basis = np.stack([h, v, n])  # rows
        c = self.position_mm + t @ basis
        rot = rotation_of_vector(r @ basis)
        return CameraPose(c, rot @ n, rot @ h)

    def to_json(self) -> dict:
        out = {"position_mm": self.position_mm.tolist(), "optical_axis": self.optical_axis.tolist()}
        if self.horizontal is not None:
            out["horizontal"] = self.horizontal.tolist()
        return out


def rotation_of_vector(rvec: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rotation of the rotation vector ``rvec`` (axis × angle, rad; Rodrigues' formula)."""
    rvec = np.asarray(rvec, dtype=np.float64)
    theta = float(np.linalg.norm(rvec))
    if theta < 1e-15:
        return np.eye(3)
    k = rvec / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * (kx @ kx)


def stack_bases(poses: list[CameraPose] | tuple[CameraPose, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Positions ``(F, 3)`` mm and bases ``(F, 3, 3)`` (rows h, v, n) of many poses, for batch forms."""
    positions = np.stack([p.position_mm for p in poses]) if poses else np.zeros((0, 3))
    bases = np.stack([np.stack(p.basis) for p in poses]) if poses else np.zeros((0, 3, 3))
    return positions, bases
