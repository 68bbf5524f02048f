"""Readers of the JSON formats of docs/formats.md: detections of one stereo pair, and a camera pose.

Every error names the file and the field (``dets.json: left[2].box: …``) and is an
:class:`~ravencam.errors.InputError`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ravencam.config.classes import DEFAULT_CLASSES, ClassList
from ravencam.errors import GeometryError, InputError
from ravencam.geometry.detections import POINT_MARGIN_PX, Detection, StereoDetections
from ravencam.geometry.pose import CameraPose

__all__ = ["read_json", "parse_detections", "load_detections", "parse_pose", "load_pose"]


def read_input(
    path: str | Path, name: str, expected: str, encoding: str = "utf-8", error: type[Exception] = InputError
) -> str:
    """The text of the input file ``path``: the one reader of a user's input files.

    ``name`` says what it is ("votes file", "run log"), ``expected`` what was wanted ("votes CSV file").

    Raises:
        ``error`` (InputError by default): the file is missing, a folder, unreadable or not text in
            ``encoding``; one sentence naming ``path``.
    """
    path = Path(path)
    try:
        return path.read_text(encoding=encoding)
    except FileNotFoundError as err:
        raise error(f"{path}: {name} not found") from err
    except IsADirectoryError as err:
        raise error(f"{path}: is a folder, expected a {expected}") from err
    except (OSError, UnicodeDecodeError) as err:
        raise error(
            f"{path}: cannot read the {name} ({err.strerror if isinstance(err, OSError) else err})"
        ) from err


def read_json(path: str | Path, what: str) -> Any:
    """The parsed JSON of ``path``; a missing file or invalid JSON is an InputError naming it."""
    path = Path(path)
    text = read_input(path, f"{what} file", f"{what} JSON file")
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise InputError(f"{path}: invalid JSON at line {err.lineno} column {err.colno}: {err.msg}") from err


def _numbers(value: Any, n: int, where: str) -> list[float]:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise InputError(f"{where}: expected a list of {n} numbers, got {value!r}")
    out = []
    for x in value:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise InputError(f"{where}: expected {n} finite numbers, got {value!r}")
        out.append(float(x))
    return out


def _detection(obj: Any, where: str, classes: ClassList) -> Detection:
    if not isinstance(obj, dict):
        raise InputError(f"{where}: expected an object with label, score and box, got {obj!r}")
    unknown = sorted(set(obj) - {"label", "score", "box", "point", "mask", "age_s", "quality"})
    if unknown:
        raise InputError(
            f"{where}: unknown field(s) {unknown}; allowed: label, score, box, point, mask, age_s, quality"
        )
    for key in ("label", "box"):
        if key not in obj:
            raise InputError(f"{where}: missing field '{key}'")
    label = obj["label"]
    if not isinstance(label, str):
        raise InputError(f"{where}.label: expected a string, got {label!r}")
    try:
        label = classes.lookup(label)
    except KeyError:
        raise InputError(f"{where}.label: unknown label {label!r}; known: {', '.join(classes.ids)}") from None
    score = obj.get("score", 1.0)
    if isinstance(score, bool) or not isinstance(score, (int, float)) or not 0.0 <= score <= 1.0:
        raise InputError(f"{where}.score: {score!r} must be a number in [0, 1]")
    x1, y1, x2, y2 = _numbers(obj["box"], 4, f"{where}.box")
    for lo, hi, axis in ((x1, x2, "x"), (y1, y2, "y")):
        if hi < lo:
            raise InputError(f"{where}.box: {axis}2 = {hi:g} < {axis}1 = {lo:g}; boxes are [x1, y1, x2, y2]")
        if hi == lo:
            raise InputError(
                f"{where}.box: zero {'width' if axis == 'x' else 'height'} ({axis}1 = {axis}2 = {lo:g})"
            )
    point = None
    if obj.get("point") is not None:
        point = tuple(_numbers(obj["point"], 2, f"{where}.point"))
    mask = obj.get("mask")
    if mask is not None and not isinstance(mask, dict):
        raise InputError(f"{where}.mask: expected a COCO RLE object with 'size' and 'counts'")
    tracked = {}
    for key in ("age_s", "quality"):  # a tracked object's (docs/closed-loop.md, Tracking)
        v = obj.get(key)
        if v is not None:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0:
                raise InputError(f"{where}.{key}: {v!r} must be a number ≥ 0")
            tracked[key] = float(v)
    detection = Detection(label, float(score), (x1, y1, x2, y2), point, mask, **tracked)
    if detection.point_outside_box():
        raise InputError(
            f"{where}.point: ({point[0]:g}, {point[1]:g}) lies outside its box [{x1:g}, {y1:g}, {x2:g}, {y2:g}] "
            f"by more than {POINT_MARGIN_PX:g} px; a reference point is a point of its object"
        )
    return detection


def parse_detections(
    obj: Any, source: str = "<detections>", classes: ClassList = DEFAULT_CLASSES
) -> StereoDetections:
    """Detections of one stereo pair from ``{"left": [D…], "right": [D…]}`` (labels → class ids)."""
    if not isinstance(obj, dict):
        raise InputError(f"{source}: expected an object with 'left' and 'right' lists")
    unknown = sorted(set(obj) - {"left", "right"})
    if unknown:
        raise InputError(f"{source}: unknown field(s) {unknown}; allowed: left, right")
    eyes = {}
    for eye in ("left", "right"):
        if eye not in obj:
            raise InputError(f"{source}: missing field '{eye}'")
        if not isinstance(obj[eye], list):
            raise InputError(f"{source}: {eye}: expected a list of detections")
        eyes[eye] = tuple(_detection(d, f"{source}: {eye}[{i}]", classes) for i, d in enumerate(obj[eye]))
    return StereoDetections(eyes["left"], eyes["right"])


def load_detections(path: str | Path, classes: ClassList = DEFAULT_CLASSES) -> StereoDetections:
    return parse_detections(read_json(path, "detections"), str(path), classes)


def parse_pose(obj: Any, source: str = "<pose>") -> CameraPose:
    """A camera pose from ``{"position_mm": […], "optical_axis": […], "horizontal"?: […]}``."""
    if not isinstance(obj, dict):
        raise InputError(f"{source}: expected an object with position_mm and optical_axis")
    unknown = sorted(set(obj) - {"position_mm", "optical_axis", "horizontal"})
    if unknown:
        raise InputError(
            f"{source}: unknown field(s) {unknown}; allowed: position_mm, optical_axis, horizontal"
        )
    for key in ("position_mm", "optical_axis"):
        if key not in obj:
            raise InputError(f"{source}: missing field '{key}'")
    c = _numbers(obj["position_mm"], 3, f"{source}: position_mm")
    n = _numbers(obj["optical_axis"], 3, f"{source}: optical_axis")
    if not any(n):
        raise InputError(f"{source}: optical_axis: must not be the zero vector")
    h = None
    if obj.get("horizontal") is not None:
        h = _numbers(obj["horizontal"], 3, f"{source}: horizontal")
    try:
        return CameraPose(np.array(c), np.array(n), None if h is None else np.array(h))
    except GeometryError as err:  # its message names the field already
        raise InputError(f"{source}: {err}") from err


def load_pose(path: str | Path) -> CameraPose:
    return parse_pose(read_json(path, "pose"), str(path))
