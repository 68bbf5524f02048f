"""Closed-loop figures of a run, computed from its log records (so ``ravencam replay`` re-scores a run).

From each step's camera pose (the arm's with the mount: the pose triangulation used) and object positions (the simulator's truth when the run has it, else
what perception triangulated):

- ``in_view``: share of frames with every object fully in view (truth: both eyes, the reference
  points inside the image; without truth: every triangulated object projects inside the image);
- centring error: ‖centroid (u, v)‖ / h_visible on the image plane (eqs. 5–6), median and p90;
- moves per minute; command reversals (a move on an axis followed by its opposite on that axis within
  ``reversal_window_s``, 2 s: hunting, not a later turn because the scene changed);
- steps to settle: the first step from which, for ``settle_window`` steps (or to the end of the run, at
  least 5), the camera is still, the centroid within the pan/tilt tolerance and every object in view;
  reversals after it are counted apart;
- latency per stage, median and p99.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from ravencam.config.settings import Settings
from ravencam.errors import GeometryError
from ravencam.geometry.plane import image_plane, visible_half_height
from ravencam.geometry.pose import CameraPose
from ravencam.geometry.projection import project_points
from ravencam.moves import AXIS_OF, OPPOSITE

__all__ = ["closed_loop_metrics", "step_figures"]


def _pose(rec: dict) -> CameraPose | None:
    p = rec.get("pose")
    if not p:
        return None
    return CameraPose(
        np.array(p["position_mm"]),
        np.array(p["optical_axis"]),
        None if p.get("horizontal") is None else np.array(p["horizontal"]),
    )


def _positions(rec: dict) -> tuple[np.ndarray, str]:
    truth = rec.get("truth")
    if truth is not None:
        return np.array([o["position_mm"] for o in truth["objects"]], dtype=np.float64).reshape(
            -1, 3
        ), "truth"
    return np.array([o["position_mm"] for o in rec.get("objects", [])], dtype=np.float64).reshape(
        -1, 3
    ), "perception"


def _in_view_projected(points: np.ndarray, pose: CameraPose, settings: Settings) -> bool:
    cam = settings.camera
    left, right, depth = project_points(points, pose, cam)
    if np.any(depth <= 0):
        return False
    px = np.vstack([left, right])
    return bool(
        np.all((px[:, 0] >= 0) & (px[:, 0] <= cam.width) & (px[:, 1] >= 0) & (px[:, 1] <= cam.height))
    )


def _percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def step_figures(rec: dict[str, Any], settings: Settings = Settings()) -> tuple[bool, float | None, str]:
    """One step record's figures: every object in view, the centring error (× h_visible; None where the
    step has no pose, no objects or no image plane) and where the positions came from (truth or
    perception). :func:`closed_loop_metrics` is made of these; a live view adds them up step by step."""
    rules, cam = settings.control, settings.camera
    pose = _pose(rec)
    points, source = _positions(rec)
    truth = rec.get("truth")
    if pose is None or len(points) == 0:
        return False, None, source
    if truth is not None and truth.get("in_view") is not None:
        all_in = bool(all(truth["in_view"]))
    else:
        all_in = _in_view_projected(points, pose, settings)
    try:
        plane = image_plane(points, pose, None, rules.projection)
    except GeometryError:
        return all_in, None, source
    hv = float(visible_half_height(plane.d_cam_mm, rules.visible_height, rules.half_fov_deg, cam.cy, cam.fy))
    return all_in, float(np.hypot(*plane.centroid_uv_mm)) / hv, source


def closed_loop_metrics(
    records: Iterable[dict[str, Any]],
    settings: Settings = Settings(),
    reversal_window_s: float = 2.0,
    settle_window: int = 20,
) -> dict[str, Any]:
    """The figures of the module doc for a run's step records (``StepRecord.to_json`` dicts)."""
    records = [r for r in records if "index" in r]
    rules = settings.control
    in_view, errors, settled_flags = [], [], []
    source = None
    for rec in records:
        all_in, err, source = step_figures(rec, settings)
        in_view.append(all_in)
        errors.append(err)
        settled_flags.append(all_in and err is not None and err <= rules.tolerance and not rec.get("sent"))

    n = len(settled_flags)
    settle = next(
        (k for k in range(n) if n - k >= min(5, settle_window) and all(settled_flags[k : k + settle_window])),
        None,
    )
    letters = [(rec["t_s"], c) for rec in records for c in rec.get("sent", "")]
    reversals, reversals_after = 0, 0
    last: dict[str, tuple[str, float]] = {}
    settle_t = records[settle]["t_s"] if settle is not None else np.inf
    for t, c in letters:
        axis = AXIS_OF[c]
        prev = last.get(axis)
        if prev is not None and prev[0] == OPPOSITE[c] and t - prev[1] <= reversal_window_s:
            reversals += 1
            reversals_after += t >= settle_t
        last[axis] = (c, t)
    duration_s = (records[-1]["t_s"] - records[0]["t_s"]) if len(records) > 1 else 0.0
    latency: dict[str, dict[str, float | None]] = {}
    for stage in ("capture", "perception", "geometry", "policy", "command"):
        vals = [rec["latency_ms"][stage] for rec in records if stage in rec.get("latency_ms", {})]
        latency[stage] = {"median_ms": _percentile(vals, 50), "p99_ms": _percentile(vals, 99)}
    totals = [sum(rec.get("latency_ms", {}).values()) for rec in records]
    latency["total"] = {"median_ms": _percentile(totals, 50), "p99_ms": _percentile(totals, 99)}
    valid_errors = [e for e in errors if e is not None]
    return {
        "steps": len(records),
        "duration_s": duration_s,
        "positions_from": source,
        "in_view_share": float(np.mean(in_view)) if in_view else None,
        "centring_error_median": _percentile(valid_errors, 50),
        "centring_error_p90": _percentile(valid_errors, 90),
        "commands": len(letters),
        "moves_per_minute": 60.0 * len(letters) / duration_s if duration_s > 0 else None,
        "reversals": reversals,
        "reversals_after_settle": reversals_after,
        "settle_step": settle,
        "latency": latency,
    }
