"""Settings of the temporal camera policy (what the paper, deciding each frame alone, did not have)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["PolicyConfig"]


class PolicyConfig(BaseModel):
    """Hysteresis, smoothing, dwell, rate limits, hold and lost-object recovery; each can be switched off.

    The ``paper`` preset sets ``enabled = false``: every frame's proposal is sent as it is.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)  # every float finite

    enabled: bool = Field(True, description="false: pass each frame's proposal through unchanged (the paper)")
    hysteresis: float = Field(
        0.5,
        ge=0,
        lt=1,
        description="a started move goes on until its value is back within (1 − hysteresis) of the way "
        "from the target to the entry threshold; 0: exit = entry",
    )
    smoothing_tau_s: float = Field(
        0.15, ge=0, le=10, description="time constant of the centroid/radius smoothing, s; 0: off"
    )
    min_dwell_s: float = Field(
        0.1, ge=0, le=10, description="a new move must be proposed this long before it is sent, s"
    )
    min_reversal_s: float = Field(
        2.0,
        ge=0,
        le=60,
        description="no move undoes one sent on its axis less than this ago (zoom out excepted), s",
    )
    max_command_rate_hz: float = Field(5.0, gt=0, le=1000, description="most command frames per second")
    max_moves_per_minute: int = Field(
        240, gt=0, le=60000, description="motion budget: most command frames in any 60 s"
    )
    stale_after_s: float = Field(
        0.5,
        gt=0,
        le=10,
        description="hold when the frame, or the detection behind an object that is not tracked well, is older "
        "than this, s",
    )
    track_min_quality: float = Field(
        0.5,
        ge=0,
        le=1,
        description="an object tracked with at least this quality (0…1) still counts when its detection is "
        "older than stale_after_s",
    )
    track_max_age_s: float = Field(
        2.0,
        gt=0,
        le=60,
        description="a tracked object whose detection is older than this no longer counts (tracking drifts), s",
    )
    min_objects: int = Field(1, ge=1, le=1000, description="hold when fewer objects are seen")
    edge_zoom_out: float = Field(
        0.8,
        gt=0,
        le=1,
        description="zoom out when a paired object lies beyond this fraction of the half view (centre → edge); 1: off",
    )
    far_zoom_out_steps: int = Field(
        2,
        ge=1,
        le=10,
        description="steps of a zoom out in one command frame while the object it is for lies beyond 0.9 of the "
        "half view, is cut by the image border or is out of view (a search for it); 1: one step, as every "
        "other move",
    )
    lost_after_s: float = Field(
        0.3, ge=0, le=60, description="an object missing this long near the edge counts as lost, s"
    )
    remember_s: float = Field(10.0, gt=0, le=600, description="how long a lost object is searched for, s")
    edge_fraction: float = Field(
        0.7, gt=0, le=1, description="an object last seen beyond this fraction of the half view left it"
    )
    recovery_max_moves: int = Field(
        20, ge=0, le=1000, description="most zoom-out moves spent looking for lost objects; 0: off"
    )
    expected: tuple[str, ...] = Field(
        ("left_grasper", "right_grasper"),
        description="classes that belong in view (a bimanual task's graspers); one missing is looked for "
        "by zooming out, like a lost object",
    )
