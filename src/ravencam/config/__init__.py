"""Configuration: pydantic models, TOML/env/flag loading, calibration import."""

from ravencam.config.arm import ArmGeometry, ArmSettings
from ravencam.config.camera import CameraMount, EyeCalibration, StereoCalibration, StereoCamera
from ravencam.config.classes import DEFAULT_CLASSES, GROUPS, ClassList, ObjectClass
from ravencam.config.limits import FRAME_LIMIT_KEY, InputLimits, check_frame_size
from ravencam.config.loader import LoadedSettings, load_settings, save_settings, settings_from_options
from ravencam.config.rules import ControlRules, PairingConfig, TriangulationConfig
from ravencam.config.settings import PRESETS, Settings, preset_values
from ravencam.config.zed import ZED_RESOLUTIONS, load_zed_conf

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
    "ArmGeometry",
    "ArmSettings",
    "InputLimits",
    "FRAME_LIMIT_KEY",
    "check_frame_size",
    "Settings",
    "PRESETS",
    "preset_values",
    "LoadedSettings",
    "load_settings",
    "save_settings",
    "settings_from_options",
    "ZED_RESOLUTIONS",
    "load_zed_conf",
]
