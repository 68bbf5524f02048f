"""The one configuration object of ravencam and its presets."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from ravencam.config.arm import ArmSettings
from ravencam.config.camera import CameraMount, StereoCamera
from ravencam.config.classes import ClassList
from ravencam.config.limits import InputLimits
from ravencam.config.perception import PerceptionSettings
from ravencam.config.policy import PolicyConfig
from ravencam.config.rules import ControlRules, PairingConfig, TriangulationConfig

__all__ = ["Settings", "PRESETS", "preset_values"]


class Settings(BaseModel):
    """Everything configurable, one section per layer.

    Load it with :func:`ravencam.config.load_settings` (flags > env > file > defaults).
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)  # every float finite

    preset: Literal["default", "paper"] = Field(
        "default", description="default: ravencam's choices; paper: reproduce the paper everywhere"
    )
    camera: StereoCamera = StereoCamera()
    mount: CameraMount = CameraMount()
    classes: ClassList = ClassList()
    class_weights: dict[str, float] = Field(
        default_factory=dict, description="centroid weight per class id; missing classes weigh 1.0"
    )
    perception: PerceptionSettings = PerceptionSettings()
    pairing: PairingConfig = PairingConfig()
    triangulation: TriangulationConfig = TriangulationConfig()
    control: ControlRules = ControlRules()
    policy: PolicyConfig = PolicyConfig()
    arm: ArmSettings = ArmSettings()
    limits: InputLimits = InputLimits()

    @field_validator("class_weights")
    @classmethod
    def _weights_non_negative(cls, v: dict[str, float]) -> dict[str, float]:
        for k, w in v.items():
            if not w >= 0:
                raise ValueError(f"class_weights.{k} = {w} must be ≥ 0")
        return v

    @model_validator(mode="after")
    def _weights_known(self) -> Settings:
        for field, names in (
            ("class_weights", self.class_weights),
            ("policy.expected", self.policy.expected),
        ):
            unknown = sorted(set(names) - set(self.classes.ids))
            if unknown:
                raise ValueError(f"{field} names unknown classes {unknown}; known: {list(self.classes.ids)}")
        return self

    def weight_of(self, label: str) -> float:
        return float(self.class_weights.get(label, 1.0))


# Values a preset puts in place of the defaults; the file, env and flags still override them.
PRESETS: dict[str, dict[str, Any]] = {
    "default": {},
    "paper": {
        "pairing.strategy": "paper",
        "pairing.use_truncated": True,
        "triangulation.row": "right",
        "control.tolerance_shape": "disk",
        "control.projection": "paper",
        "control.visible_height": "paper",
        "control.min_working_distance_mm": 0.0,
        "policy.enabled": False,
    },
}


def preset_values(name: str) -> dict[str, Any]:
    """Dotted-key values of a preset (``{"control.projection": "paper", …}``)."""
    try:
        return dict(PRESETS[name])
    except KeyError:
        raise KeyError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}") from None
