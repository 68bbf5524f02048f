"""The one pinhole projection against the independent test projector, and triangulation inverting it."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from support.stereo import project

from ravencam.config import StereoCamera
from ravencam.geometry import CameraPose, triangulate
from ravencam.geometry.pose import rotation_of_vector
from ravencam.geometry.projection import pinhole_px, project_points

unit = st.tuples(*[st.floats(-1, 1)] * 3).filter(
    lambda v: 0.2 < np.linalg.norm(v) and abs(v[1]) < 0.9 * np.linalg.norm(v)
)
# two camera models (the property runs over poses and points; test_triangulation varies the cameras)
cameras = st.sampled_from(
    [StereoCamera(), StereoCamera(width=320, height=180, fx=175, fy=175, cx=160, cy=90)]
)
local = st.lists(
    st.tuples(st.floats(-200, 200), st.floats(-200, 200), st.floats(50, 800)), min_size=1, max_size=8
)


@settings(max_examples=200, derandomize=True, deadline=None)
@given(c=st.tuples(*[st.floats(-500, 500)] * 3), n=unit, cam=cameras, local=local)
def test_project_points_is_the_pinhole_model_and_triangulates_back(c, n, cam, local):
    pose = CameraPose(np.asarray(c, float), np.asarray(n, float) / np.linalg.norm(n))
    h, v, nn = pose.basis
    a = np.asarray(local)
    points = pose.position_mm + a[:, :1] * h + a[:, 1:2] * v + a[:, 2:] * nn
    left, right, depth = project_points(points, pose, cam)
    want_left, want_right = project(points, pose, cam)
    np.testing.assert_allclose(left, want_left, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(right, want_right, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(depth, a[:, 2], rtol=1e-12)
    tri = triangulate(left, right, cam, pose)
    assert tri.valid.all() and np.allclose(tri.points_arm, points, rtol=1e-9, atol=1e-6)


def test_pinhole_px_of_the_optical_axis_is_the_principal_point():
    cam = StereoCamera(width=320, height=180, fx=175, fy=175, cx=160, cy=90)
    np.testing.assert_allclose(
        pinhole_px(np.array([[0.0, 0.0, 250.0], [35.0, -17.5, 175.0]]), cam), [[160.0, 90.0], [195.0, 72.5]]
    )


@settings(max_examples=200, derandomize=True, deadline=None)
@given(
    axis=st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda v: np.linalg.norm(v) > 0.1), angle=st.floats(-3, 3)
)
def test_rotation_of_vector_is_a_rotation_about_its_axis(axis, angle):
    k = np.asarray(axis) / np.linalg.norm(axis)
    r = rotation_of_vector(angle * k)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) > 0
    np.testing.assert_allclose(r @ k, k, atol=1e-12)  # the axis stays put
    np.testing.assert_allclose(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1)), abs(angle), atol=1e-6)
