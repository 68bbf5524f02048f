"""Import of a Stereolabs ZED factory calibration (``SN<serial>.conf``) as a :class:`StereoCalibration`.

The file is INI: one ``[LEFT_CAM_<RES>]`` and ``[RIGHT_CAM_<RES>]`` section per resolution with
``fx fy cx cy k1 k2 p1 p2 k3`` (pixels of that resolution; OpenCV's distortion model), and one
``[STEREO]`` section with ``Baseline`` (mm), per-resolution translations ``TY_<RES> TZ_<RES>`` (mm;
older files have a single ``TY`` / ``TZ``) and rotations ``RX_<RES> CV_<RES> RZ_<RES>`` (rad).

Conventions (those of Stereolabs' zed-opencv-native sample, which feeds them to OpenCV unchanged):
``T = (-Baseline, TY, TZ)`` and ``R = Rodrigues((RX, CV, RZ))`` are OpenCV's ``stereoRectify`` pair —
a point ``X`` in the left eye's frame is ``R @ X + T`` in the right eye's frame — so the right eye lies
``Baseline`` mm to the left eye's right. docs/calibration.md has the details.
"""

from __future__ import annotations

import configparser
import math
import os
from pathlib import Path

from pydantic import ValidationError

from ravencam.config.camera import EyeCalibration, StereoCalibration
from ravencam.errors import CalibrationError

__all__ = ["ZED_RESOLUTIONS", "load_zed_conf", "parse_zed_conf", "zed_resolution", "zed_resolution_of"]

ZED_RESOLUTIONS: dict[str, tuple[int, int]] = {
    "2K": (2208, 1242),
    "FHD": (1920, 1080),
    "FHD1200": (1920, 1200),  # ZED X
    "HD": (1280, 720),
    "SVGA": (960, 600),  # ZED X
    "VGA": (672, 376),
}
"""Per-eye image size (width, height) in pixels of each resolution name a ZED file may hold."""

# the SDK's enum names, accepted as well
_ALIASES = {"HD2K": "2K", "HD1080": "FHD", "HD1200": "FHD1200", "HD720": "HD"}
_EYE_KEYS = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")


def zed_resolution(name: str) -> str:
    """The canonical resolution name (``"hd720"`` → ``"HD"``); CalibrationError for an unknown one."""
    upper = name.strip().upper()
    upper = _ALIASES.get(upper, upper)
    if upper not in ZED_RESOLUTIONS:
        known = ", ".join(f"{k} ({w}×{h})" for k, (w, h) in ZED_RESOLUTIONS.items())
        raise CalibrationError(f"unknown ZED resolution {name!r}; known: {known}")
    return upper


def zed_resolution_of(width: int, height: int) -> str:
    """The resolution name of a per-eye image size (``1280, 720`` → ``"HD"``)."""
    for name, size in ZED_RESOLUTIONS.items():
        if size == (width, height):
            return name
    known = ", ".join(f"{w}×{h}" for w, h in ZED_RESOLUTIONS.values())
    raise CalibrationError(f"no ZED resolution has {width}×{height} px per eye; known: {known}")


def load_zed_conf(path: str | os.PathLike[str], resolution: str = "HD") -> StereoCalibration:
    """The raw stereo calibration of one resolution of a ZED ``SN<serial>.conf`` file.

    Raises :class:`CalibrationError` naming the file, section and key for a missing file, a missing or
    non-numeric key, a missing section or an unknown resolution.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError as err:
        raise CalibrationError(f"calibration file not found: {path}") from err
    except OSError as err:
        raise CalibrationError(f"cannot read calibration file {path}: {err.strerror or err}") from err
    return parse_zed_conf(text, resolution, source=str(path))


def parse_zed_conf(text: str, resolution: str = "HD", *, source: str = "<string>") -> StereoCalibration:
    """:func:`load_zed_conf` on the file's text; ``source`` names it in messages."""
    res = zed_resolution(resolution)
    parser = configparser.ConfigParser(interpolation=None)  # keys are case-insensitive
    try:
        parser.read_string(text, source=source)
    except configparser.Error as err:
        raise CalibrationError(f"{source}: not a ZED calibration file: {err.message}") from err
    sections = {name.upper(): name for name in parser.sections()}

    def section(name: str) -> configparser.SectionProxy:
        if name not in sections:
            have = ", ".join(f"[{s}]" for s in parser.sections()) or "none"
            raise CalibrationError(f"{source}: missing section [{name}] (sections present: {have})")
        return parser[sections[name]]

    def number(sec: configparser.SectionProxy, *keys: str) -> float:
        for key in keys:
            if key in sec:
                raw = sec[key]
                try:
                    value = float(raw)
                except ValueError:
                    raise CalibrationError(
                        f"{source}: [{sec.name}] {key} = {raw!r} is not a number"
                    ) from None
                if not math.isfinite(value):
                    raise CalibrationError(f"{source}: [{sec.name}] {key} = {raw!r} must be finite")
                return value
        raise CalibrationError(f"{source}: [{sec.name}] is missing key {' or '.join(keys)}")

    def eye(name: str) -> EyeCalibration:
        sec = section(name)
        values = {key: number(sec, key) for key in _EYE_KEYS}
        for key in ("fx", "fy"):
            if values[key] <= 0:
                raise CalibrationError(f"{source}: [{sec.name}] {key} = {values[key]} must be > 0")
        return EyeCalibration(**values)

    left = eye(f"LEFT_CAM_{res}")
    right = eye(f"RIGHT_CAM_{res}")
    stereo = section("STEREO")
    baseline_mm = number(stereo, "Baseline")
    if baseline_mm <= 0:
        raise CalibrationError(f"{source}: [{stereo.name}] Baseline = {baseline_mm} must be > 0 (mm)")
    ty_mm = number(stereo, f"TY_{res}", "TY")
    tz_mm = number(stereo, f"TZ_{res}", "TZ")
    rotation_rad = (number(stereo, f"RX_{res}"), number(stereo, f"CV_{res}"), number(stereo, f"RZ_{res}"))
    width, height = ZED_RESOLUTIONS[res]
    try:
        return StereoCalibration(
            width=width,
            height=height,
            left=left,
            right=right,
            rotation_rad=rotation_rad,
            translation_mm=(-baseline_mm, ty_mm, tz_mm),
            source=source,
        )
    except ValidationError as err:  # pragma: no cover - every field is checked above
        raise CalibrationError(f"{source}: inconsistent calibration: {err}") from err
