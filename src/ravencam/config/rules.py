"""Settings of the geometry and single-frame control layers: pairing, triangulation and the rules."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

__all__ = ["PairingConfig", "TriangulationConfig", "ControlRules"]


class _Section(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)  # every float finite


class PairingConfig(_Section):
    """How detections of the left eye are matched to those of the right eye."""

    strategy: Literal["optimal", "paper"] = Field(
        "optimal",
        description="optimal: minimum-cost assignment over epipolar-consistent candidates; "
        "paper: sort each eye by x and pair in order",
    )
    vertical_tolerance_px: float = Field(
        20.0, gt=0, le=1000, description="largest row difference of a pair, px"
    )
    min_depth_mm: float = Field(50.0, gt=0, le=1e5, description="nearest depth a pair may imply, mm")
    max_depth_mm: float = Field(1000.0, gt=0, le=1e5, description="farthest depth a pair may imply, mm")
    max_detections_per_eye: int = Field(
        100,
        ge=1,
        le=10000,
        description="most detections of one eye that are paired; more is refused (pairing time grows "
        "with their square; Mask R-CNN keeps 100 per image)",
    )
    use_truncated: bool = Field(
        False, description="pair boxes touching the border by their centre anyway (the paper did)"
    )

    @model_validator(mode="after")
    def _range(self) -> PairingConfig:
        if self.min_depth_mm >= self.max_depth_mm:
            raise ValueError(
                f"min_depth_mm = {self.min_depth_mm} must be below max_depth_mm = {self.max_depth_mm}"
            )
        return self


class TriangulationConfig(_Section):
    """Which image row stands for a pair (the paper used the right eye's; the mean is less noisy)."""

    row: Literal["mean", "right"] = Field("mean", description="mean of both eyes' rows, or the right eye's")


class ControlRules(_Section):
    """The paper's single-frame rules, every threshold a fraction of the visible half height."""

    ring: float = Field(0.5, gt=0, le=2, description="desired mean radius, fraction of h_visible")
    band: float = Field(0.1, ge=0, le=1, description="half width of the zoom ring, fraction of h_visible")
    tolerance: float = Field(0.3, gt=0, le=2, description="pan/tilt tolerance, fraction of h_visible")
    tolerance_shape: Literal["axes", "disk"] = Field(
        "axes", description="axes: |u| → pan, |v| → tilt; disk: the paper's disk of that radius"
    )
    visible_height: Literal["paper", "intrinsics"] = Field(
        "paper", description="paper: d_cam·tan(half_fov_deg); intrinsics: d_cam·cy/fy"
    )
    half_fov_deg: float = Field(30.0, gt=0, lt=90, description="half vertical field for 'paper', deg")
    projection: Literal["central", "paper"] = Field(
        "central", description="central: through the camera (what the image shows); paper: along n"
    )
    min_working_distance_mm: float = Field(
        100.0, ge=0, le=1000, description="zoom in never takes the nearest object closer than this, mm"
    )
    zoom_step_mm: float = Field(
        6.35,
        ge=0,
        le=100,
        description="how far one zoom-in step moves the camera along n (0.25 in on the IBIS), mm",
    )
