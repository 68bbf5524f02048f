import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ravencam.errors import GeometryError
from ravencam.geometry import (
    CameraPose,
    image_plane,
    image_plane_batch,
    stack_bases,
    visible_half_height,
    weighted_centroid,
)


def test_equal_weights_give_the_mean():
    pts = np.array([[1.0, 2, 3], [3, 4, 5], [5, 0, 1]])
    np.testing.assert_allclose(weighted_centroid(pts), pts.mean(axis=0))
    np.testing.assert_allclose(weighted_centroid(pts, [2, 2, 2]), pts.mean(axis=0))
    np.testing.assert_allclose(weighted_centroid(pts, [0, 1, 0]), pts[1])


@pytest.mark.parametrize(
    "pts, w, msg",
    [
        (np.zeros((0, 3)), None, "zero points"),
        (np.zeros((2, 3)), [0, 0], "sum to zero"),
        (np.zeros((2, 3)), [1, -1], "≥ 0"),
        (np.zeros((2, 3)), [1], r"must be \(2,\)"),
    ],
)
def test_centroid_errors(pts, w, msg):
    with pytest.raises(GeometryError, match=msg):
        weighted_centroid(pts, w)


def test_visible_half_height_eq6_and_intrinsics():
    assert visible_half_height(300.0, "paper") == pytest.approx(300 * np.tan(np.pi / 6))
    assert visible_half_height(300.0, "intrinsics", cy_px=360, fy_px=700) == pytest.approx(300 * 360 / 700)


def test_central_and_paper_projection_hand_computed():
    # identity pose: n = +x, h = +z, v = +y
    pts = np.array([[600.0, 0, 100], [300.0, 0, -100]])
    central = image_plane(pts, projection="central")
    paper = image_plane(pts, projection="paper")
    assert central.d_cam_mm == paper.d_cam_mm == 450  # eq. 5
    np.testing.assert_allclose(paper.uv_mm, [[100, 0], [-100, 0]])
    np.testing.assert_allclose(central.uv_mm, [[75, 0], [-150, 0]])
    np.testing.assert_allclose(central.centroid_uv_mm, [0, 0], atol=1e-12)
    assert paper.mean_radius_mm == pytest.approx(100)
    assert central.mean_radius_mm == pytest.approx(112.5)
    np.testing.assert_allclose(central.origin_arm, [450, 0, 0])


@settings(max_examples=150, derandomize=True)
@given(
    n=st.tuples(*[st.floats(-1, 1)] * 3).filter(
        lambda n: np.linalg.norm(n) > 0.3 and abs(n[1]) / np.linalg.norm(n) < 0.95
    ),
    local=st.lists(
        st.tuples(st.floats(-100, 100), st.floats(-100, 100), st.floats(50, 500)), min_size=1, max_size=8
    ),
    projection=st.sampled_from(["central", "paper"]),
)
def test_projected_points_lie_on_the_plane(n, local, projection):
    pose = CameraPose(np.array([5.0, -7.0, 11.0]), np.asarray(n))
    h, v, nn = pose.basis
    local = np.asarray(local)
    pts = pose.position_mm + local @ np.stack([h, v, nn])
    plane = image_plane(pts, pose, projection=projection)
    on_plane = plane.origin_arm + plane.uv_mm[:, :1] * h + plane.uv_mm[:, 1:] * v
    assert np.allclose((on_plane - pose.position_mm) @ nn, plane.d_cam_mm)
    if projection == "central":  # on the ray from the camera through the object
        rel = pts - pose.position_mm
        cross = np.cross(rel, on_plane - pose.position_mm)
        assert np.allclose(cross / (np.linalg.norm(rel, axis=1, keepdims=True) ** 2), 0, atol=1e-9)
    centroid_on_plane = plane.origin_arm + plane.centroid_uv_mm @ np.stack([h, v])
    np.testing.assert_allclose(centroid_on_plane, plane.centroid_arm, atol=1e-9)


def test_object_behind_the_camera_is_refused_for_central_projection():
    with pytest.raises(GeometryError, match="object 1 lies -10.000 mm along the optical axis"):
        image_plane(np.array([[300.0, 0, 0], [-10.0, 0, 0]]))


def test_batch_matches_per_frame():
    rng = np.random.default_rng(3)
    poses = [
        CameraPose(rng.normal(size=3) * 10, [1, rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5)])
        for _ in range(10)
    ]
    pts = np.stack(
        [
            p.position_mm + (rng.uniform([-80, -80, 100], [80, 80, 400], (6, 3))) @ np.stack(p.basis)
            for p in poses
        ]
    )
    valid = rng.random((10, 6)) > 0.3
    valid[:, 0] = True
    w = rng.uniform(0.5, 2, (10, 6))
    positions, bases = stack_bases(poses)
    for projection in ("central", "paper"):
        batch = image_plane_batch(pts, valid, w, positions, bases, projection)
        for f, pose in enumerate(poses):
            one = image_plane(pts[f][valid[f]], pose, w[f][valid[f]], projection)
            assert batch["ok"][f]
            assert batch["d_cam_mm"][f] == pytest.approx(one.d_cam_mm)
            np.testing.assert_allclose(batch["centroid_uv_mm"][f], one.centroid_uv_mm, atol=1e-9)
            assert batch["mean_radius_mm"][f] == pytest.approx(one.mean_radius_mm)
