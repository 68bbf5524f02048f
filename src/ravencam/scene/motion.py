"""Scripted motions: a grasper moving a block from where it lies to a target (peg transfer).

The script is a pure function of the frame index: :meth:`BlockTransfer.scene_at` builds the scene of
frame ``i`` from the start scene, so a closed loop can render any frame in any order.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ravencam.errors import SceneError
from ravencam.scene.model import UP, Block, Grasper, Scene

__all__ = ["BlockTransfer", "PHASES", "block_transfer"]

PHASES: tuple[tuple[str, float], ...] = (
    ("approach", 0.22),  # from the start to above the block, jaws opening
    ("descend", 0.12),  # down onto the block
    ("grasp", 0.08),  # jaws close
    ("lift", 0.12),
    ("carry", 0.24),  # to above the target
    ("lower", 0.1),
    ("release", 0.06),  # jaws open, the block stays
    ("retreat", 0.06),  # back up
)
"""Phases of a block transfer and the share of the frames each takes."""

_OPEN_RAD = 0.8


def _smooth(t: float) -> float:
    t = min(1.0, max(0.0, t))
    return t * t * (3.0 - 2.0 * t)


@dataclass(frozen=True)
class BlockTransfer:
    """A grasper carrying block ``block`` of ``start`` to ``target_mm`` (the board point under it).

    ``frames`` frames; the block is held rigidly in the grasper's frame from the end of ``grasp`` to
    the start of ``release``. The grasper translates only (its axis and roll stay those of ``start``).
    """

    start: Scene
    grasper: int
    block: int
    target_mm: np.ndarray
    frames: int
    lift_mm: float = 40.0

    def __post_init__(self) -> None:
        if self.frames < len(PHASES):
            raise SceneError(
                f"a block transfer needs frames ≥ {len(PHASES)} (one per phase), got {self.frames}"
            )
        if not 0 <= self.grasper < len(self.start.graspers):
            raise SceneError(f"grasper index {self.grasper} out of range 0..{len(self.start.graspers) - 1}")
        if not 0 <= self.block < len(self.start.blocks):
            raise SceneError(f"block index {self.block} out of range 0..{len(self.start.blocks) - 1}")

    def __len__(self) -> int:
        return self.frames

    def phase_at(self, frame: int) -> tuple[str, float]:
        """The phase of ``frame`` and the progress ``[0, 1]`` within it."""
        t = frame / max(1, self.frames - 1)
        acc = 0.0
        for name, share in PHASES:
            if t <= acc + share or name == PHASES[-1][0]:
                return name, min(1.0, max(0.0, (t - acc) / share))
            acc += share
        raise AssertionError("unreachable")

    def scene_at(self, frame: int) -> Scene:
        """The scene of ``frame`` (0 ≤ frame < frames)."""
        if not 0 <= frame < self.frames:
            raise SceneError(f"frame {frame} out of range 0..{self.frames - 1}")
        g0 = self.start.graspers[self.grasper]
        b0 = self.start.blocks[self.block]
        top = b0.centre_mm + 0.5 * b0.height_mm * UP  # the tip closes on the block's top face
        grip_offset = b0.centre_mm - top  # block centre from the tip while held
        above_block = top + self.lift_mm * UP
        place_centre = np.asarray(self.target_mm, float) + 0.5 * b0.height_mm * UP
        place_tip = place_centre - grip_offset
        above_target = place_tip + self.lift_mm * UP
        name, s = self.phase_at(frame)
        s = _smooth(s)

        def lerp(a, b):
            return (1 - s) * np.asarray(a, float) + s * np.asarray(b, float)

        opening = g0.opening_rad
        held = False
        block_centre = b0.centre_mm
        if name == "approach":
            tip, opening = lerp(g0.tip_mm, above_block), (1 - s) * g0.opening_rad + s * _OPEN_RAD
        elif name == "descend":
            tip, opening = lerp(above_block, top), _OPEN_RAD
        elif name == "grasp":
            tip, opening = top, (1 - s) * _OPEN_RAD
        elif name == "lift":
            tip, opening, held = lerp(top, above_block), 0.0, True
        elif name == "carry":
            tip, opening, held = lerp(above_block, above_target), 0.0, True
        elif name == "lower":
            tip, opening, held = lerp(above_target, place_tip), 0.0, True
        elif name == "release":
            tip, opening, block_centre = place_tip, s * _OPEN_RAD, place_centre
        else:  # retreat
            tip, opening, block_centre = lerp(place_tip, above_target), _OPEN_RAD, place_centre
        if held:
            block_centre = tip + grip_offset
        grasper = replace(g0, tip_mm=np.asarray(tip, float), opening_rad=float(opening))
        block = replace(b0, centre_mm=np.asarray(block_centre, float))
        graspers = tuple(grasper if i == self.grasper else g for i, g in enumerate(self.start.graspers))
        blocks = tuple(block if i == self.block else b for i, b in enumerate(self.start.blocks))
        return replace(self.start, graspers=graspers, blocks=blocks)

    def __iter__(self):
        return (self.scene_at(i) for i in range(self.frames))


def block_transfer(
    scene: Scene,
    *,
    grasper: str = "right_grasper",
    block: int | None = None,
    target_mm: np.ndarray | None = None,
    frames: int = 120,
    lift_mm: float = 40.0,
) -> BlockTransfer:
    """A transfer by the grasper labelled ``grasper`` of block ``block`` (default: the block resting
    nearest that grasper) to ``target_mm`` (default: the free peg farthest from the block).

    Raises:
        SceneError: no such grasper, no block, no target, or too few frames.
    """
    labels = [g.label for g in scene.graspers]
    if grasper not in labels:
        raise SceneError(f"no grasper {grasper!r} in the scene; it has {labels}")
    gi = labels.index(grasper)
    if not scene.blocks:
        raise SceneError("the scene has no block to transfer")
    g: Grasper = scene.graspers[gi]
    if block is None:
        resting = [i for i, b in enumerate(scene.blocks) if abs(_bottom(b) - scene.board.height_mm) < 0.5]
        if not resting:
            raise SceneError("no block rests on the board; pass block= explicitly")
        block = min(resting, key=lambda i: float(np.linalg.norm(scene.blocks[i].centre_mm - g.tip_mm)))
    if target_mm is None:
        b = scene.blocks[block]
        taken = [other.centre_mm for j, other in enumerate(scene.blocks) if j != block]
        free = [
            p.base_mm
            for p in scene.pegs
            if all(np.linalg.norm((p.base_mm - t)[[0, 2]]) > 10.0 for t in taken)
            and np.linalg.norm((p.base_mm - b.centre_mm)[[0, 2]]) > 10.0
        ]
        if not free:
            raise SceneError("no free peg to carry the block to; pass target_mm explicitly")
        target_mm = max(free, key=lambda p: float(np.linalg.norm(p - b.centre_mm)))
    return BlockTransfer(scene, gi, block, np.asarray(target_mm, float), frames, lift_mm)


def _bottom(block: Block) -> float:
    """Lowest point of a block, y mm."""
    return float(block.parts()[0].vertices_mm[:, 1].min())
