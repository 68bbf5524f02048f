"""Legacy joints recovered from the telemetry with the original firmware's inverse kinematics."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ravencam.config.arm import ArmGeometry
from ravencam.ibis import kinematics as kin
from ravencam.ibis.legacy import arduino_float
from ravencam.ibis.recover import recover_joints, telemetry_error


def printed(j: kin.Joints) -> tuple:
    """What the original prints for joints ``j``: base, camera point and sight, two decimals."""
    planar = kin.forward(j.z_in, j.top_rad, j.bottom_rad)
    r = lambda v: float(arduino_float(float(v)))  # noqa: E731
    return (
        r(j.base_rad),
        (r(planar.camera_in[0]), r(planar.camera_in[1])),
        (r(planar.sight[0]), r(planar.sight[1])),
    )


def walk(moves: str) -> kin.Joints:
    j = kin.start_joints(kin.ORIGINAL)
    for move in moves:
        j, _ = kin.step(j, move, kin.ORIGINAL)
    return j


@settings(max_examples=60, derandomize=True, deadline=None)
@given(st.text(alphabet="IOUDLR", max_size=80))
def test_any_reachable_state_is_recovered_and_prints_the_same(moves):
    truth = walk(moves)
    base, camera, sight = printed(truth)
    found = recover_joints(base, camera, sight)
    assert found is not None
    j = found.joints
    # The grid joints come back exactly; the top angle within what two decimals allow.
    assert j.bottom_rad == pytest.approx(truth.bottom_rad, abs=1e-9)
    assert j.base_rad == pytest.approx(truth.base_rad, abs=1e-9)
    assert j.top_rad == pytest.approx(truth.top_rad, abs=0.01)
    # actuator 40 with the boot quirk's z = 0 and actuator 45 (z = -0.0011 in) print alike
    assert j.actuator_pos == truth.actuator_pos or {j.actuator_pos, truth.actuator_pos} == {40, 45}
    assert (
        printed(j) == (base, camera, sight)
        or telemetry_error(j, base, camera, sight, kin.DEFAULT_GEOMETRY) <= 0.006
    )


def test_the_boot_pose_comes_back_with_the_z_quirk():
    found = recover_joints(*printed(kin.start_joints(kin.ORIGINAL)))
    assert (found.joints.z_in, found.joints.actuator_pos, found.joints.bottom_rad) == (0.0, 40, 2.97)


def test_telemetry_of_another_arm_fits_no_joints():
    other = ArmGeometry(lower_arm_in=9.5)
    base, camera, sight = printed(walk("IIIIUU"))
    assert recover_joints(base, camera, sight, other) is None
    assert recover_joints(base, (camera[0] + 0.5, camera[1]), sight) is None  # a camera point off the arm


def test_a_narrow_search_near_known_joints_agrees_with_the_full_one():
    truth = walk("IIIIIIUUULLD")
    full = recover_joints(*printed(truth))
    near = recover_joints(*printed(truth), near=full.joints)
    assert near.joints == full.joints
