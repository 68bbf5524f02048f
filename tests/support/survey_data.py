"""A hand-made truth set whose proposals are known by hand, and the votes of four raters on it.

The camera sits at the arm origin looking along +x (h = +z, v = +y); two blocks 200 mm away lie on
the image plane itself (d_cam = 200 mm), so h_visible = 200·tan 30° = 115.5 mm, the zoom ring is
57.7 ± 11.5 mm and the pan/tilt tolerance 34.6 mm (the default rules):

pair  blocks (y, z) mm            centroid (u, v)   mean radius   proposal (zoom, tilt, pan)
 0    (0, −55), (0, +55)           (0, 0)            55            none, none, none
 1    (0, +40), (0, +80)           (+60, 0)          20            in,   none, right
 2    (−60, −90), (−60, +90)       (0, −60)          90            out,  down, none
 3    (+50, −105), (+50, +5)       (−50, +50)        55            none, up,   left
"""

from __future__ import annotations

import numpy as np

from ravencam.config import StereoCamera
from ravencam.geometry.pose import CameraPose
from ravencam.scene import project_points

CAMERA = StereoCamera().scaled(320, 180)
POSE = CameraPose.identity()
BLOCKS_YZ = {
    0: [(0.0, -55.0), (0.0, 55.0)],
    1: [(0.0, 40.0), (0.0, 80.0)],
    2: [(-60.0, -90.0), (-60.0, 90.0)],
    3: [(50.0, -105.0), (50.0, 5.0)],
}
PROPOSED = {
    0: ("none", "none", "none"),
    1: ("in", "none", "right"),
    2: ("out", "down", "none"),
    3: ("none", "up", "left"),
}

# Raters a–d; per pair the choices (zoom, tilt, pan). Majorities, ties marked:
#  0: zoom in; tilt none; pan left/right 2–2 → excluded
#  1: zoom in; tilt up/none 2–2 → none; pan right
#  2: zoom out/none 2–2 → none; tilt down; pan none
#  3: zoom none; tilt down; pan left/none 2–2 → none
VOTES_CSV = """pair_id,rater,zoom,tilt,pan
0,a,in,none,left
0,b,in,none,left
0,c,in,none,right
0,d,none,none,right
1,a,in,up,right
1,b,In,up,right
1,c,out,none,right
1,d,none,none,none
2,a,out,down,none
2,b,out,down,none
2,c,none,down,left
2,d,none,up,right
3,a,none,down,left
3,b,none,down,left
3,c,none,up,none
3,d,in,none,none
"""


def detections_json(
    points_arm: np.ndarray, labels=("red_block", "green_block"), half_px: float = 6.0
) -> dict:
    """Both eyes' detections of ``points_arm`` (N, 3): a box of ±half_px around each projected point."""
    left, right, _ = project_points(points_arm, POSE, CAMERA)
    eyes = {}
    for eye, px in (("left", left), ("right", right)):
        eyes[eye] = [
            {
                "label": label,
                "score": 1.0,
                "point": [x, y],
                "box": [x - half_px, y - half_px, x + half_px, y + half_px],
            }
            for label, (x, y) in zip(labels, px.tolist(), strict=True)
        ]
    return eyes


def points_of(pair_id: int) -> np.ndarray:
    return np.array([[200.0, y, z] for y, z in BLOCKS_YZ[pair_id]])


def truth_entry(pair_id: int) -> dict:
    """One truth.jsonl line in the dataset format of docs/formats.md."""
    dets = detections_json(points_of(pair_id))
    objects = []
    for k, (label, centre) in enumerate(zip(("red_block", "green_block"), points_of(pair_id), strict=True)):
        obj = {"instance_id": k + 1, "label": label, "centre_mm": centre.tolist()}
        for eye in ("left", "right"):
            d = dets[eye][k]
            obj[eye] = {
                "centre_px": d["point"],
                "box": d["box"],
                "visible_px": 144,
                "unoccluded_px": 144,
                "visible_fraction": 1.0,
                "truncated": False,
            }
        objects.append(obj)
    return {
        "pair_id": pair_id,
        "seed": [0, pair_id],
        "left_image": f"left/{pair_id:06d}.png",
        "right_image": f"right/{pair_id:06d}.png",
        "camera": CAMERA.model_dump(),
        "pose": POSE.to_json(),
        "objects": objects,
    }
