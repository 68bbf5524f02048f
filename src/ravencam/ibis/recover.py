"""The joints of an original-firmware arm, recovered from its legacy telemetry. Pure, no I/O.

The original firmware reports no joints, only the base angle, the planar camera point and the sight
vector, each printed with two decimals. The joints follow from them with the original's own inverse
kinematics (:func:`ravencam.ibis.kinematics.inverse`) and its quirks:

- the bottom servo only ever moves in 0.02 rad steps from its boot angle (2.97 rad) and is clamped to
  0.17…2.97 rad, so it is one of 141 values; the base likewise (0.02 rad steps from 1.57 rad);
- the upper-arm end is the camera point less the unit sight vector (the firmware adds one to the other);
- the actuator position is an ``int`` (the original truncates), and the state's extension is that
  position's z, except at boot, where the original keeps ``z = 0`` while the actuator sits at 40;
- the top servo angle is what ``invkin`` gave, a real number: it is fitted so that the forward
  kinematics print the telemetry's values.

:func:`recover_joints` returns the joints that reproduce the telemetry within the printing's rounding,
or ``None`` when no joint state of the original firmware does (telemetry and kinematics disagree).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ravencam.config.arm import ArmGeometry
from ravencam.errors import GeometryError
from ravencam.ibis import kinematics as kin

__all__ = ["Recovery", "recover_joints", "telemetry_error"]

_ROUNDING = 0.005 + 1e-6  # two printed decimals, rounded half up
_FIT_SLACK = 0.001  # the sampled top angle's own error (0.0001 rad steps), in
_TOP_WINDOW_RAD = 0.03  # the fitted top angle lies this close to the inverse kinematics' answer
_TOP_SAMPLES = 601
_Z_MATCH_IN = 0.03  # extensions this close to the inverse kinematics' z are tried


@dataclass(frozen=True)
class Recovery:
    """Recovered joints and the largest disagreement (in, and rad for the base) with the telemetry."""

    joints: kin.Joints
    error: float


def telemetry_error(joints: kin.Joints, base_rad: float, camera_in, sight, geometry: ArmGeometry) -> float:
    """Largest difference between what ``joints`` would print and the telemetry (in; rad for the base)."""
    planar = kin.forward(joints.z_in, joints.top_rad, joints.bottom_rad, geometry)
    return max(
        abs(joints.base_rad - base_rad),
        float(np.max(np.abs(planar.camera_in - np.asarray(camera_in)))),
        float(np.max(np.abs(planar.sight - np.asarray(sight)))),
    )


def _grid_angle(value_rad: float, start_rad: float, step_rad: float, geometry: ArmGeometry) -> float:
    """The servo angle of the 0.02 rad grid through ``start_rad`` nearest ``value_rad`` (clamped)."""
    k = round((value_rad - start_rad) / step_rad)
    return min(max(start_rad + k * step_rad, geometry.servo_min_rad), geometry.servo_max_rad)


def recover_joints(
    base_rad: float,
    camera_in,
    sight,
    geometry: ArmGeometry = kin.DEFAULT_GEOMETRY,
    *,
    near: kin.Joints | None = None,
) -> Recovery | None:
    """The original firmware's joints that print this telemetry, or ``None`` when none does.

    Args:
        base_rad: the telemetry's base angle.
        camera_in: the planar camera point ``(r, y)``, in.
        sight: the planar sight vector ``(r, y)``.
        near: search only the bottom angle of these joints and actuator positions next to theirs
            (a resynchronisation of known joints: 1/141 of the work).

    Among joints that fit equally, the boot quirk (z = 0 at actuator 40) wins over actuator 45, whose
    z of −0.0011 in prints the same.
    """
    base = _grid_angle(base_rad, geometry.start_base_rad, geometry.base_step_rad, geometry)
    upper_end = (float(camera_in[0]) - float(sight[0]), float(camera_in[1]) - float(sight[1]))
    if near is not None:
        bottoms = [near.bottom_rad]
        positions = range(max(geometry.actuator_pos_min, near.actuator_pos - 2),
                          min(geometry.actuator_pos_max, near.actuator_pos + 2) + 1)  # fmt: skip
    else:
        n = round((geometry.start_bottom_rad - geometry.servo_min_rad) / geometry.bottom_step_rad)
        bottoms = [geometry.start_bottom_rad - k * geometry.bottom_step_rad for k in range(n + 1)]
        positions = range(geometry.actuator_pos_min, geometry.actuator_pos_max + 1)
    extensions = [(geometry.actuator_pos_min, 0.0)] if geometry.actuator_pos_min in positions else []
    extensions += [(pos, float(kin.actuator_z_in(pos, geometry))) for pos in positions]
    target = np.array([camera_in[0], camera_in[1], sight[0], sight[1]], dtype=np.float64)
    best: tuple[float, int, kin.Joints] | None = None
    for bottom in bottoms:
        try:
            top0, z0 = kin.inverse(upper_end, bottom, geometry)
        except GeometryError:
            continue
        for rank, (pos, z) in enumerate(extensions):
            if abs(z - z0) > _Z_MATCH_IN:
                continue
            tops = top0 + np.linspace(-_TOP_WINDOW_RAD, _TOP_WINDOW_RAD, _TOP_SAMPLES)
            tops = tops[(tops >= geometry.servo_min_rad) & (tops <= geometry.servo_max_rad)]
            if tops.size == 0:
                continue
            planar = kin.forward(z, tops, bottom, geometry)
            printed = np.concatenate([planar.camera_in, planar.sight], axis=-1)
            errors = np.max(np.abs(printed - target), axis=-1)
            # The middle of the run of top angles that fit best: the least biased estimate.
            fits = np.flatnonzero(errors <= max(float(errors.min()), _ROUNDING))
            i = int(fits[len(fits) // 2]) if errors.min() <= _ROUNDING else int(np.argmin(errors))
            error = float(errors[i])
            key = (round(error, 4), 0 if rank == 0 and z == 0.0 else 1)
            if best is None or key < (round(best[0], 4), best[1]):
                best = (error, key[1], kin.Joints(base, bottom, float(tops[i]), pos, z))
    if best is None:
        return None
    joints = best[2]
    error = max(best[0], abs(base - base_rad))
    if error > _ROUNDING + _FIT_SLACK or not math.isfinite(error):
        return None
    return Recovery(joints, error)
