"""The proposal of one frame: a move on each axis and the numbers that decided it."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Literal

__all__ = ["Zoom", "Tilt", "Pan", "Proposal", "COMMAND_LETTERS"]

Zoom = Literal["in", "out", "none"]
Tilt = Literal["up", "down", "none"]
Pan = Literal["left", "right", "none"]

# The IBIS letters (legacy single-byte protocol; the framed protocol carries the same letters).
COMMAND_LETTERS = {"in": "I", "out": "O", "up": "U", "down": "D", "left": "L", "right": "R"}


@dataclass(frozen=True)
class Proposal:
    """A proposed camera move and why.

    All lengths are mm on the image plane; ``h_visible_mm`` the visible half height (eq. 6), the others
    derive from it: ``ring_mm`` the desired mean radius, the zoom band ``ring_mm ± band_mm``,
    ``tolerance_mm`` the pan/tilt threshold. ``reasons`` says in words what decided each axis.
    """

    zoom: Zoom = "none"
    tilt: Tilt = "none"
    pan: Pan = "none"
    n_objects: int = 0
    centroid_uv_mm: tuple[float, float] | None = None
    mean_radius_mm: float | None = None
    d_cam_mm: float | None = None
    h_visible_mm: float | None = None
    ring_mm: float | None = None
    band_mm: float | None = None
    tolerance_mm: float | None = None
    nearest_depth_mm: float | None = None
    reasons: dict[str, str] = field(default_factory=dict, compare=False)

    @property
    def commands(self) -> str:
        """The IBIS letters of the move, zoom then tilt then pan (e.g. ``"ID"``; ``""`` for no move)."""
        return "".join(COMMAND_LETTERS[a] for a in (self.zoom, self.tilt, self.pan) if a != "none")

    @property
    def is_move(self) -> bool:
        return bool(self.commands)

    def summary(self) -> str:
        """One readable line, e.g. ``zoom in, tilt none, pan right (3 objects; r = 12.1 mm, ring 20.0 ± 4.0 mm)``."""
        head = f"zoom {self.zoom}, tilt {self.tilt}, pan {self.pan}"
        if self.n_objects == 0:
            return f"{head} (no objects)"
        u, v = self.centroid_uv_mm or (0.0, 0.0)
        return (
            f"{head} ({self.n_objects} object{'s' if self.n_objects != 1 else ''}; centroid u = {u:+.1f} mm, "
            f"v = {v:+.1f} mm, tolerance {self.tolerance_mm:.1f} mm; mean radius {self.mean_radius_mm:.1f} mm, "
            f"ring {self.ring_mm:.1f} ± {self.band_mm:.1f} mm)"
        )

    def to_json(self) -> dict:
        out = asdict(self)
        out["commands"] = self.commands
        if self.centroid_uv_mm is not None:
            out["centroid_uv_mm"] = list(self.centroid_uv_mm)
        return out
