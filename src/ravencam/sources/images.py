"""Image files in and out: the one reader of stereo images (``propose``, ``pairs:DIR``, the survey) and
the one writer of annotated pictures.

:func:`read_image` gives ``(H, W, 3)`` uint8 RGB (grayscale expanded, alpha dropped, 16 bit scaled) or one
sentence naming the file; :func:`check_pair_colour` warns about a grey pair or a pair with one grey and
one colour eye (the shipped model was trained on colour and finds far fewer objects in grey).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ravencam.config.limits import InputLimits, check_frame_size
from ravencam.errors import InputError, OutputError
from ravencam.outputs import open_output, show_path

__all__ = [
    "read_image",
    "image_size",
    "to_rgb",
    "is_grey",
    "check_pair_colour",
    "write_image",
    "IMAGE_SUFFIXES",
]

IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp"})


def image_size(path: str | Path) -> tuple[int, int] | None:
    """``(width, height)`` px of an image file from its header, nothing decoded; None where the header
    cannot tell (the decoder then has the last word)."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as img:
            return int(img.width), int(img.height)
    except (OSError, UnidentifiedImageError, ValueError, Image.DecompressionBombError):
        return None


def read_image(
    path: str | Path,
    error: type[Exception] = InputError,
    what: str = "image",
    limits: InputLimits | None = None,
) -> np.ndarray:
    """The image file ``path`` as ``(H, W, 3)`` uint8 RGB.

    With ``limits`` (the settings' ``limits``), an image larger than ``limits.max_frame_megapixels`` is
    refused from its header, before it is decoded (an 8000×8000 pair took 44 s and 8.3 GB to reach
    perception).

    Raises:
        ``error`` (InputError by default): the file is missing, empty or not an image, or of a pixel type
            other than 8 or 16 bit; one sentence naming ``path``.
        InputError: the image is larger than ``limits`` allow.
    """
    path = Path(path)
    if not path.is_file():
        raise error(f"{path}: {what} file not found")
    if limits is not None and (size := image_size(path)) is not None:
        check_frame_size(*size, limits, what=str(path))
    try:
        data = np.fromfile(str(path), dtype=np.uint8)
    except OSError as err:
        raise error(f"{path}: cannot read the {what} ({err.strerror or err})") from err
    if not data.size:
        raise error(f"{path}: not a readable {what}: the file is empty")
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    if image is None or image.size == 0:
        raise error(
            f"{path}: cannot read the {what}: not a PNG, JPEG, TIFF, BMP or WebP file OpenCV can decode"
        )
    if limits is not None:
        check_frame_size(image.shape[1], image.shape[0], limits, what=str(path))
    return to_rgb(image, str(path), error)


def to_rgb(image: np.ndarray, what: str = "image", error: type[Exception] = InputError) -> np.ndarray:
    """An OpenCV image (BGR, BGRA, grayscale; 8 or 16 bit) as ``(H, W, 3)`` uint8 RGB."""
    if not isinstance(image, np.ndarray) or image.size == 0 or image.ndim not in (2, 3):
        raise error(f"{what}: expected a non-empty (H, W) or (H, W, C) image array")
    if image.dtype == np.uint16:
        image = (image // 257).astype(np.uint8)
    elif image.dtype != np.uint8:
        raise error(f"{what}: unsupported pixel type {image.dtype} (8- or 16-bit images)")
    if image.ndim == 2 or image.shape[2] == 1:
        return cv2.cvtColor(image.reshape(image.shape[:2]), cv2.COLOR_GRAY2RGB)
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2RGB)
    if image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    raise error(f"{what}: {image.shape[2]} channels; expected 1, 3 or 4")


def is_grey(rgb: np.ndarray) -> bool:
    """All three channels equal (a grayscale image, however it was stored); checked on a sparse grid."""
    sample = rgb[::7, ::7]
    return bool(
        np.array_equal(sample[..., 0], sample[..., 1]) and np.array_equal(sample[..., 1], sample[..., 2])
    )


def check_pair_colour(left_rgb: np.ndarray, right_rgb: np.ndarray, left: str, right: str) -> str | None:
    """A warning for a grey, or a mixed grey and colour, pair (the shipped model was trained on colour and
    finds far fewer objects in grey); None for a colour pair."""
    grey = is_grey(left_rgb), is_grey(right_rgb)
    if grey[0] != grey[1]:
        g, c = (left, right) if grey[0] else (right, left)
        return (
            f"warning: {g} is grayscale but {c} is in colour: a stereo pair comes from one camera in one "
            "mode, and the model, trained on colour, finds far fewer objects in grey"
        )
    if grey[0]:
        return (
            f"warning: {left} and {right} are grayscale: the model was trained on colour and finds far "
            "fewer objects in grey images"
        )
    return None


def write_image(
    path: str | Path, image_bgr: np.ndarray, *, what: str = "image", overwrite: bool = False
) -> Path:
    """Write ``image_bgr`` to ``path`` (its suffix picks the format); never through a link, never over an
    existing file unless ``overwrite``.

    Raises:
        OutputError: the path is refused (see :func:`ravencam.outputs.output_path`), its suffix is no image
            format, or writing failed; one sentence naming ``path``.
    """
    path = Path(path)
    if path.suffix.lower() not in IMAGE_SUFFIXES:
        raise OutputError(
            f"cannot write the {what} {show_path(path)}: {path.suffix or 'no suffix'} is not an image format; "
            "name it .png or .jpg"
        )
    ok, data = cv2.imencode(path.suffix.lower(), image_bgr)
    if not ok:
        raise OutputError(
            f"cannot write the {what} {show_path(path)}: OpenCV cannot encode {path.suffix} images"
        )
    with open_output(path, "wb", what=what, overwrite=overwrite) as out:
        out.write(data.tobytes())
    return path
