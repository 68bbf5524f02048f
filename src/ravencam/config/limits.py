"""Limits on what comes in: the largest frame accepted, checked before any work is done on it.

An 8000×8000 pair took 44 s and 8.3 GB before anything refused it; :func:`check_frame_size` is the one
check, pure and cheap, that every place where images enter calls with the frame's size.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from ravencam.errors import InputError

__all__ = ["InputLimits", "FRAME_LIMIT_KEY", "check_frame_size"]

FRAME_LIMIT_KEY = "limits.max_frame_megapixels"


class InputLimits(BaseModel):
    """Largest inputs accepted; beyond them an input is refused in one sentence naming the setting."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    max_frame_megapixels: float = Field(
        20.0,
        gt=0,
        le=200,
        description="largest image accepted (one eye, or a side-by-side frame as it arrives), megapixels; "
        "a ZED 2K side-by-side frame is 5.5",
    )


def check_frame_size(
    width: int, height: int, limits: InputLimits | float = InputLimits(), *, what: str = "frame"
) -> None:
    """Refuse a ``width`` × ``height`` px image larger than ``limits.max_frame_megapixels``.

    Args:
        width, height: the image's size, px (from its header or array shape, before decoding when possible).
        limits: the settings' ``limits`` section, or the limit in megapixels itself.
        what: the image, for the message (``"left.png"``, ``"frame 12 of cam.mp4"``).

    Raises:
        InputError: one sentence with the size, the limit and the setting that raises it; also for a
            size that is not positive.
    """
    limit_mp = limits.max_frame_megapixels if isinstance(limits, InputLimits) else float(limits)
    if width <= 0 or height <= 0:
        raise InputError(f"{what}: the image is {width}×{height} px, an empty image")
    megapixels = width * height / 1e6
    if megapixels > limit_mp:
        raise InputError(
            f"{what}: the image is {width}×{height} px ({megapixels:.1f} MP), more than "
            f"{FRAME_LIMIT_KEY} = {limit_mp:g} allows; scale it down or raise the setting"
        )
