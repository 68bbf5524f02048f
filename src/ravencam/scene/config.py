"""What the scene randomiser draws from: ranges and probabilities, loadable from TOML."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError

from ravencam.config import StereoCamera
from ravencam.errors import ConfigError

__all__ = ["SceneConfig", "load_scene_config"]


def _ordered(value: tuple[float, float]) -> tuple[float, float]:
    if value[0] > value[1]:
        raise ValueError(f"range {list(value)} must be [low, high] with low ≤ high")
    return value


Range = Annotated[tuple[float, float], AfterValidator(_ordered)]
IntRange = Annotated[tuple[int, int], AfterValidator(_ordered)]
Vec3 = tuple[float, float, float]


class SceneConfig(BaseModel):
    """Ranges of a random dry-lab scene. Every ``(low, high)`` range is drawn uniformly.

    The defaults give the issue's scenes: a board 120–350 mm from the camera, 1–6 blocks, two
    graspers entering from the image's sides, a robot-frame bar in some scenes, sensor effects.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    camera: StereoCamera = StereoCamera()
    image_format: Literal["jpg", "png"] = Field("jpg", description="file format of written images")
    board_centre_mm: Vec3 = Field((300.0, -150.0, 0.0), description="board centre in the arm frame")
    board_size_mm: tuple[float, float] = (320.0, 240.0)
    distance_mm: Range = Field((120.0, 350.0), description="camera to the viewed board point, along n")
    elevation_deg: Range = Field((35.0, 75.0), description="optical axis below the horizontal")
    azimuth_deg: Range = Field((-20.0, 20.0), description="optical axis about +y, from arm +x")
    roll_deg: Range = Field((0.0, 0.0), description="image horizontal turned about the optical axis")
    target_spread_mm: float = Field(30.0, ge=0, description="viewed point's spread around the board centre")
    blocks: IntRange = Field((1, 6), description="number of blocks")
    block_side_mm: Range = (14.0, 20.0)
    block_height_mm: Range = (7.0, 11.0)
    block_hole_fraction: Range = Field(
        (0.35, 0.5), description="peg hole width over the block's side (0: none)"
    )
    peg_rows: IntRange = (2, 4)
    peg_cols: IntRange = (3, 6)
    peg_spacing_mm: Range = (24.0, 36.0)
    p_block_on_peg: float = Field(0.45, ge=0, le=1)
    p_block_held: float = Field(0.3, ge=0, le=1, description="chance each grasper holds a block")
    p_jaws_open: float = Field(0.5, ge=0, le=1)
    p_bar: float = Field(0.5, ge=0, le=1, description="chance of a robot-frame bar in view")
    view_margin: float = Field(
        0.08, ge=0, le=0.5, description="objects placed up to this fraction outside the image"
    )
    stains: IntRange = (0, 6)
    glares: IntRange = (0, 3)
    exposure: Range = (0.75, 1.25)
    white_balance: float = Field(0.08, ge=0, le=0.5, description="per-channel gain spread")
    noise_sigma: Range = Field((0.5, 5.0), description="sensor noise, grey levels")
    blur_sigma_px: Range = (0.0, 1.2)
    vignetting: Range = (0.05, 0.35)
    shadow_strength: Range = (0.2, 0.5)


def load_scene_config(path: str | Path) -> SceneConfig:
    """A :class:`SceneConfig` from a TOML file whose top-level keys are its fields.

    Raises:
        ConfigError: the file is missing or unreadable, is not TOML, or has unknown or invalid keys
            (named, with the file).
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise ConfigError(f"cannot read scene config {path}: {err.strerror or err}") from err
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"scene config {path} is not valid TOML: {err}") from err
    try:
        return SceneConfig.model_validate(data)
    except ValidationError as err:
        problems = []
        for e in err.errors():
            key = ".".join(str(p) for p in e["loc"])
            if e["type"] == "extra_forbidden":
                problems.append(f"unknown key {key!r}")
            else:
                problems.append(f"{key}: {e['msg']} (got {e.get('input')!r})")
        known = ", ".join(SceneConfig.model_fields)
        raise ConfigError(f"scene config {path}: {'; '.join(problems)}; known keys: {known}") from err
