"""Stereo rectification: raw frames and raw pixel coordinates into the rectified pair geometry uses.

From a :class:`~ravencam.config.StereoCalibration` (per-eye intrinsics and distortion, the right eye's
pose in the left eye's frame) OpenCV's ``stereoRectify`` rotates both eyes onto one image plane, with
``CALIB_ZERO_DISPARITY`` so both rectified eyes share one principal point (disparity = L_px − R_px is
then exactly f·S/depth, docs/design.md's triangulation). ``alpha = 0`` by default: the rectified images are
zoomed so that every pixel is valid — no black border a detector could mistake for an edge or that
would cut boxes — at the price of losing a thin rim of the raw view.
"""

from __future__ import annotations

from typing import Literal

import cv2
import numpy as np

from ravencam.config.camera import EyeCalibration, StereoCalibration, StereoCamera
from ravencam.errors import CalibrationError, SourceError

__all__ = ["Rectifier", "Eye"]

Eye = Literal["left", "right"]

# undistortPoints' default is a fixed 5 iterations, visibly short of convergence near the corners
# of a strongly distorting lens; iterate to 1e-9 instead.
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-9)


def _intrinsics(eye: EyeCalibration) -> np.ndarray:
    return np.array([[eye.fx, 0.0, eye.cx], [0.0, eye.fy, eye.cy], [0.0, 0.0, 1.0]])


class Rectifier:
    """Rectifies stereo frames and raw pixel coordinates of one calibration.

    >>> rectifier = Rectifier(load_zed_conf("SN12345.conf", "HD"))  # doctest: +SKIP
    >>> left_rect, right_rect = rectifier.rectify(left_raw, right_raw)  # doctest: +SKIP
    >>> rectifier.camera.baseline_mm  # doctest: +SKIP

    Attributes (OpenCV's names): ``R1``, ``R2`` (3, 3) rotations raw eye → rectified eye; ``P1``,
    ``P2`` (3, 4) projections of the rectified left eye's frame; ``Q`` (4, 4) disparity-to-depth;
    ``valid_roi_left``, ``valid_roi_right`` (x, y, w, h) of the fully valid rectified pixels.
    """

    def __init__(self, calibration: StereoCalibration, *, alpha: float = 0.0) -> None:
        if not 0.0 <= alpha <= 1.0:
            raise CalibrationError(f"alpha = {alpha} must be within [0, 1] (0: only valid pixels)")
        self.calibration = calibration
        self.alpha = float(alpha)
        self.size = (calibration.width, calibration.height)
        self._k = {"left": _intrinsics(calibration.left), "right": _intrinsics(calibration.right)}
        self._dist = {
            "left": np.array(calibration.left.distortion, dtype=np.float64),
            "right": np.array(calibration.right.distortion, dtype=np.float64),
        }
        rotation, _ = cv2.Rodrigues(np.array(calibration.rotation_rad, dtype=np.float64))
        translation = np.array(calibration.translation_mm, dtype=np.float64).reshape(3, 1)
        r1, r2, p1, p2, q, roi1, roi2 = cv2.stereoRectify(
            self._k["left"],
            self._dist["left"],
            self._k["right"],
            self._dist["right"],
            self.size,
            rotation,
            translation,
            flags=cv2.CALIB_ZERO_DISPARITY,
            alpha=self.alpha,
        )
        if abs(p2[1, 3]) > abs(p2[0, 3]):
            raise CalibrationError(
                f"calibration{_from(calibration)} is a vertical stereo pair "
                f"(translation_mm = {calibration.translation_mm}); ravencam needs the eyes side by side"
            )
        self.R1, self.R2, self.P1, self.P2, self.Q = r1, r2, p1, p2, q
        self.valid_roi_left, self.valid_roi_right = tuple(roi1), tuple(roi2)
        self._rect = {"left": (r1, p1), "right": (r2, p2)}
        self._maps: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # built on first use: points need none

    @property
    def camera(self) -> StereoCamera:
        """The rectified pair: one focal length fx = fy, the shared principal point, the baseline."""
        focal_px = float(self.P1[0, 0])
        return StereoCamera(
            width=self.size[0],
            height=self.size[1],
            fx=focal_px,
            fy=float(self.P1[1, 1]),
            cx=float(self.P1[0, 2]),
            cy=float(self.P1[1, 2]),
            baseline_mm=float(-self.P2[0, 3] / focal_px),  # P2[0, 3] = Tx·f with Tx = −S
        )

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Both raw frames, (H, W) or (H, W, C) at the calibration's size, remapped (bilinear)."""
        return self.rectify_image(left, "left"), self.rectify_image(right, "right")

    def rectify_image(self, image: np.ndarray, eye: Eye) -> np.ndarray:
        """One raw frame of ``eye`` remapped into the rectified view; same shape and dtype."""
        image = np.asarray(image)
        width, height = self.size
        if image.ndim not in (2, 3) or image.shape[:2] != (height, width):
            raise SourceError(
                f"{eye} frame has shape {image.shape}; the calibration{_from(self.calibration)} "
                f"is for {width}×{height} px per eye"
            )
        map_xy, map_fraction = self._map(_eye(eye))
        return cv2.remap(image, map_xy, map_fraction, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)

    def _map(self, eye: Eye) -> tuple[np.ndarray, np.ndarray]:
        if eye not in self._maps:
            r, p = self._rect[eye]
            # fixed-point maps (1/32 px): remap's fast path, well inside detection accuracy
            self._maps[eye] = cv2.initUndistortRectifyMap(
                self._k[eye], self._dist[eye], r, p[:, :3], self.size, cv2.CV_16SC2
            )
        return self._maps[eye]

    def rectify_points(self, points_px: np.ndarray, eye: Eye) -> np.ndarray:
        """Raw pixel coordinates of ``eye``, (N, 2) px, as pixel coordinates of its rectified view."""
        points = np.asarray(points_px, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 2:
            raise ValueError(f"points_px must have shape (N, 2), got {points.shape}")
        if len(points) == 0:
            return points.copy()
        eye = _eye(eye)
        r, p = self._rect[eye]
        out = cv2.undistortPoints(
            points.reshape(-1, 1, 2), self._k[eye], self._dist[eye], R=r, P=p, criteria=_UNDISTORT_CRITERIA
        )
        return out.reshape(-1, 2)


def _eye(eye: str) -> Eye:
    if eye not in ("left", "right"):
        raise ValueError(f"eye = {eye!r}; expected 'left' or 'right'")
    return eye  # type: ignore[return-value]


def _from(calibration: StereoCalibration) -> str:
    return f" from {calibration.source}" if calibration.source else ""
