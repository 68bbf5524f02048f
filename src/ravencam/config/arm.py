"""The IBIS camera arm: its geometry and limits (facts of the arm) and the driver's settings."""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

__all__ = ["ArmGeometry", "ArmSettings", "BAUD_BY_PROTOCOL"]

# The original firmware talks at 9600 baud, ours at 115200 (docs/protocol.md).
BAUD_BY_PROTOCOL = {"legacy": 9600, "framed": 115200}


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)  # every float finite


class ArmGeometry(_Frozen):
    """Link lengths, calibration, limits and step sizes of the IBIS, in the firmware's own units.

    Lengths are inches and angles radians, as the firmware computes them; ``ravencam.ibis.kinematics``
    converts to millimetres at the edge. The defaults are the original IBIS design.
    """

    lower_arm_in: float = Field(7.8125, gt=0, description="lower arm length, in")
    upper_offset_in: float = Field(1.5, gt=0, description="upper arm's perpendicular offset, in")
    upper_base_in: float = Field(9.25, gt=0, description="upper arm length at zero extension, in")
    lower_offset_rad: float = Field(0.105, description="lower-arm angle = bottom servo angle − this, rad")
    actuator_gain_in: float = Field(0.055, gt=0, description="z = gain·pos + offset, in per unit")
    actuator_offset_in: float = Field(-2.4761, description="z at pos 0, in")
    actuator_pos_of_z0: float = Field(45.02, description="pos = this + slope·z")
    actuator_pos_slope: float = Field(18.1818, gt=0, description="pos per inch of extension")
    actuator_pos_min: int = Field(40, description="smallest actuator position")
    actuator_pos_max: int = Field(145, description="largest actuator position")
    servo_min_rad: float = Field(0.17, description="smallest servo angle (10°), rad")
    servo_max_rad: float = Field(2.97, description="largest servo angle (170°), rad")
    base_ahead_rad: float = Field(
        math.pi / 2, description="base angle that looks straight ahead (+x), rad (docs/protocol.md: π/2)"
    )
    start_top_rad: float = Field(0.17, description="top servo angle at boot, rad")
    start_bottom_rad: float = Field(2.97, description="bottom servo angle at boot, rad")
    start_base_rad: float = Field(1.57, description="base servo angle at boot, rad")
    bottom_step_rad: float = Field(0.02, gt=0, description="bottom servo change per zoom/tilt step, rad")
    reach_step_in: float = Field(0.25, gt=0, description="upper-arm end change per zoom/tilt step, in")
    base_step_rad: float = Field(0.02, gt=0, description="base servo change per pan step, rad")

    @model_validator(mode="after")
    def _ranges(self) -> ArmGeometry:
        if self.actuator_pos_min >= self.actuator_pos_max:
            raise ValueError(
                f"actuator_pos_min = {self.actuator_pos_min} must be below "
                f"actuator_pos_max = {self.actuator_pos_max}"
            )
        if self.servo_min_rad >= self.servo_max_rad:
            raise ValueError(
                f"servo_min_rad = {self.servo_min_rad} must be below servo_max_rad = {self.servo_max_rad}"
            )
        return self


class ArmSettings(_Frozen):
    """How ravencam talks to the arm: the port, the protocol and the driver's safety limits."""

    port: str | None = Field(None, description="serial device path or pyserial URL (ibissim://NAME)")
    protocol: Literal["framed", "legacy"] = Field(
        "framed", description="framed: ravencam's firmware; legacy: the original IBIS firmware"
    )
    baud: int | None = Field(None, gt=0, description="baud rate; default by protocol (115200 / 9600)")
    open_timeout_s: float = Field(
        4.0,
        gt=0,
        le=60,
        description="wait after opening for the boot banner or first telemetry, s (the Uno resets)",
    )
    stale_after_s: float = Field(
        0.5, gt=0, le=5, description="an arm state older than this allows no command, s"
    )
    max_command_rate_hz: float = Field(20.0, gt=0, le=1000, description="most commands sent per second")
    ack_timeout_s: float = Field(0.2, gt=0, le=5, description="framed: wait for each acknowledgement, s")
    retries: int = Field(2, ge=0, le=10, description="framed: resends of an unacknowledged command")
    heartbeat_s: float = Field(
        0.1,
        gt=0,
        lt=0.2,
        description="framed: heartbeat period while commanding, s; below the firmware's 200 ms "
        "heartbeat timeout, after which it stops a move",
    )
    reconnect_min_s: float = Field(0.05, gt=0, le=10, description="first reconnect backoff, s")
    reconnect_max_s: float = Field(2.0, gt=0, le=60, description="longest reconnect backoff, s")
    legacy_tolerance_in: float = Field(
        0.01,
        gt=0,
        lt=0.02,
        description="legacy: largest telemetry/dead-reckoning disagreement, in (rad for the base); "
        "telemetry has two decimals, and must stay below one pan step (0.02 rad)",
    )
    geometry: ArmGeometry = ArmGeometry()

    @property
    def baud_rate(self) -> int:
        return self.baud if self.baud is not None else BAUD_BY_PROTOCOL[self.protocol]

    @model_validator(mode="after")
    def _backoff(self) -> ArmSettings:
        if self.reconnect_min_s > self.reconnect_max_s:
            raise ValueError(
                f"reconnect_min_s = {self.reconnect_min_s} must not exceed "
                f"reconnect_max_s = {self.reconnect_max_s}"
            )
        return self
