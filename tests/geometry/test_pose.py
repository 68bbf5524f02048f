import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ravencam.errors import DegenerateBasisError, GeometryError
from ravencam.geometry import CameraPose, camera_basis


def test_identity_is_the_camera_frame():
    h, v, n = CameraPose.identity().basis
    assert n.tolist() == [1, 0, 0] and h.tolist() == [0, 0, 1] and v.tolist() == [0, 1, 0]


@settings(max_examples=200, derandomize=True)
@given(st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda n: np.linalg.norm(n) > 0.1))
def test_derived_basis_is_orthonormal_left_handed_and_h_horizontal(n):
    n = np.asarray(n) / np.linalg.norm(n)
    if abs(n[1]) > 0.999:
        with pytest.raises(DegenerateBasisError):
            camera_basis(n)
        return
    h, v, nn = camera_basis(n)
    m = np.stack([h, v, nn])
    np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
    assert h[1] == 0
    assert np.linalg.det(m) == pytest.approx(-1)  # (h, v, n) is left-handed
    assert v[1] >= -1e-12  # v points to the image's top for a level camera


def test_straight_down_without_horizontal_names_the_fix():
    with pytest.raises(
        DegenerateBasisError, match=r"\|n_y\| = 1\.000000 > 0\.999.*'horizontal' must be given"
    ):
        CameraPose(np.zeros(3), np.array([0.0, -1.0, 0.0]))


def test_straight_down_with_horizontal_is_fine():
    pose = CameraPose(np.zeros(3), np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, 1.0]))
    h, v, n = pose.basis
    assert v.tolist() == pytest.approx([1.0, 0.0, 0.0])  # image top points into the operating space


def test_horizontal_parallel_to_axis_is_refused():
    with pytest.raises(DegenerateBasisError, match="parallel"):
        CameraPose(np.zeros(3), np.array([1.0, 0, 0]), np.array([2.0, 0, 0]))


@pytest.mark.parametrize("bad", [[0, 0, 0], [np.nan, 0, 1], [1, 2]])
def test_bad_vectors_are_refused(bad):
    with pytest.raises(GeometryError):
        CameraPose(np.zeros(3), np.array(bad, dtype=float))


def test_cam_from_arm_round_trip_and_opencv_axes():
    pose = CameraPose(np.array([10.0, 20, 30]), np.array([1.0, -0.5, 0.2]))
    pts = np.random.default_rng(0).normal(size=(5, 3)) * 100
    np.testing.assert_allclose(pose.to_arm(pose.to_camera(pts)), pts, atol=1e-9)
    r = pose.cam_from_arm
    assert np.linalg.det(r) == pytest.approx(1)  # OpenCV axes are right-handed
    h, v, n = pose.basis
    np.testing.assert_allclose(
        pose.to_camera((pose.position_mm + v)[None])[0], [0, -1, 0], atol=1e-12
    )  # up is −y


def test_mount_offset_moves_and_turns_the_camera():
    pose = CameraPose.identity()
    moved = pose.with_mount((0.0, 0.0, 5.0), (0.0, 0.0, 0.0))
    np.testing.assert_allclose(moved.position_mm, [5, 0, 0])  # 5 mm along n = +x
    turned = pose.with_mount((0, 0, 0), (0.0, np.radians(10), 0.0))  # about v (= +y)
    assert np.degrees(np.arccos(turned.optical_axis @ pose.optical_axis)) == pytest.approx(10)
    assert pose.with_mount((0, 0, 0), (0, 0, 0)) is pose
