"""Configuration: pydantic models, TOML/env/flag loading, calibration import."""

from ravencam.config.camera import CameraMount, EyeCalibration, StereoCalibration, StereoCamera
from ravencam.config.classes import DEFAULT_CLASSES, GROUPS, ClassList, ObjectClass
from ravencam.config.rules import ControlRules, PairingConfig, TriangulationConfig
from ravencam.config.settings import PRESETS, Settings, preset_values

__all__ = [
    "StereoCamera",
    "EyeCalibration",
    "StereoCalibration",
    "CameraMount",
    "ObjectClass",
    "ClassList",
    "DEFAULT_CLASSES",
    "GROUPS",
    "PairingConfig",
    "TriangulationConfig",
    "ControlRules",
    "Settings",
    "PRESETS",
    "preset_values",
]
