"""Hand-computed cases for every branch of every rule.

All frames use the identity pose (n = +x, h = +z, v = +y) and objects at 300 mm, so d_cam = 300 mm,
h_visible = 300·tan 30° = 173.205 mm, ring = 86.603, band = 17.321 (zoom out above 103.923, in below
69.282), tolerance T = 51.962 mm (disk: each axis beyond T/√2 = 36.742 mm).
"""

import numpy as np
import pytest

from ravencam.config import ControlRules, StereoCamera
from ravencam.control import Proposal, propose, propose_batch
from ravencam.geometry import CameraPose, stack_bases

HV = 300 * np.tan(np.pi / 6)
RING, BAND, TOL = 0.5 * HV, 0.1 * HV, 0.3 * HV
DEPTH = 300.0


def frame(centre_uv, radius, depth=DEPTH):
    """Two objects at ±radius along h around a centroid at (u, v)."""
    u, v = centre_uv
    return np.array([[depth, v, u - radius], [depth, v, u + radius]])


@pytest.mark.parametrize(
    "radius, zoom",
    [
        (RING + BAND + 1e-6, "out"),
        (RING + BAND - 1e-6, "none"),
        (RING, "none"),
        (RING - BAND + 1e-6, "none"),
        (RING - BAND - 1e-6, "in"),
        (0.0, "in"),
    ],
)
def test_zoom_thresholds(radius, zoom):
    p = propose(frame((0, 0), radius))
    assert p.zoom == zoom
    assert p.ring_mm == pytest.approx(RING) and p.band_mm == pytest.approx(BAND)
    assert p.mean_radius_mm == pytest.approx(radius)


def test_zoom_in_never_takes_the_nearest_object_inside_the_working_distance():
    rules = ControlRules(min_working_distance_mm=100, zoom_step_mm=6.35)
    near = propose(np.array([[106.0, 0, 0]]), rules=rules)  # one object: radius 0 → wants zoom in
    assert near.zoom == "none" and "minimum working distance" in near.reasons["zoom"]
    far = propose(np.array([[106.5, 0, 0]]), rules=rules)
    assert far.zoom == "in"
    paper = propose(np.array([[50.0, 0, 0]]), rules=ControlRules(min_working_distance_mm=0))
    assert paper.zoom == "in"  # the paper's one-object case, unguarded


@pytest.mark.parametrize(
    "uv, pan, tilt",
    [
        ((TOL + 1e-6, 0), "right", "none"),
        ((-TOL - 1e-6, 0), "left", "none"),
        ((TOL - 1e-6, 0), "none", "none"),
        ((0, TOL + 1e-6), "none", "up"),
        ((0, -TOL - 1e-6), "none", "down"),
        ((0, TOL - 1e-6), "none", "none"),
        ((40, 40), "none", "none"),
        ((-60, 60), "left", "up"),
    ],
)
def test_axes_tolerance(uv, pan, tilt):
    p = propose(frame(uv, RING))
    assert (p.pan, p.tilt, p.zoom) == (pan, tilt, "none")
    assert p.tolerance_mm == pytest.approx(TOL)
    np.testing.assert_allclose(p.centroid_uv_mm, uv, atol=1e-9)


@pytest.mark.parametrize(
    "uv, pan, tilt",
    [
        ((40, 40), "right", "up"),  # |c| = 56.6 > T, each component > T/√2
        ((-40, -40), "left", "down"),
        ((50, 10), "none", "none"),  # |c| = 51.0 < T
        ((55, 10), "right", "none"),  # outside, but v = 10 < T/√2
        ((TOL + 1e-6, 0), "right", "none"),
        ((TOL - 1e-6, 0), "none", "none"),
    ],
)
def test_disk_tolerance(uv, pan, tilt):
    p = propose(frame(uv, RING), rules=ControlRules(tolerance_shape="disk"))
    assert (p.pan, p.tilt) == (pan, tilt)


def test_intrinsics_visible_height():
    p = propose(frame((0, 0), RING), rules=ControlRules(visible_height="intrinsics"), camera=StereoCamera())
    assert p.h_visible_mm == pytest.approx(300 * 360 / 700)


def test_no_objects_no_move():
    p = propose(np.zeros((0, 3)))
    assert (
        p == Proposal() and p.commands == "" and p.summary() == "zoom none, tilt none, pan none (no objects)"
    )
    assert propose(frame((0, 0), 10), weights=np.zeros(2)).commands == ""


def test_weights_pull_the_centroid():
    pts = np.array([[300.0, 0, -100], [300.0, 0, 100]])
    p = propose(pts, weights=np.array([1.0, 3.0]))
    assert p.centroid_uv_mm[0] == pytest.approx(50)
    assert p.pan == "none"  # 50 < 51.96
    assert propose(pts, weights=np.array([0.0, 1.0])).pan == "right"


def test_commands_and_summary():
    p = propose(frame((60, -60), 0.0))
    assert (p.zoom, p.tilt, p.pan) == ("in", "down", "right")
    assert p.commands == "IDR"
    assert p.summary().startswith(
        "zoom in, tilt down, pan right (2 objects; centroid u = +60.0 mm, v = -60.0 mm"
    )
    assert p.to_json()["commands"] == "IDR"


def test_pose_rotates_the_decision():
    # Camera at the origin looking along +z: h = (−1, 0, 0). A point at +z 300, x = −80 lies to the right.
    pose = CameraPose(np.zeros(3), np.array([0.0, 0, 1]))
    p = propose(np.array([[-80.0, 0, 300], [-80.0, 0, 300]]), pose)
    assert p.pan == "right"


def test_batch_equals_per_frame():
    rng = np.random.default_rng(11)
    frames, n = 300, 5
    poses = [
        CameraPose(rng.normal(size=3) * 20, [1, rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6)])
        for _ in range(frames)
    ]
    pts = np.stack(
        [
            p.position_mm + rng.uniform([-150, -150, 80], [150, 150, 400], (n, 3)) @ np.stack(p.basis)
            for p in poses
        ]
    )
    valid = rng.random((frames, n)) > 0.25
    valid[:7] = False  # some frames with no objects
    positions, bases = stack_bases(poses)
    for rules in (
        ControlRules(),
        ControlRules(tolerance_shape="disk", projection="paper", min_working_distance_mm=0),
    ):
        batch = propose_batch(pts, valid, positions, bases, rules=rules)
        for f, pose in enumerate(poses):
            one = propose(pts[f][valid[f]], pose, rules=rules)
            assert batch.axes(f) == (one.zoom, one.tilt, one.pan), f
            assert batch.n_objects[f] == one.n_objects
