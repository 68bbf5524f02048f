"""Rectification against ground truth: 3-D points projected through a distorting, rotated raw pair."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ravencam.config import EyeCalibration, StereoCalibration
from ravencam.errors import CalibrationError, SourceError
from ravencam.sources import Rectifier

WIDTH, HEIGHT = 1280, 720

# A ZED-Mini-like pair, made deliberately imperfect: different intrinsics per eye, barrel distortion
# with tangential terms, a rotation of about a degree and a small vertical/axial offset.
CALIBRATION = StereoCalibration(
    width=WIDTH,
    height=HEIGHT,
    left=EyeCalibration(
        fx=702.0, fy=699.0, cx=645.0, cy=357.0, k1=-0.17, k2=0.025, p1=0.0008, p2=-0.0005, k3=0.0
    ),
    right=EyeCalibration(
        fx=697.0, fy=701.5, cx=633.0, cy=366.0, k1=-0.165, k2=0.022, p1=-0.0004, p2=0.0006, k3=0.001
    ),
    rotation_rad=(0.012, -0.018, 0.006),
    translation_mm=(-63.0, 0.7, -0.4),
)


def project_raw(points_left: np.ndarray, calibration: StereoCalibration) -> tuple[np.ndarray, np.ndarray]:
    """Raw (distorted) pixels (N, 2) of points (N, 3) mm given in the raw left eye's frame."""

    def k(eye: EyeCalibration) -> np.ndarray:
        return np.array([[eye.fx, 0, eye.cx], [0, eye.fy, eye.cy], [0, 0, 1]], dtype=np.float64)

    left, _ = cv2.projectPoints(
        points_left, np.zeros(3), np.zeros(3), k(calibration.left), np.array(calibration.left.distortion)
    )
    right, _ = cv2.projectPoints(
        points_left,
        np.array(calibration.rotation_rad),
        np.array(calibration.translation_mm),
        k(calibration.right),
        np.array(calibration.right.distortion),
    )
    return left.reshape(-1, 2), right.reshape(-1, 2)


def triangulate_design(left_px: np.ndarray, right_px: np.ndarray, camera) -> np.ndarray:
    """docs/design.md's triangulation (paper eqs. 1-4 with cx, cy, fx, fy), written out independently.

    Returns points (N, 3) in the rectified left eye's OpenCV frame (x right, y down, z forward).
    """
    s = camera.baseline_mm
    disparity = left_px[:, 0] - right_px[:, 0]
    d = camera.fx * s / disparity  # eq. 1
    d_h = s * (0.5 + (right_px[:, 0] - camera.cx) / disparity)  # eq. 2, from the eyes' midpoint
    y = (left_px[:, 1] + right_px[:, 1]) / 2
    d_v = d * (camera.cy - y) / camera.fy  # eq. 3, up positive
    # P = C + d·n + d_h·h + d_v·v with C = (S/2, 0, 0), h = +x, v = −y, n = +z
    return np.stack([s / 2 + d_h, -d_v, d], axis=-1)


def points_in_view(rng: np.random.Generator, calibration: StereoCalibration, n: int, margin_px: float = 40):
    """Random points 60-400 mm deep whose raw projections lie inside both images (with a margin)."""
    depth = rng.uniform(60.0, 400.0, 4 * n)
    x = rng.uniform(-0.9, 0.9, 4 * n) * depth
    y = rng.uniform(-0.5, 0.5, 4 * n) * depth
    points = np.stack([x, y, depth], axis=-1)
    left, right = project_raw(points, calibration)
    inside = np.ones(len(points), dtype=bool)
    for px in (left, right):
        inside &= (px[:, 0] > margin_px) & (px[:, 0] < calibration.width - margin_px)
        inside &= (px[:, 1] > margin_px) & (px[:, 1] < calibration.height - margin_px)
    assert inside.sum() >= n
    return points[inside][:n]


def check_rectified_geometry(calibration: StereoCalibration, points: np.ndarray) -> None:
    rectifier = Rectifier(calibration)
    raw_left, raw_right = project_raw(points, calibration)
    left = rectifier.rectify_points(raw_left, "left")
    right = rectifier.rectify_points(raw_right, "right")

    assert np.max(np.abs(left[:, 1] - right[:, 1])) <= 0.5  # the same row in both eyes
    assert np.all(left[:, 0] - right[:, 0] > 0)  # disparity L − R > 0

    truth_rect = points @ rectifier.R1.T  # the rectified left frame is the raw one rotated by R1
    found = triangulate_design(left, right, rectifier.camera)
    error = np.linalg.norm(found - truth_rect, axis=1)
    assert np.all(error <= 0.01 * truth_rect[:, 2])  # ≤ 1 % of depth


def test_points_rectify_onto_one_row_and_triangulate_to_truth():
    points = points_in_view(np.random.default_rng(7), CALIBRATION, 200)
    check_rectified_geometry(CALIBRATION, points)


def test_rectification_is_far_tighter_than_the_requirement():
    rectifier = Rectifier(CALIBRATION)
    points = points_in_view(np.random.default_rng(8), CALIBRATION, 200)
    raw_left, raw_right = project_raw(points, CALIBRATION)
    left = rectifier.rectify_points(raw_left, "left")
    right = rectifier.rectify_points(raw_right, "right")
    assert np.max(np.abs(left[:, 1] - right[:, 1])) < 1e-3
    found = triangulate_design(left, right, rectifier.camera)
    assert np.max(np.linalg.norm(found - points @ rectifier.R1.T, axis=1) / points[:, 2]) < 1e-5


@settings(max_examples=25, derandomize=True, deadline=None)
@given(
    rotation=st.tuples(*[st.floats(-0.03, 0.03)] * 3),
    offset=st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)),
    baseline=st.floats(40.0, 120.0),
    k1=st.floats(-0.25, 0.05),
    seed=st.integers(0, 2**16),
)
def test_random_calibrations_rectify_and_triangulate(rotation, offset, baseline, k1, seed):
    calibration = CALIBRATION.model_copy(
        update={
            "rotation_rad": rotation,
            "translation_mm": (-baseline, *offset),
            "left": CALIBRATION.left.model_copy(update={"k1": k1}),
            "right": CALIBRATION.right.model_copy(update={"k1": k1 * 0.95}),
        }
    )
    check_rectified_geometry(calibration, points_in_view(np.random.default_rng(seed), calibration, 50))


def test_rectified_camera_model():
    rectifier = Rectifier(CALIBRATION)
    camera = rectifier.camera
    assert camera.fx == camera.fy
    assert (camera.width, camera.height) == (WIDTH, HEIGHT)
    assert camera.baseline_mm == pytest.approx(CALIBRATION.baseline_mm, rel=1e-9)
    # CALIB_ZERO_DISPARITY: both rectified eyes share the principal point
    assert rectifier.P2[0, 2] == pytest.approx(camera.cx) and rectifier.P2[1, 2] == pytest.approx(camera.cy)
    assert 0 < camera.cx < WIDTH and 0 < camera.cy < HEIGHT


def test_undistorted_calibration_without_rotation_is_the_identity():
    eye = EyeCalibration(fx=700.0, fy=700.0, cx=640.0, cy=360.0)
    calibration = StereoCalibration(width=WIDTH, height=HEIGHT, left=eye, right=eye)
    rectifier = Rectifier(calibration)
    assert rectifier.camera.fx == pytest.approx(700.0)
    assert (rectifier.camera.cx, rectifier.camera.cy) == pytest.approx((640.0, 360.0))
    pts = np.array([[10.0, 20.0], [640.0, 360.0], [1200.5, 700.25]])
    assert rectifier.rectify_points(pts, "left") == pytest.approx(pts, abs=1e-3)  # alpha scaling, not exact
    image = np.random.default_rng(0).integers(0, 255, (HEIGHT, WIDTH, 3), dtype=np.uint8)
    left, right = rectifier.rectify(image, image)
    assert left.shape == image.shape and left.dtype == image.dtype
    assert np.array_equal(left[1:-1, 1:-1], image[1:-1, 1:-1])


def render_dot(center_px: np.ndarray, sigma_px: float = 2.0) -> np.ndarray:
    ys, xs = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float32)
    r2 = (xs - center_px[0]) ** 2 + (ys - center_px[1]) ** 2
    return np.exp(-r2 / (2 * sigma_px**2)).astype(np.float32)


def centroid(image: np.ndarray) -> np.ndarray:
    peak = np.unravel_index(np.argmax(image), image.shape)
    y0, y1 = max(peak[0] - 12, 0), peak[0] + 13
    x0, x1 = max(peak[1] - 12, 0), peak[1] + 13
    window = image[y0:y1, x0:x1].astype(np.float64)
    ys, xs = np.mgrid[y0:y1, x0:x1]
    return np.array([(window * xs).sum(), (window * ys).sum()]) / window.sum()


@pytest.mark.parametrize("eye", ["left", "right"])
@pytest.mark.parametrize("raw_px", [(640.0, 360.0), (150.3, 110.7), (1150.6, 640.2), (900.25, 200.75)])
def test_image_remap_moves_a_dot_where_point_rectification_says(eye, raw_px):
    rectifier = Rectifier(CALIBRATION)
    raw = render_dot(np.array(raw_px))
    rectified = rectifier.rectify_image(raw, eye)
    expected = rectifier.rectify_points(np.array([raw_px]), eye)[0]
    assert np.linalg.norm(centroid(rectified) - expected) < 0.15


def test_rectify_pair_matches_per_eye_remap():
    rectifier = Rectifier(CALIBRATION)
    left_raw, right_raw = render_dot(np.array([400.0, 300.0])), render_dot(np.array([380.0, 305.0]))
    left, right = rectifier.rectify(left_raw, right_raw)
    assert np.array_equal(left, rectifier.rectify_image(left_raw, "left"))
    assert np.array_equal(right, rectifier.rectify_image(right_raw, "right"))


def test_alpha_zero_crops_to_valid_pixels_and_alpha_one_keeps_every_raw_pixel():
    corners = np.array([[0.0, 0.0], [WIDTH - 1, 0.0], [0.0, HEIGHT - 1], [WIDTH - 1, HEIGHT - 1]])
    cropped = Rectifier(CALIBRATION).rectify_points(corners, "left")
    kept = Rectifier(CALIBRATION, alpha=1.0).rectify_points(corners, "left")
    outside = (cropped[:, 0] < 0) | (cropped[:, 0] > WIDTH) | (cropped[:, 1] < 0) | (cropped[:, 1] > HEIGHT)
    assert outside.all()  # alpha = 0 zooms in: the raw corners fall outside the rectified view
    assert np.all((kept >= -1) & (kept <= [WIDTH, HEIGHT]))
    x, y, w, h = Rectifier(CALIBRATION).valid_roi_left
    assert w * h >= 0.99 * WIDTH * HEIGHT


def test_empty_points_give_an_empty_array():
    assert Rectifier(CALIBRATION).rectify_points(np.zeros((0, 2)), "right").shape == (0, 2)


def test_frame_of_the_wrong_size_is_refused_with_both_sizes():
    rectifier = Rectifier(CALIBRATION.model_copy(update={"source": "SN123.conf"}))
    with pytest.raises(SourceError, match=r"left frame has shape \(480, 640, 3\).*SN123.conf.*1280×720"):
        rectifier.rectify(np.zeros((480, 640, 3), np.uint8), np.zeros((HEIGHT, WIDTH, 3), np.uint8))


def test_bad_points_and_eye_are_refused():
    rectifier = Rectifier(CALIBRATION)
    with pytest.raises(ValueError, match=r"shape \(N, 2\), got \(3,\)"):
        rectifier.rectify_points(np.zeros(3), "left")
    with pytest.raises(ValueError, match="eye = 'middle'"):
        rectifier.rectify_points(np.zeros((1, 2)), "middle")


def test_alpha_out_of_range_is_refused():
    with pytest.raises(CalibrationError, match=r"alpha = 1.5 must be within \[0, 1\]"):
        Rectifier(CALIBRATION, alpha=1.5)


def test_vertical_stereo_is_refused():
    vertical = CALIBRATION.model_copy(update={"translation_mm": (-1.0, 63.0, 0.0), "source": "rig.conf"})
    with pytest.raises(CalibrationError, match="rig.conf is a vertical stereo pair"):
        Rectifier(vertical)
