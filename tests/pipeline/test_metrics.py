import numpy as np
import pytest

from ravencam.config import Settings
from ravencam.pipeline.metrics import closed_loop_metrics

POSE = {"position_mm": [0.0, 0.0, 0.0], "optical_axis": [1.0, 0.0, 0.0], "horizontal": [0.0, 0.0, 1.0]}


def rec(i, t, sent="", centre=(0.0, 0.0), in_view=(True, True), r=0.5):
    # two objects at 300 mm, ±r·h_visible around a centroid at centre·h_visible (identity pose: h = +z, v = +y)
    hv = 300 * np.tan(np.pi / 6)
    u, v = centre[0] * hv, centre[1] * hv
    objs = [
        {"label": "red_block", "position_mm": [300.0, v, u - r * hv]},
        {"label": "green_block", "position_mm": [300.0, v, u + r * hv]},
    ]
    return {
        "t_s": t,
        "index": i,
        "pose": POSE,
        "sent": sent,
        "latency_ms": {"capture": 10.0, "geometry": 1.0},
        "truth": {"objects": objs, "in_view": list(in_view)},
    }


def test_figures_of_a_hand_made_run():
    records = [
        rec(0, 0.0, "R", centre=(0.5, 0), in_view=(True, False)),
        rec(1, 1.0, "L", centre=(0.4, 0)),  # a reversal within 2 s
        rec(2, 2.0, "", centre=(0.1, 0)),  # settled: still, within tolerance, all in view
        rec(3, 3.0, "I", centre=(0.1, 0)),
        rec(4, 6.0, "O", centre=(0.1, 0)),  # opposite, but 3 s later: not a reversal
    ]
    m = closed_loop_metrics(records, Settings(), settle_window=1)
    assert m["steps"] == 5 and m["duration_s"] == 6.0
    assert m["in_view_share"] == pytest.approx(0.8)
    assert m["commands"] == 4 and m["moves_per_minute"] == pytest.approx(40.0)
    assert m["reversals"] == 1 and m["reversals_after_settle"] == 0
    assert m["settle_step"] == 2
    assert m["centring_error_median"] == pytest.approx(0.1)
    assert m["latency"]["capture"]["median_ms"] == 10.0 and m["latency"]["total"]["median_ms"] == 11.0
    assert m["positions_from"] == "truth"


def test_without_truth_positions_come_from_perception_and_view_from_projection():
    r = rec(0, 0.0)
    del r["truth"]
    r["objects"] = [{"label": "red_block", "position_mm": [300.0, 0.0, 10.0]}]
    far = dict(r, index=1, t_s=1.0, objects=[{"label": "red_block", "position_mm": [300.0, 0.0, 900.0]}])
    m = closed_loop_metrics([r, far], Settings())
    assert m["positions_from"] == "perception" and m["in_view_share"] == 0.5


def test_frames_without_pose_or_objects_count_as_not_in_view():
    r = rec(0, 0.0)
    r["pose"] = None
    m = closed_loop_metrics([r, rec(1, 1.0)], Settings(), settle_window=1)
    assert m["in_view_share"] == 0.5 and m["settle_step"] == 1


def test_settling_needs_a_still_window():
    moving = [rec(k, float(k), "R" if k % 3 == 0 else "") for k in range(12)]
    assert closed_loop_metrics(moving, Settings(), settle_window=5)["settle_step"] is None
    still = moving[:4] + [rec(k, float(k)) for k in range(4, 12)]
    assert closed_loop_metrics(still, Settings(), settle_window=5)["settle_step"] == 4
