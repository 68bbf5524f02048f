"""The scene model: a peg board, blocks, graspers and distractors in the arm frame (mm, +y up).

All objects are frozen dataclasses; a scene changes by building a new one (``dataclasses.replace``),
which is what the scripted motions do. Instances of interest are the graspers then the blocks, in
that order; their instance ids (1-based) are stable across the frames of a motion. Classes holding
arrays compare by identity (``eq=False``): compare their fields where a test needs to.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ravencam.scene.mesh import ConvexPart, box, cylinder, frame_from_axis, prism, rotation_about

__all__ = [
    "Material",
    "Board",
    "Peg",
    "Block",
    "Grasper",
    "Bar",
    "Glare",
    "Lighting",
    "Imaging",
    "Scene",
    "RenderPart",
    "UP",
]

UP = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class Material:
    """Albedo ``(3,)`` RGB in [0, 1], specular strength and Blinn–Phong exponent."""

    albedo: tuple[float, float, float]
    specular: float = 0.1
    shininess: float = 20.0


@dataclass(frozen=True, eq=False)
class Board:
    """The peg board: a textured rectangle on the horizontal plane ``y = centre_mm[1]``.

    ``texture`` is ``(H, W, 3)`` uint8 RGB covering the board (``size_mm`` along its u, w axes, which
    are arm x and z turned by ``yaw_rad`` about +y) and ``margin_mm`` of drape around it, so that
    shadows near the board fall on the drape too; farther out the drape is plain ``drape_rgb``.
    """

    centre_mm: np.ndarray
    size_mm: tuple[float, float]
    texture: np.ndarray = field(repr=False)
    yaw_rad: float = 0.0
    drape_rgb: tuple[int, int, int] = (40, 46, 60)
    margin_mm: float = 0.0

    @property
    def texture_size_mm(self) -> tuple[float, float]:
        """What the texture covers: the board and its margin, mm along (u, w)."""
        return self.size_mm[0] + 2 * self.margin_mm, self.size_mm[1] + 2 * self.margin_mm

    @property
    def texture_px_per_mm(self) -> float:
        return self.texture.shape[1] / self.texture_size_mm[0]

    @property
    def texture_origin_mm(self) -> np.ndarray:
        """Arm-frame point at the texture's corner (its pixel edge 0, 0)."""
        su, sw = self.texture_size_mm
        return self.point(-0.5 * su, -0.5 * sw)

    @property
    def height_mm(self) -> float:
        return float(self.centre_mm[1])

    @property
    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        """The board's in-plane unit axes ``(u, w)`` in the arm frame (along the texture's x and y)."""
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        return np.array([c, 0.0, -s]), np.array([s, 0.0, c])

    def point(self, u_mm: float, w_mm: float, height_mm: float = 0.0) -> np.ndarray:
        """Arm-frame point at board coordinates ``(u, w)`` from the centre, ``height_mm`` above it."""
        au, aw = self.axes
        return self.centre_mm + u_mm * au + w_mm * aw + height_mm * UP


@dataclass(frozen=True, eq=False)
class Peg:
    """A peg standing on the board at ``base_mm``."""

    base_mm: np.ndarray
    radius_mm: float = 2.0
    height_mm: float = 20.0
    material: Material = Material((0.85, 0.85, 0.8), 0.2, 30.0)

    def parts(self) -> list[ConvexPart]:
        return [
            cylinder(float(self.radius_mm), 0.0, float(self.height_mm), 10).transformed(
                _Z_TO_UP, self.base_mm
            )
        ]


_Z_TO_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # local z → arm +y


def _triangle(side_mm: float) -> np.ndarray:
    """``(3, 2)`` corners of an equilateral triangle centred on its centroid."""
    r = side_mm / np.sqrt(3.0)  # circumradius
    ang = np.pi / 2 + np.array([0.0, 2 * np.pi / 3, 4 * np.pi / 3])
    return r * np.column_stack([np.cos(ang), np.sin(ang)])


@lru_cache(maxsize=256)
def _triangle_block(side_mm: float, height_mm: float, hole: float) -> tuple[ConvexPart, ...]:
    """A triangular prism, or with ``hole > 0`` a triangular ring around a hole ``hole·side`` wide.

    The ring is three convex strips, one per side, meeting on the corner diagonals; the faces where
    they meet are left out, so no seam shows.
    """
    if hole <= 0:
        return (prism(_triangle(side_mm), height_mm),)
    outer, inner = _triangle(side_mm), _triangle(hole * side_mm)
    lo, hi = -0.5 * height_mm, 0.5 * height_mm
    strips = []
    for i in range(3):
        j = (i + 1) % 3
        quad = np.array([outer[i], outer[j], inner[j], inner[i]])
        verts = np.vstack([np.column_stack([quad, np.full(4, lo)]), np.column_stack([quad, np.full(4, hi)])])
        faces = [[0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 5, 4], [3, 2, 6, 7]]  # bottom, top, outer, inner
        strips.append(ConvexPart.from_faces(verts, faces))
    return tuple(strips)


@dataclass(frozen=True, eq=False)
class Block:
    """A triangular block (an equilateral prism, with a triangular hole for a peg as in the FLS peg
    transfer: ``hole_fraction`` of the side, 0 for none); ``centre_mm`` is its centroid.

    ``rotation`` maps block axes to the arm frame; the prism's axis is block z (resting flat: arm +y).
    """

    label: str
    centre_mm: np.ndarray
    rotation: np.ndarray
    side_mm: float = 16.0
    height_mm: float = 9.0
    material: Material = Material((0.8, 0.1, 0.1))
    hole_fraction: float = 0.0

    @staticmethod
    def resting(
        label: str,
        base_mm: np.ndarray,
        yaw_rad: float,
        side_mm: float,
        height_mm: float,
        material: Material,
        hole_fraction: float = 0.0,
    ) -> Block:
        """A block lying flat with its bottom face centred on ``base_mm``."""
        rot = rotation_about(UP, yaw_rad) @ _Z_TO_UP
        centre = np.asarray(base_mm, float) + 0.5 * height_mm * UP
        return Block(label, centre, rot, side_mm, height_mm, material, hole_fraction)

    def parts(self) -> list[ConvexPart]:
        solid = _triangle_block(float(self.side_mm), float(self.height_mm), float(self.hole_fraction))
        return [part.transformed(self.rotation, self.centre_mm) for part in solid]


@dataclass(frozen=True, eq=False)
class Grasper:
    """A laparoscopic grasper: shaft, wrist and two jaws opening about the wrist's pivot.

    ``tip_mm`` is the jaw tip, the midpoint of the two jaws' ends (the point perception localises);
    ``axis`` the unit direction from the shaft toward the tip; ``roll_rad`` turns the jaws' opening
    plane about the axis; ``opening_rad`` is the angle between the jaws (0: closed).
    """

    label: str
    tip_mm: np.ndarray
    axis: np.ndarray
    roll_rad: float = 0.0
    opening_rad: float = 0.0
    shaft_radius_mm: float = 4.2
    shaft_length_mm: float = 400.0
    wrist_length_mm: float = 9.0
    jaw_length_mm: float = 14.0
    jaw_width_mm: float = 4.0
    jaw_thickness_mm: float = 2.2
    shaft_material: Material = Material((0.62, 0.64, 0.66), 0.7, 40.0)
    jaw_material: Material = Material((0.35, 0.36, 0.38), 0.5, 30.0)

    @property
    def rotation(self) -> np.ndarray:
        """Grasper frame → arm frame: z along ``axis``, x the jaws' pivot axis."""
        return frame_from_axis(self.axis, self.roll_rad)

    def _jaw_end_local(self, sign: float) -> np.ndarray:
        half = 0.5 * self.opening_rad
        rot = rotation_about(np.array([1.0, 0.0, 0.0]), -sign * half)
        return rot @ np.array([0.0, sign * 0.5 * self.jaw_thickness_mm, self.jaw_length_mm])

    @property
    def pivot_mm(self) -> np.ndarray:
        """The jaws' pivot ``(3,)`` mm: the tip moved back along the axis by the jaws' reach."""
        tip_local = 0.5 * (self._jaw_end_local(1.0) + self._jaw_end_local(-1.0))
        return np.asarray(self.tip_mm, float) - self.rotation @ tip_local

    def parts(self) -> list[tuple[ConvexPart, Material]]:
        rot, pivot = self.rotation, self.pivot_mm
        r = self.shaft_radius_mm
        shaft_end = -self.wrist_length_mm
        # The shaft in short pieces: a long diagonal part would make the rasteriser walk a huge box.
        n = _pieces(self.shaft_length_mm)
        piece = self.shaft_length_mm / n
        starts = shaft_end - self.shaft_length_mm + piece * np.arange(n)
        # Equal pieces share one cached solid (three: with the far cap, inner, with the near cap).
        local = [
            (
                cylinder(float(r), 0.0, float(piece), 12, (i == 0, i == n - 1)).transformed(
                    np.eye(3), np.array([0.0, 0.0, starts[i]])
                ),
                self.shaft_material,
            )
            for i in range(n)
        ]
        local.append((cylinder(float(0.85 * r), float(shaft_end - 0.5), 0.8, 8), self.jaw_material))
        w, t, length = self.jaw_width_mm, self.jaw_thickness_mm, self.jaw_length_mm
        for sign in (1.0, -1.0):
            jaw = box(float(w), float(t), float(length)).transformed(
                np.eye(3), np.array([0.0, sign * 0.5 * t, 0.5 * length])
            )
            open_rot = rotation_about(np.array([1.0, 0.0, 0.0]), -sign * 0.5 * self.opening_rad)
            local.append((jaw.transformed(open_rot, np.zeros(3)), self.jaw_material))
        return [(part.transformed(rot, pivot), mat) for part, mat in local]


@dataclass(frozen=True, eq=False)
class Bar:
    """A distractor: a metal bar of the robot's frame (a box), not an instance of interest."""

    centre_mm: np.ndarray
    rotation: np.ndarray
    size_mm: tuple[float, float, float]
    material: Material = Material((0.55, 0.57, 0.6), 0.6, 30.0)

    def parts(self) -> list[ConvexPart]:
        length, sy, sz = (float(x) for x in self.size_mm)
        n = _pieces(length)
        along_x = self.rotation @ _Z_TO_X  # pieces are built along z
        axis = self.rotation[:, 0]
        offsets = (np.arange(n) + 0.5) * (length / n) - 0.5 * length
        return [
            box(sy, sz, length / n, (i == 0, i == n - 1)).transformed(along_x, self.centre_mm + o * axis)
            for i, o in enumerate(offsets)
        ]


_PIECE_MM = 40.0
_Z_TO_X = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # local z → x, x → y, y → z


def _pieces(length_mm: float) -> int:
    """How many pieces a long straight part is cut into (pieces of about 40 mm)."""
    return max(1, int(np.ceil(length_mm / _PIECE_MM)))


@dataclass(frozen=True, eq=False)
class Glare:
    """A specular highlight on the board: a bright disc of ``radius_mm`` at ``centre_mm``."""

    centre_mm: np.ndarray
    radius_mm: float
    strength: float = 0.6


@dataclass(frozen=True, eq=False)
class Lighting:
    """A directional key light (``direction`` toward the light), a headlight at the camera, ambient."""

    direction: np.ndarray = field(
        default_factory=lambda: np.array([0.2, 1.0, 0.3]) / np.linalg.norm([0.2, 1.0, 0.3])
    )
    key: float = 0.55
    headlight: float = 0.45
    ambient: float = 0.18
    shadow_strength: float = 0.35
    shadow_blur_mm: float = 1.5


@dataclass(frozen=True)
class Imaging:
    """Sensor effects applied after shading: gain, white balance, vignetting, blur and noise."""

    exposure: float = 1.0
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)
    vignetting: float = 0.25
    blur_sigma_px: float = 0.0
    noise_sigma: float = 2.0


@dataclass(frozen=True, eq=False)
class RenderPart:
    """One convex part as the renderer sees it: geometry, material and owning instance (0: none)."""

    part: ConvexPart
    material: Material
    instance_id: int
    casts_shadow: bool = True


@dataclass(frozen=True, eq=False)
class Scene:
    """A dry-lab peg-transfer scene in the arm frame.

    ``graspers`` then ``blocks`` are the instances of interest (ids ``1..``); ``pegs``, ``bars`` and
    ``glares`` are background.
    """

    board: Board
    pegs: tuple[Peg, ...] = ()
    blocks: tuple[Block, ...] = ()
    graspers: tuple[Grasper, ...] = ()
    bars: tuple[Bar, ...] = ()
    glares: tuple[Glare, ...] = ()
    lighting: Lighting = Lighting()
    imaging: Imaging = Imaging()
    seed: int | None = None

    @property
    def instances(self) -> tuple[Grasper | Block, ...]:
        """Instances of interest in id order: instance ``i`` has id ``i + 1``."""
        return (*self.graspers, *self.blocks)

    def render_parts(self) -> list[RenderPart]:
        """Every convex part of the scene, tagged with its instance id."""
        out: list[RenderPart] = []
        for peg in self.pegs:
            out += [RenderPart(p, peg.material, 0) for p in peg.parts()]
        for bar in self.bars:
            out += [RenderPart(p, bar.material, 0) for p in bar.parts()]
        for i, obj in enumerate(self.instances, start=1):
            if isinstance(obj, Grasper):
                out += [RenderPart(p, m, i) for p, m in obj.parts()]
            else:
                out += [RenderPart(p, obj.material, i) for p in obj.parts()]
        return out
