"""Camera models: the rectified stereo camera geometry uses, the raw calibration, and the mount."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

__all__ = ["StereoCamera", "EyeCalibration", "StereoCalibration", "CameraMount"]

Vec3 = Annotated[tuple[float, float, float], Field(description="three floats")]


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)  # every float finite


class StereoCamera(_Frozen):
    """A rectified stereo pair: one pinhole model shared by both eyes, eyes ``baseline_mm`` apart.

    Defaults are the ZED Mini at HD720 (1280×720 per eye, f = 700 px, S = 63 mm, principal point at the
    image centre), the paper's numbers.
    """

    width: int = Field(1280, gt=0, le=65535, description="image width per eye, px")
    height: int = Field(720, gt=0, le=65535, description="image height per eye, px")
    fx: float = Field(700.0, gt=0, le=1e6, description="focal length along x, px")
    fy: float = Field(700.0, gt=0, le=1e6, description="focal length along y, px")
    cx: float = Field(
        640.0, description="principal point x, px, within the image (0 to width); unset: width / 2"
    )
    cy: float = Field(
        360.0, description="principal point y, px, within the image (0 to height); unset: height / 2"
    )
    baseline_mm: float = Field(63.0, gt=0, le=1000, description="distance between the eyes' centres, mm")

    @model_validator(mode="before")
    @classmethod
    def _principal_point_at_the_centre(cls, data: Any) -> Any:
        # a size given without a principal point puts it at that image's centre, as the defaults do
        if isinstance(data, dict):
            for size, centre in (("width", "cx"), ("height", "cy")):
                if data.get(size) is not None and data.get(centre) is None:
                    data = {**data, centre: float(data[size]) / 2}
        return data

    @model_validator(mode="after")
    def _principal_point_in_image(self) -> StereoCamera:
        for name, value, size, size_name in (
            ("cx", self.cx, self.width, "width"),
            ("cy", self.cy, self.height, "height"),
        ):
            if not 0 <= value <= size:
                raise ValueError(f"{name} = {value:g} must lie within the image, 0 to {size_name} = {size}")
        return self

    def scaled(self, width: int, height: int) -> StereoCamera:
        """The same camera seen at another image size (intrinsics scale with the pixel grid)."""
        sx, sy = width / self.width, height / self.height
        return self.model_copy(
            update={
                "width": width,
                "height": height,
                "fx": self.fx * sx,
                "fy": self.fy * sy,
                "cx": self.cx * sx,
                "cy": self.cy * sy,
            }
        )


class EyeCalibration(_Frozen):
    """Intrinsics and distortion of one raw (unrectified) eye; distortion as OpenCV (k1 k2 p1 p2 k3)."""

    fx: float = Field(gt=0)
    fy: float = Field(gt=0)
    cx: float
    cy: float
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0

    @property
    def distortion(self) -> tuple[float, float, float, float, float]:
        return (self.k1, self.k2, self.p1, self.p2, self.k3)


class StereoCalibration(_Frozen):
    """A raw stereo calibration: per-eye intrinsics and the right eye's pose in the left eye's frame.

    ``rotation_rad`` is a rotation vector (Rodrigues) and ``translation_mm`` the translation, both in
    OpenCV's ``stereoRectify`` convention (a point X in the left frame is ``R @ X + T`` in the right
    frame), so a right eye to the left eye's right has ``translation_mm[0] ≈ -baseline``.
    """

    width: int = Field(gt=0)
    height: int = Field(gt=0)
    left: EyeCalibration
    right: EyeCalibration
    rotation_rad: Vec3 = (0.0, 0.0, 0.0)
    translation_mm: Vec3 = (-63.0, 0.0, 0.0)
    source: str | None = Field(None, description="file the calibration came from, for messages")

    @model_validator(mode="after")
    def _baseline_positive(self) -> StereoCalibration:
        if self.translation_mm[0] >= 0:
            raise ValueError(
                f"translation_mm[0] = {self.translation_mm[0]} must be negative "
                "(the right eye lies to the left eye's right)"
            )
        return self

    @property
    def baseline_mm(self) -> float:
        t = self.translation_mm
        return float((t[0] ** 2 + t[1] ** 2 + t[2] ** 2) ** 0.5)


class CameraMount(_Frozen):
    """Offset from the point the arm reports to the midpoint of the stereo camera's eyes.

    ``translation_mm`` is expressed in the camera basis (h, v, n) of the reported pose;
    ``rotation_rad`` is a small rotation vector, also in (h, v, n), applied to the reported basis.
    Zero by default, as in the paper.
    """

    translation_mm: Vec3 = Field(
        (0.0, 0.0, 0.0),
        description="offset of the eyes' midpoint from the reported camera point, (h, v, n), mm",
    )
    rotation_rad: Vec3 = Field(
        (0.0, 0.0, 0.0), description="small rotation vector applied to the reported basis, (h, v, n), rad"
    )
