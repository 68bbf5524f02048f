import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support.stereo import project

from ravencam.config import StereoCamera
from ravencam.geometry import CameraPose, stack_bases, triangulate, triangulate_batch

unit = st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda v: 0.2 < np.linalg.norm(v))
positions = st.tuples(*[st.floats(-500, 500)] * 3)
cameras = st.builds(
    StereoCamera,
    fx=st.floats(300, 1500),
    fy=st.floats(300, 1500),
    cx=st.floats(200, 1000),
    cy=st.floats(150, 600),
    baseline_mm=st.floats(10, 120),
)


def _pose(c, n):
    n = np.asarray(n) / np.linalg.norm(n)
    if abs(n[1]) > 0.99:
        return None
    return CameraPose(np.asarray(c), n)


@settings(max_examples=300, derandomize=True, deadline=None)
@given(
    c=positions,
    n=unit,
    cam=cameras,
    local=st.lists(
        st.tuples(st.floats(-200, 200), st.floats(-200, 200), st.floats(50, 800)), min_size=1, max_size=12
    ),
)
def test_projected_points_triangulate_back(c, n, cam, local):
    pose = _pose(c, n)
    if pose is None:
        return
    h, v, nn = pose.basis
    local = np.asarray(local)
    points = pose.position_mm + local[:, :1] * h + local[:, 1:2] * v + local[:, 2:] * nn
    left, right = project(points, pose, cam)
    tri = triangulate(left, right, cam, pose)
    assert tri.valid.all()
    err = np.linalg.norm(tri.points_arm - points, axis=1) / np.linalg.norm(points - pose.position_mm, axis=1)
    assert err.max() < 1e-9
    np.testing.assert_allclose(tri.depth_mm, local[:, 2], rtol=1e-9)


def test_paper_equations_hand_computed():
    # Paper eqs. 1-3 with f = 700 px, S = 63 mm, 1280x720: L = 700, R = 560 → disparity 140 px.
    cam = StereoCamera()
    tri = triangulate(np.array([[700.0, 300.0]]), np.array([[560.0, 300.0]]), cam, row="right")
    d = 700 * 63 / 140  # eq. 1: 315 mm
    d_h = 63 * (0.5 + (560 - 640) / 140)  # eq. 2: -4.5 mm
    d_v = 63 * (360 - 300) / 140  # eq. 3: 27 mm
    # identity pose: n = +x, h = +z, v = h x n = +y
    np.testing.assert_allclose(tri.points_arm[0], [d, d_v, d_h])


def test_row_mean_versus_paper_right_row():
    cam = StereoCamera()
    left, right = np.array([[700.0, 300.0]]), np.array([[560.0, 310.0]])
    mean = triangulate(left, right, cam, row="mean").points_arm[0]
    paper = triangulate(left, right, cam, row="right").points_arm[0]
    assert mean[1] == pytest.approx(63 * (360 - 305) / 140)
    assert paper[1] == pytest.approx(63 * (360 - 310) / 140)


@pytest.mark.parametrize("right_x", [700.0, 720.0, np.nan, np.inf])
def test_zero_negative_or_nonfinite_disparity_is_invalid_never_nan(right_x):
    with np.errstate(all="raise"):  # any division by zero would raise here
        tri = triangulate(
            np.array([[700.0, 300.0], [700.0, 300.0]]),
            np.array([[right_x, 300.0], [600.0, 300.0]]),
            StereoCamera(),
        )
    assert tri.valid.tolist() == [False, True]
    assert np.isfinite(tri.points_arm).all() and np.isfinite(tri.depth_mm).all()
    assert (tri.points_arm[0] == 0).all()


def test_batch_equals_per_frame():
    rng = np.random.default_rng(7)
    cam = StereoCamera()
    poses = [CameraPose(rng.uniform(-100, 100, 3), rng.normal(size=3) * [1, 0.3, 1]) for _ in range(20)]
    left = rng.uniform(400, 900, (20, 5, 2))
    right = left - [rng.uniform(-5, 200), 0]
    right[..., 1] += rng.normal(0, 2, (20, 5))
    right[3, 2] = np.nan
    positions, bases = stack_bases(poses)
    batch = triangulate_batch(left, right, cam, positions, bases)
    for f, pose in enumerate(poses):
        one = triangulate(left[f], right[f], cam, pose)
        np.testing.assert_allclose(batch.points_arm[f], one.points_arm, atol=1e-9)
        assert (batch.valid[f] == one.valid).all()
    assert not batch.valid[3, 2]


def test_mismatched_shapes_are_refused():
    with pytest.raises(ValueError, match=r"must both be \(\.\.\., N, 2\)"):
        triangulate(np.zeros((2, 2)), np.zeros((3, 2)), StereoCamera())
