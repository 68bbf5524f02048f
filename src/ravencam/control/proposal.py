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
    ``tolerance_mm`` the pan/tilt threshold; ``zoom_guarded``: a zoom in was refused by the minimum
    working distance; ``tolerance_shape`` the pan/tilt rule used; ``note`` why there is nothing to
    decide. :attr:`reasons` says in words what decided each axis (built on demand, off the hot path).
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
    zoom_guarded: bool = False
    min_working_distance_mm: float | None = None
    tolerance_shape: str = "axes"
    note: str | None = field(default=None, compare=False)

    @property
    def reasons(self) -> dict[str, str]:
        """What decided each axis, in words (``{"all": …}`` when there was nothing to decide)."""
        if self.n_objects == 0 or self.centroid_uv_mm is None:
            return {"all": self.note or "no objects"}
        r, ring, band, tol = self.mean_radius_mm, self.ring_mm, self.band_mm, self.tolerance_mm
        u, v = self.centroid_uv_mm
        if self.zoom == "out":
            zoom = f"mean radius {r:.1f} mm > ring + band {ring + band:.1f} mm"
        elif self.zoom == "in":
            zoom = f"mean radius {r:.1f} mm < ring − band {ring - band:.1f} mm"
        elif self.zoom_guarded:
            zoom = (
                f"mean radius {r:.1f} mm < ring − band {ring - band:.1f} mm, but the nearest object at "
                f"{self.nearest_depth_mm:.1f} mm would come inside the minimum working distance "
                f"{self.min_working_distance_mm:.1f} mm"
            )
        else:
            zoom = f"mean radius {r:.1f} mm within ring {ring:.1f} ± {band:.1f} mm"
        if self.tolerance_shape == "disk":
            pan = tilt = f"centroid u = {u:+.1f} mm, v = {v:+.1f} mm, disk radius {tol:.1f} mm"
        else:
            pan = f"|u| = {abs(u):.1f} mm {'>' if self.pan != 'none' else '≤'} tolerance {tol:.1f} mm"
            tilt = f"|v| = {abs(v):.1f} mm {'>' if self.tilt != 'none' else '≤'} tolerance {tol:.1f} mm"
        return {"zoom": zoom, "pan": pan, "tilt": tilt}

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
        out["reasons"] = self.reasons
        out["commands"] = self.commands
        if self.centroid_uv_mm is not None:
            out["centroid_uv_mm"] = list(self.centroid_uv_mm)
        return out
