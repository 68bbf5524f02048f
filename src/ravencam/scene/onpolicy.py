"""On-policy scenes: camera poses recorded in closed-loop runs, to render fresh scenes from (the DAgger idea).

A run log (``run.jsonl`` of ``ravencam demo`` or ``drive --record``) holds per line the camera ``pose``
in the arm frame. The scene randomiser draws in the scene's frame; a simulated run ties the two with its
world's rigid map (``ravencam.sources.world.SimWorld``), which :func:`ravencam.sources.world.run_poses` rebuilds from the run's
scenario and seed. A log line that is itself a scene-frame pose (``{"scene_pose": {...}}``, as
``bench/loop_views.py --poses-out`` writes under ``pose``) needs no world.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ravencam.errors import SceneError
from ravencam.geometry.pose import CameraPose

__all__ = ["RecordedPose", "read_run_poses", "view_of_pose"]

BOARD_CENTRE_MM = (300.0, -150.0, 0.0)  # SceneConfig's default board centre


class RecordedPose:
    """A camera pose from line ``line`` of run log ``source``: ``pose`` as recorded (arm frame) and
    ``scene_pose``, the same view in the scene's frame."""

    def __init__(self, source: str, line: int, pose: CameraPose, scene_pose: CameraPose) -> None:
        self.source, self.line, self.pose, self.scene_pose = source, line, pose, scene_pose

    def to_json(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "line": self.line,
            "pose_arm": self.pose.to_json(),
            "pose": self.scene_pose.to_json(),
        }


def _pose(value: Any, where: str) -> CameraPose:
    if not isinstance(value, dict):
        raise SceneError(
            f"{where}: 'pose' is {type(value).__name__}, expected an object with position_mm and optical_axis"
        )
    try:
        return CameraPose(
            np.asarray(value["position_mm"], float),
            np.asarray(value["optical_axis"], float),
            None if value.get("horizontal") is None else np.asarray(value["horizontal"], float),
        )
    except KeyError as err:
        raise SceneError(f"{where}: 'pose' has no {err.args[0]!r}") from err
    except (TypeError, ValueError) as err:  # GeometryError is a ValueError
        raise SceneError(f"{where}: 'pose' is not a camera pose ({err})") from err


def read_run_poses(path: str | Path) -> list[tuple[int, CameraPose]]:
    """``(line number, pose)`` of every line of a run log that has a camera pose (lines with
    ``"pose": null``, before the arm reported one, are skipped).

    Raises:
        SceneError: the file is missing or unreadable, a line is not JSON (a truncated log), not an
            object, or its pose is malformed — one sentence naming the file and line; or no line has a pose.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise SceneError(f"cannot read run log {path}: {getattr(err, 'strerror', None) or err}") from err
    out = []
    for number, line in enumerate(text.split("\n"), start=1):
        if not line.strip():
            continue
        where = f"run log {path} line {number}"
        try:
            entry = json.loads(line)
        except json.JSONDecodeError as err:
            raise SceneError(f"{where} is not valid JSON ({err.msg}; a truncated log?)") from err
        if not isinstance(entry, dict):
            raise SceneError(f"{where} is a JSON {type(entry).__name__}, expected an object")
        if "pose" not in entry:
            raise SceneError(f"{where} has no 'pose' (is it a ravencam run log?)")
        if entry["pose"] is None:
            continue
        out.append((number, _pose(entry["pose"], where)))
    if not out:
        raise SceneError(f"run log {path} has no line with a camera pose")
    return out


def view_of_pose(pose: CameraPose, board_centre_mm=BOARD_CENTRE_MM) -> dict[str, float]:
    """A scene-frame pose in the terms of ``SceneConfig``: ``distance_mm`` (camera to the board plane
    along the optical axis; inf when it looks above the horizon), ``elevation_deg`` (axis below the
    horizontal), ``azimuth_deg`` (about +y from +x, as the randomiser draws it), ``roll_deg`` (the
    image's horizontal turned about the optical axis out of the level) and ``target_offset_mm`` (where
    the axis meets the board, from its centre, in the board plane)."""
    h, v, n = pose.basis
    c = pose.position_mm
    board = np.asarray(board_centre_mm, float)
    elevation = float(np.degrees(np.arcsin(np.clip(-n[1], -1, 1))))
    azimuth = float(np.degrees(np.arctan2(n[2], n[0])))
    roll = float(np.degrees(np.arctan2(h[1], v[1])))  # 0 when h is level; the randomiser's roll_deg
    if n[1] < -1e-6:
        t = (board[1] - c[1]) / n[1]
        hit = c + t * n
        offset = float(np.hypot(hit[0] - board[0], hit[2] - board[2]))
    else:
        t, offset = float("inf"), float("inf")
    return {
        "distance_mm": float(t),
        "elevation_deg": elevation,
        "azimuth_deg": azimuth,
        "roll_deg": roll,
        "target_offset_mm": offset,
    }
