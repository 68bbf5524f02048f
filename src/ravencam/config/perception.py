"""Settings of perception in the loop: which eyes the detector runs on, the stereo matcher, the tracker."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["PerceptionSettings"]


class PerceptionSettings(BaseModel):
    """How the loop perceives: detection in one or both eyes, matching, tracking between detections."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)  # every float finite

    stereo: Literal["auto", "both", "left+match"] = Field(
        "auto",
        description="both: detect in both eyes, and find an object seen in one eye only in the other by "
        "matching; left+match: detect in the left eye only and find each object in the right eye by matching "
        "(half the detection time); auto: left+match on a CPU in real time, both on a GPU or in lockstep",
    )
    proposals: int = Field(
        100,
        ge=1,
        le=2000,
        description="RPN proposals per image kept for the model's box head in the loop; its cost scales with "
        "them, and a scene of a few objects needs far fewer than torchvision's 1000",
    )
    short_side_px: int | None = Field(
        None,
        ge=64,
        le=4096,
        description="the model works at this short side in the loop (unset: its training size); fewer pixels "
        "are faster, smaller objects are harder",
    )
    min_score: float = Field(
        0.5,
        ge=0,
        le=1,
        description="detections the model scores below this are dropped in the loop (in left+match the "
        "classes of one_look_min_score_grasper / _block have their own); lower finds more objects, more of "
        "nothing and costs time for each detection kept (docs/closed-loop.md)",
    )
    one_look_min_score_grasper: float | None = Field(
        None,
        ge=0,
        le=1,
        description="in left+match, the score below which a grasper's detection is dropped, in place of "
        "min_score (unset: min_score)",
    )
    one_look_min_score_block: float | None = Field(
        0.2,
        ge=0,
        le=1,
        description="in left+match, the score below which a block's detection is dropped, in place of "
        "min_score (unset: min_score): with both eyes detected an object needs min_score in one of two "
        "looks, so one look needs a lower threshold to find as much, and blocks score lower and more "
        "unevenly than graspers (docs/closed-loop.md)",
    )
    drop_nested: bool = Field(
        True,
        description="drop a detection whose box lies 70 % inside the box of a stronger detection of its "
        "class (a part detected beside its whole, which NMS keeps when their IoU is small)",
    )
    precision: Literal["auto", "float32", "bfloat16", "int8"] = Field(
        "auto",
        description="the number format the detector's network computes in: bfloat16 autocast is faster on a "
        "CPU with bfloat16 instructions (AVX512-BF16 or AMX), int8 (quantized from recorded activation "
        "ranges) on other x86 CPUs, both at the same detections on the test scenes; auto: in real time "
        "bfloat16 on such a CPU, int8 on other CPUs where torch quantizes; float32 in lockstep (figures "
        "alike on every machine) and on CUDA",
    )
    compile: Literal["auto", "on", "off"] = Field(
        "auto",
        description="run the detector's backbone through torch.compile (inductor, its weights frozen into "
        "the compiled code; some 10 s before a run starts, needs a C++ compiler): 1.1x faster a detection "
        "on the CPU; auto: in real time on a CPU where a C++ compiler is found",
    )
    worker: Literal["process", "thread"] = Field(
        "process",
        description="where the real-time loop's detector runs: a process of its own (it shares no "
        "interpreter lock with the loop), or a thread of the loop's process",
    )
    match_from_tracks: bool = Field(
        False,
        description="the stereo matcher searches near the disparity an object's track has before the whole "
        "range (fewer places that fit alike, but a wrong match can then hold on)",
    )
    match_min_score: float = Field(
        0.4,
        ge=-1,
        le=1,
        description="normalised cross-correlation below which a stereo match is not trusted (of the grey "
        "search, or the colour one where grey finds no single place)",
    )
    track: bool = Field(
        True, description="carry detected objects from frame to frame between detections (optical flow)"
    )
    track_min_quality: float = Field(
        0.3, ge=0, le=1, description="a tracked object whose quality (0…1) falls below this is dropped"
    )
