"""ZED ``SN<serial>.conf`` import: values, conventions (checked through rectification) and every error."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from zed_files import zed_conf_text

from ravencam.config import ZED_RESOLUTIONS, load_zed_conf
from ravencam.config.zed import parse_zed_conf, zed_resolution, zed_resolution_of
from ravencam.errors import CalibrationError
from ravencam.sources import Rectifier


@pytest.fixture
def conf(tmp_path):
    path = tmp_path / "SN12345.conf"
    path.write_text(zed_conf_text())
    return path


def test_hd_values_and_conventions(conf):
    calibration = load_zed_conf(conf)
    hd = list(ZED_RESOLUTIONS).index("HD")
    assert (calibration.width, calibration.height) == (1280, 720)
    assert calibration.left.fx == 700.5 and calibration.right.cx == pytest.approx(632.7)
    assert calibration.left.distortion == (-0.1721, 0.0253, 0.00041, -0.00022, 0.0)
    assert calibration.translation_mm == pytest.approx((-63.0421, 0.31 + hd / 100, -0.12 - hd / 100))
    assert calibration.rotation_rad == pytest.approx((-0.0013, 0.0021 + hd / 1000, 0.0007))  # (RX, CV, RZ)
    assert calibration.source == str(conf)


@pytest.mark.parametrize("name", list(ZED_RESOLUTIONS))
def test_every_resolution_has_its_size_and_intrinsics(conf, name):
    calibration = load_zed_conf(conf, name)
    width, height = ZED_RESOLUTIONS[name]
    assert (calibration.width, calibration.height) == (width, height)
    assert calibration.left.fx == pytest.approx(700.5 * width / 1280)
    assert zed_resolution_of(width, height) == name


def test_sdk_names_and_case_are_accepted(conf):
    assert load_zed_conf(conf, "hd720") == load_zed_conf(conf, "HD")
    assert zed_resolution("HD1080") == "FHD" and zed_resolution("hd2k") == "2K"


def test_legacy_translation_keys_without_resolution(tmp_path):
    path = tmp_path / "SN1.conf"
    path.write_text(zed_conf_text(legacy_translation=True))
    assert load_zed_conf(path, "VGA").translation_mm == pytest.approx((-63.0421, 0.31, -0.12))


def test_right_eye_lies_baseline_to_the_left_eyes_right(conf):
    """The sign convention: OpenCV's X_right = R·X_left + T, so the right eye's centre is −Rᵀ·T."""
    calibration = load_zed_conf(conf)
    rotation, _ = cv2.Rodrigues(np.array(calibration.rotation_rad))
    right_centre = -rotation.T @ np.array(calibration.translation_mm)
    assert right_centre[0] == pytest.approx(63.04, abs=0.05)  # +x: image right
    assert abs(right_centre[1]) < 1 and abs(right_centre[2]) < 1


def test_imported_calibration_rectifies_to_positive_disparity_and_true_depth(conf):
    calibration = load_zed_conf(conf)
    rectifier = Rectifier(calibration)
    assert rectifier.camera.baseline_mm == pytest.approx(math.dist((0, 0, 0), calibration.translation_mm))
    point = np.array([[12.0, -8.0, 150.0]])  # mm, raw left eye's frame, in front and near the centre
    k_left = np.array(
        [
            [calibration.left.fx, 0, calibration.left.cx],
            [0, calibration.left.fy, calibration.left.cy],
            [0, 0, 1],
        ]
    )
    k_right = np.array(
        [
            [calibration.right.fx, 0, calibration.right.cx],
            [0, calibration.right.fy, calibration.right.cy],
            [0, 0, 1],
        ]
    )
    raw_left, _ = cv2.projectPoints(
        point, np.zeros(3), np.zeros(3), k_left, np.array(calibration.left.distortion)
    )
    raw_right, _ = cv2.projectPoints(
        point,
        np.array(calibration.rotation_rad),
        np.array(calibration.translation_mm),
        k_right,
        np.array(calibration.right.distortion),
    )
    left = rectifier.rectify_points(raw_left.reshape(1, 2), "left")[0]
    right = rectifier.rectify_points(raw_right.reshape(1, 2), "right")[0]
    camera = rectifier.camera
    assert left[1] == pytest.approx(right[1], abs=0.5)
    disparity = left[0] - right[0]
    assert disparity > 0
    depth = camera.fx * camera.baseline_mm / disparity
    assert depth == pytest.approx((rectifier.R1 @ point[0])[2], rel=0.01)


@settings(max_examples=40, derandomize=True, deadline=None)
@given(baseline=st.floats(1.0, 500.0, allow_nan=False), res=st.sampled_from(list(ZED_RESOLUTIONS)))
def test_baseline_round_trips_through_the_text(baseline, res):
    calibration = parse_zed_conf(zed_conf_text(baseline), res)
    assert calibration.translation_mm[0] == -baseline
    assert calibration.baseline_mm >= baseline


def drop_key(text: str, key: str) -> str:
    kept = [line for line in text.splitlines(keepends=True) if not line.startswith(key + "=")]
    assert len(kept) == len(text.splitlines()) - 1
    return "".join(kept)


@pytest.mark.parametrize(
    "edit, message",
    [
        (
            lambda t: t.replace("[RIGHT_CAM_HD]", "[RIGHT_CAM_XX]"),
            r"missing section \[RIGHT_CAM_HD\] \(sections present: ",
        ),
        (lambda t: t.replace("[STEREO]", "[STEREOX]"), r"missing section \[STEREO\]"),
        (
            lambda t: t.replace("[LEFT_CAM_HD]\nfx=700.5\n", "[LEFT_CAM_HD]\n"),
            r"\[LEFT_CAM_HD\] is missing key fx",
        ),
        (
            lambda t: t.replace("[LEFT_CAM_HD]\nfx=700.5", "[LEFT_CAM_HD]\nfx=seven"),
            r"\[LEFT_CAM_HD\] fx = 'seven' is not a number",
        ),
        (
            lambda t: t.replace("[LEFT_CAM_HD]\nfx=700.5", "[LEFT_CAM_HD]\nfx=nan"),
            r"\[LEFT_CAM_HD\] fx = 'nan' must be finite",
        ),
        (
            lambda t: t.replace("[LEFT_CAM_HD]\nfx=700.5", "[LEFT_CAM_HD]\nfx=-700.5"),
            r"\[LEFT_CAM_HD\] fx = -700.5 must be > 0",
        ),
        (
            lambda t: t.replace("Baseline=63.0421", "Baseline=0"),
            r"\[STEREO\] Baseline = 0.0 must be > 0 \(mm\)",
        ),
        (lambda t: t.replace("Baseline=63.0421", ""), r"\[STEREO\] is missing key Baseline"),
        (lambda t: drop_key(t, "TY_HD"), r"\[STEREO\] is missing key TY_HD or TY"),
        (lambda t: drop_key(t, "CV_HD"), r"\[STEREO\] is missing key CV_HD"),
        (lambda t: "fx=1\n" + t, r"not a ZED calibration file: File contains no section headers"),
        (lambda t: t + "[STEREO]\nBaseline=1\n", r"not a ZED calibration file: .*STEREO.*already exists"),
    ],
)
def test_malformed_files_name_the_file_section_and_key(tmp_path, edit, message):
    path = tmp_path / "SN777.conf"
    path.write_text(edit(zed_conf_text()))
    with pytest.raises(CalibrationError, match=message) as info:
        load_zed_conf(path, "HD")
    assert str(path) in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(CalibrationError, match=r"calibration file not found: .*SN0.conf"):
        load_zed_conf(tmp_path / "SN0.conf")


def test_unknown_resolution_lists_the_known_ones(conf):
    with pytest.raises(CalibrationError, match=r"unknown ZED resolution '4K'; known: 2K \(2208×1242\), FHD"):
        load_zed_conf(conf, "4K")
    with pytest.raises(CalibrationError, match=r"no ZED resolution has 640×480 px per eye"):
        zed_resolution_of(640, 480)


def test_calibration_error_is_a_value_error(conf):
    with pytest.raises(ValueError):
        load_zed_conf(conf, "4K")
