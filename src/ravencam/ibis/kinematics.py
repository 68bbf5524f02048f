"""The IBIS arm's kinematics, mirroring the firmware, and arm state → :class:`CameraPose`.

The arm moves in a vertical plane (``r`` forward and ``y`` up, inches, origin at the base servo
axis) that the base servo turns about the vertical axis. :func:`forward`, :func:`inverse` and
:func:`step` follow the firmware formulas exactly (issue 3; the original ``Kinematics`` and
``InverseKinematics`` libraries) and agree with ``firmware/vectors/ibis_kinematics.json`` to 1e-6;
:func:`plane_to_arm` and the ``*pose*`` functions leave the firmware's units for the arm frame of
docs/design.md, "Frames" (+x into the field, +y up, +z right, mm).

Pan convention (pinned by the closed-loop sign test, ``tests/ibis/test_sign.py``): ``φ = base − π/2``
(π/2 looks straight ahead along +x, as docs/protocol.md and the firmware have it; the start pose's
1.57 rad looks 0.0008 rad to the right); ``L`` raises the base angle and turns the view toward −z.
A planar point ``(r, y)`` lies at ``(r·cos φ, y, −r·sin φ)``, a planar sight ``(s_r, s_y)`` points
along ``(s_r·cos φ, s_y, −s_r·sin φ)``, and the camera's horizontal vector is
``h = (sin φ, 0, cos φ)``, which stays defined when the camera looks straight down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ravencam.config.arm import ArmGeometry
from ravencam.errors import ArmValueError, GeometryError
from ravencam.geometry.pose import CameraPose
from ravencam.moves import MOVES

__all__ = [
    "MM_PER_INCH",
    "COMMANDS",
    "Variant",
    "ORIGINAL",
    "RAVENCAM",
    "Joints",
    "PlanarPose",
    "forward",
    "inverse",
    "actuator_z_in",
    "actuator_pos",
    "start_joints",
    "step",
    "limits_now",
    "BASE_MIN",
    "BASE_MAX",
    "BOTTOM_MIN",
    "BOTTOM_MAX",
    "TOP_MIN",
    "TOP_MAX",
    "ACTUATOR_MIN",
    "ACTUATOR_MAX",
    "UNREACHABLE",
    "camera_pose",
    "plane_to_arm",
    "arm_pose",
    "pose_of_joints",
    "pose_of_telemetry",
]

MM_PER_INCH = 25.4
COMMANDS = MOVES  # the move alphabet of ravencam.moves
DEFAULT_GEOMETRY = ArmGeometry()


@dataclass(frozen=True)
class Variant:
    """What differs between the original firmware and ours.

    ``start_z_zero``: the original keeps z = 0 in its state at start although the actuator is sent to
    its minimum (ours starts consistent). ``centiradians``: ours holds the base and bottom angles as
    integer centiradians, so clamps happen bit for bit as on the AVR; the original adds doubles.
    Both take the upper-arm angle with plain ``atan(dy/dx)`` and truncate the actuator position.
    """

    name: str
    start_z_zero: bool
    centiradians: bool


ORIGINAL = Variant("original", start_z_zero=True, centiradians=False)
RAVENCAM = Variant("ravencam", start_z_zero=False, centiradians=True)

# Limit bits of docs/protocol.md.
BASE_MIN, BASE_MAX, BOTTOM_MIN, BOTTOM_MAX = 0x001, 0x002, 0x004, 0x008
TOP_MIN, TOP_MAX, ACTUATOR_MIN, ACTUATOR_MAX, UNREACHABLE = 0x010, 0x020, 0x040, 0x080, 0x100


@dataclass(frozen=True)
class Joints:
    """The arm's joint state: servo angles (rad), actuator command position (servo degrees 40…145) and
    the extension z (in) the kinematics uses (the original's z = 0 at start disagrees with its pos)."""

    base_rad: float
    bottom_rad: float
    top_rad: float
    actuator_pos: int
    z_in: float


@dataclass(frozen=True)
class PlanarPose:
    """Forward kinematics in the arm's vertical plane, inches; each field ``(..., 2)`` as (r, y)."""

    lower_end_in: np.ndarray
    upper_end_in: np.ndarray
    camera_in: np.ndarray
    sight: np.ndarray


def _lower_angle(bottom_rad, geometry: ArmGeometry):
    return np.asarray(bottom_rad, dtype=np.float64) - geometry.lower_offset_rad


def forward(z_in, top_rad, bottom_rad, geometry: ArmGeometry = DEFAULT_GEOMETRY) -> PlanarPose:
    """Camera point and sight vector from extension and servo angles (firmware ``kinUpdate``).

    Args broadcast: scalars or arrays of one shape ``(...)``; the results are ``(..., 2)``.
    """
    z = np.asarray(z_in, dtype=np.float64)
    top = np.asarray(top_rad, dtype=np.float64)
    lower = _lower_angle(bottom_rad, geometry)
    reach = geometry.upper_base_in + z
    lower_end = geometry.lower_arm_in * np.stack([np.cos(lower), np.sin(lower)], axis=-1)
    r_upper = np.hypot(geometry.upper_offset_in, reach)
    upper = np.pi / 2 - np.arctan(reach / geometry.upper_offset_in) + top - np.pi + lower
    upper_end = lower_end + (r_upper * np.stack([np.cos(upper), np.sin(upper)], axis=-1))
    cam = np.arctan(geometry.upper_offset_in / reach)
    sight = np.stack([np.cos(-upper + cam), -np.sin(-upper + cam)], axis=-1)
    # The firmware adds the unit sight vector itself (1 in) to the upper-arm end.
    return PlanarPose(lower_end, upper_end, upper_end + sight, sight)


def inverse(upper_end_in, bottom_rad: float, geometry: ArmGeometry = DEFAULT_GEOMETRY) -> tuple[float, float]:
    """Top servo angle (rad) and extension z (in) that put the upper-arm end at ``(r, y)`` (``invkin``).

    Plain ``atan(dy/dx)`` as both firmwares. Not clamped.

    Raises:
        GeometryError: no solution: the target is within the upper arm's offset (1.5 in) of the
            lower-arm end, or straight above or below it.
    """
    lower = float(_lower_angle(bottom_rad, geometry))
    dx = float(upper_end_in[0]) - geometry.lower_arm_in * math.cos(lower)
    dy = float(upper_end_in[1]) - geometry.lower_arm_in * math.sin(lower)
    reach_sq = dx * dx + dy * dy
    if not reach_sq > geometry.upper_offset_in**2 or dx == 0:
        raise GeometryError(
            f"upper-arm end {tuple(round(float(v), 4) for v in upper_end_in)} in is unreachable with the "
            f"bottom servo at {bottom_rad:.4f} rad"
        )
    z = math.sqrt(reach_sq - geometry.upper_offset_in**2) - geometry.upper_base_in
    upper = math.atan(dy / dx)
    top = (
        upper
        + math.pi / 2
        + math.atan((geometry.upper_base_in + z) / geometry.upper_offset_in)
        - bottom_rad
        + geometry.lower_offset_rad
    )
    return top, z


def actuator_z_in(pos, geometry: ArmGeometry = DEFAULT_GEOMETRY):
    """Extension (in) of an actuator position: z = 0.055·pos − 2.4761."""
    return geometry.actuator_gain_in * np.asarray(pos, dtype=np.float64) + geometry.actuator_offset_in


def actuator_pos(z_in: float, geometry: ArmGeometry = DEFAULT_GEOMETRY) -> float:
    """Actuator position (unclamped, not truncated) of an extension: pos = 45.02 + 18.1818·z."""
    return geometry.actuator_pos_of_z0 + geometry.actuator_pos_slope * z_in


def start_joints(variant: Variant = RAVENCAM, geometry: ArmGeometry = DEFAULT_GEOMETRY) -> Joints:
    """The state at boot: top 0.17, bottom 2.97, base 1.57 rad, actuator at its minimum."""
    pos = geometry.actuator_pos_min
    z = 0.0 if variant.start_z_zero else float(actuator_z_in(pos, geometry))
    return Joints(geometry.start_base_rad, geometry.start_bottom_rad, geometry.start_top_rad, pos, z)


def limits_now(joints: Joints, geometry: ArmGeometry = DEFAULT_GEOMETRY) -> int:
    """Limit bits of the joints that sit at a limit now (the telemetry's ``limits``)."""
    lo, hi = geometry.servo_min_rad, geometry.servo_max_rad
    eps = 1e-9  # centiradian angles are exact to ~1e-16 in doubles
    bits = 0
    bits |= BASE_MIN if joints.base_rad <= lo + eps else 0
    bits |= BASE_MAX if joints.base_rad >= hi - eps else 0
    bits |= BOTTOM_MIN if joints.bottom_rad <= lo + eps else 0
    bits |= BOTTOM_MAX if joints.bottom_rad >= hi - eps else 0
    bits |= TOP_MIN if joints.top_rad <= lo else 0
    bits |= TOP_MAX if joints.top_rad >= hi else 0
    bits |= ACTUATOR_MIN if joints.actuator_pos <= geometry.actuator_pos_min else 0
    bits |= ACTUATOR_MAX if joints.actuator_pos >= geometry.actuator_pos_max else 0
    return bits


def _step_angle(
    angle_rad: float,
    sign: int,
    step_rad: float,
    variant: Variant,
    geometry: ArmGeometry,
    bits: tuple[int, int],
) -> tuple[float, int]:
    lo, hi = geometry.servo_min_rad, geometry.servo_max_rad
    if variant.centiradians:
        crad = round(angle_rad * 100) + sign * round(step_rad * 100)
        lo_c, hi_c = round(lo * 100), round(hi * 100)
        if crad < lo_c:
            return lo_c * 0.01, bits[0]
        if crad > hi_c:
            return hi_c * 0.01, bits[1]
        return crad * 0.01, 0
    angle = angle_rad + sign * step_rad  # the original: constrain(angle ± 0.02, 0.17, 2.97)
    if angle < lo:
        return lo, bits[0]
    if angle > hi:
        return hi, bits[1]
    return angle, 0


def step(
    joints: Joints,
    command: str,
    variant: Variant = RAVENCAM,
    geometry: ArmGeometry = DEFAULT_GEOMETRY,
) -> tuple[Joints, int]:
    """One move of the firmware for command letter ``I O U D L R`` (firmware ``step``).

    Returns the new joints and the limit bits of the clamps this step made; with ``UNREACHABLE`` set
    the joints are unchanged (the inverse kinematics had no solution).

    Raises:
        ArmValueError: ``command`` is not one of ``I O U D L R``.
    """
    if not isinstance(command, str) or len(command) != 1 or command not in COMMANDS:
        raise ArmValueError(f"unknown arm command {command!r}; expected one of {' '.join(COMMANDS)}")
    if command in "LR":
        base, clamps = _step_angle(
            joints.base_rad,
            1 if command == "L" else -1,
            geometry.base_step_rad,
            variant,
            geometry,
            (BASE_MIN, BASE_MAX),
        )
        return replace(joints, base_rad=base), clamps
    # I/O/U/D: the bottom servo steps, the upper-arm end moves 0.25 in along r (zoom) or y (tilt), and
    # the inverse kinematics sets the top servo and the actuator.
    sign, dr, dy = {"I": (-1, 1, 0), "O": (1, -1, 0), "U": (1, 0, 1), "D": (-1, 0, -1)}[command]
    upper_end = forward(joints.z_in, joints.top_rad, joints.bottom_rad, geometry).upper_end_in
    bottom, clamps = _step_angle(
        joints.bottom_rad, sign, geometry.bottom_step_rad, variant, geometry, (BOTTOM_MIN, BOTTOM_MAX)
    )
    target = (upper_end[0] + dr * geometry.reach_step_in, upper_end[1] + dy * geometry.reach_step_in)
    try:
        top, z = inverse(target, bottom, geometry)
    except GeometryError:
        return joints, UNREACHABLE
    if top < geometry.servo_min_rad:
        top, clamps = geometry.servo_min_rad, clamps | TOP_MIN
    elif top > geometry.servo_max_rad:
        top, clamps = geometry.servo_max_rad, clamps | TOP_MAX
    pos_raw = actuator_pos(z, geometry)
    # int truncation, as the original's `int zoomPos = …` assignment.
    if pos_raw < geometry.actuator_pos_min:
        pos, clamps = geometry.actuator_pos_min, clamps | ACTUATOR_MIN
    elif pos_raw >= geometry.actuator_pos_max + 1:
        pos, clamps = geometry.actuator_pos_max, clamps | ACTUATOR_MAX
    else:
        pos = math.trunc(pos_raw)
    new = Joints(joints.base_rad, bottom, top, pos, float(actuator_z_in(pos, geometry)))
    return new, clamps


def plane_to_arm(
    base_rad: float, camera_in, sight, geometry: ArmGeometry = DEFAULT_GEOMETRY
) -> tuple[np.ndarray, np.ndarray]:
    """Planar camera point ``(r, y)`` in and sight ``(r, y)`` → arm-frame camera point ``(3,)`` mm and
    sight ``(3,)``, turned by ``φ = base − π/2`` about +y (firmware ``arm_pose``)."""
    phi = float(base_rad) - geometry.base_ahead_rad
    c, s = math.cos(phi), math.sin(phi)
    r, y = float(camera_in[0]), float(camera_in[1])
    sr, sy = float(sight[0]), float(sight[1])
    return MM_PER_INCH * np.array([r * c, y, -r * s]), np.array([sr * c, sy, -sr * s])


def arm_pose(joints: Joints, geometry: ArmGeometry = DEFAULT_GEOMETRY) -> tuple[np.ndarray, np.ndarray]:
    """Camera point ``(3,)`` mm and sight ``(3,)`` in the arm frame of a joint state."""
    planar = forward(joints.z_in, joints.top_rad, joints.bottom_rad, geometry)
    return plane_to_arm(joints.base_rad, planar.camera_in, planar.sight, geometry)


def camera_pose(
    base_rad: float,
    camera_in,
    sight,
    geometry: ArmGeometry = DEFAULT_GEOMETRY,
) -> CameraPose:
    """The camera's pose in the arm frame (mm) from the base angle and the planar camera point and sight.

    ``camera_in`` is the planar camera point ``(r, y)`` in inches and ``sight`` the planar sight vector
    ``(r, y)``, as the original firmware reports them. ``h = (sin φ, 0, cos φ)`` comes from the base
    angle, so the pose stays defined when the camera looks straight down.
    """
    position_mm, optical_axis = plane_to_arm(base_rad, camera_in, sight, geometry)
    phi = float(base_rad) - geometry.base_ahead_rad
    return CameraPose(position_mm, optical_axis, np.array([math.sin(phi), 0.0, math.cos(phi)]))


def pose_of_joints(joints: Joints, geometry: ArmGeometry = DEFAULT_GEOMETRY) -> CameraPose:
    """The camera's pose in the arm frame (mm) of a joint state."""
    planar = forward(joints.z_in, joints.top_rad, joints.bottom_rad, geometry)
    return camera_pose(joints.base_rad, planar.camera_in, planar.sight, geometry)


def pose_of_telemetry(
    base_rad: float, camera_mm, sight, geometry: ArmGeometry = DEFAULT_GEOMETRY
) -> CameraPose:
    """The camera's pose from framed telemetry (camera point mm and sight already in the arm frame)."""
    phi = float(base_rad) - geometry.base_ahead_rad
    return CameraPose(
        np.asarray(camera_mm, dtype=np.float64),
        np.asarray(sight, dtype=np.float64),
        np.array([math.sin(phi), 0.0, math.cos(phi)]),
    )
