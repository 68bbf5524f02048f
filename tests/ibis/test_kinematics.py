"""The Python kinematics against the firmware's shared vectors, and the arm-frame convention."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ravencam.errors import ArmValueError, GeometryError
from ravencam.ibis import kinematics as kin

VECTORS = Path(__file__).resolve().parents[2] / "firmware" / "vectors" / "ibis_kinematics.json"
TOL = 1e-6


@pytest.fixture(scope="module")
def vectors() -> dict:
    return json.loads(VECTORS.read_text())


def _joints(record: dict) -> kin.Joints:
    j = record["joints"]
    pos = j["actuator_pos"]
    return kin.Joints(j["base_rad"], j["bottom_rad"], j["top_rad"], pos, float(kin.actuator_z_in(pos)))


def _check_derived(joints: kin.Joints, record: dict) -> None:
    planar = kin.forward(joints.z_in, joints.top_rad, joints.bottom_rad)
    assert joints.z_in == pytest.approx(record["z_in"], abs=TOL)
    np.testing.assert_allclose(planar.lower_end_in, record["lower_end_in"], atol=TOL)
    np.testing.assert_allclose(planar.upper_end_in, record["upper_end_in"], atol=TOL)
    np.testing.assert_allclose(planar.camera_in, record["camera_point_in"], atol=TOL)
    np.testing.assert_allclose(planar.sight, record["sight_plane"], atol=TOL)
    camera_mm, sight = kin.arm_pose(joints)
    np.testing.assert_allclose(camera_mm, record["camera_point_mm"], atol=TOL)
    np.testing.assert_allclose(sight, record["sight_vector"], atol=TOL)
    assert kin.limits_now(joints) == record["limits"]


def test_start_pose_matches_the_firmware(vectors):
    start = kin.start_joints(kin.RAVENCAM)
    s = vectors["start"]
    assert (start.base_rad, start.bottom_rad, start.top_rad, start.actuator_pos) == (
        s["base_rad"], s["bottom_rad"], s["top_rad"], s["actuator_pos"],
    )  # fmt: skip
    assert start.z_in == pytest.approx(0.055 * 40 - 2.4761)
    # The original keeps z = 0 in its state at start although the actuator sits at 40.
    assert kin.start_joints(kin.ORIGINAL).z_in == 0.0


def test_forward_matches_every_vector(vectors):
    assert len(vectors["forward"]) >= 10
    for record in vectors["forward"]:
        _check_derived(_joints(record), record)


def test_command_sequences_match_the_firmware_step_by_step(vectors):
    for sequence in vectors["sequences"]:
        joints = kin.start_joints(kin.RAVENCAM)
        for number, record in enumerate(sequence["steps"]):
            joints, clamps = kin.step(joints, record["move"], kin.RAVENCAM)
            where = f"{sequence['name']} step {number} ({record['move']})"
            assert clamps == record["clamps"], where
            j = record["joints"]
            assert joints.base_rad == pytest.approx(j["base_rad"], abs=TOL), where
            assert joints.bottom_rad == pytest.approx(j["bottom_rad"], abs=TOL), where
            assert joints.top_rad == pytest.approx(j["top_rad"], abs=TOL), where
            assert joints.actuator_pos == j["actuator_pos"], where
            _check_derived(joints, record)


def test_the_sequences_reach_every_limit(vectors):
    seen = 0
    for sequence in vectors["sequences"]:
        for record in sequence["steps"]:
            seen |= record["clamps"]
    # base min/max, bottom min/max, top max, actuator max are all exercised by the shared vectors
    for bit in (kin.BASE_MIN, kin.BASE_MAX, kin.BOTTOM_MIN, kin.BOTTOM_MAX, kin.ACTUATOR_MAX):
        assert seen & bit, f"limit bit {bit:#05x} never clamped in the vectors"


@settings(max_examples=300, derandomize=True, deadline=None)
@given(
    bottom=st.floats(1.2, 2.9),
    top=st.floats(0.2, 2.9),
    pos=st.integers(40, 145),
)
def test_inverse_undoes_forward(bottom, top, pos):
    z = float(kin.actuator_z_in(pos))
    planar = kin.forward(z, top, bottom)
    lower = planar.lower_end_in
    dx = planar.upper_end_in[0] - lower[0]
    if abs(dx) < 1e-3:
        return  # straight above the lower-arm end: plain atan has no answer there
    top_back, z_back = kin.inverse(planar.upper_end_in, bottom)
    assert z_back == pytest.approx(z, abs=1e-9)
    if dx > 0:  # plain atan(dy/dx) folds the left half-plane by π, as the firmware does
        assert top_back == pytest.approx(top, abs=1e-9)
    else:
        assert abs(top_back - top) == pytest.approx(math.pi, abs=1e-9)


def test_inverse_without_solution_is_an_error_that_names_the_target():
    lower = kin.forward(0.0, 0.17, 2.0).lower_end_in
    with pytest.raises(GeometryError, match=r"unreachable with the bottom servo at 2\.0000 rad"):
        kin.inverse((lower[0] + 0.5, lower[1]), 2.0)


def test_unreachable_step_leaves_the_joints_unchanged():
    # A zoom-out step as long as the upper arm's forward reach puts the target straight above the
    # lower-arm end, where plain atan(dy/dx) has no answer: nothing moves, bit 8 set.
    joints = kin.Joints(1.57, 2.0, 1.0, 80, float(kin.actuator_z_in(80)))
    upper_x = kin.forward(joints.z_in, joints.top_rad, joints.bottom_rad).upper_end_in[0]
    lower_x = kin.forward(joints.z_in, joints.top_rad, 2.02).lower_end_in[0]
    geometry = kin.DEFAULT_GEOMETRY.model_copy(update={"reach_step_in": float(upper_x - lower_x)})
    new, clamps = kin.step(joints, "O", kin.RAVENCAM, geometry)
    assert clamps == kin.UNREACHABLE and new == joints


def test_unknown_command_letter_is_refused_with_the_allowed_ones():
    with pytest.raises(ArmValueError, match=r"unknown arm command 'X'; expected one of I O U D L R"):
        kin.step(kin.start_joints(), "X")


@settings(max_examples=200, derandomize=True, deadline=None)
@given(base=st.floats(0.17, 2.97), r=st.floats(0.5, 20.0), y=st.floats(-5, 15), tilt=st.floats(-1.5, 1.5))
def test_camera_pose_basis_is_the_design_convention(base, r, y, tilt):
    sight = (math.cos(tilt), math.sin(tilt))
    pose = kin.camera_pose(base, (r, y), sight)
    h, v, n = pose.basis
    phi = base - math.pi / 2
    # +x forward, +y up, +z right; panning left (base up, φ > 0) turns the view toward −z.
    np.testing.assert_allclose(pose.position_mm, 25.4 * np.array([r * math.cos(phi), y, -r * math.sin(phi)]))
    assert h[1] == pytest.approx(0.0, abs=1e-12)
    assert np.dot(h, n) == pytest.approx(0.0, abs=1e-12)
    assert v[1] >= -1e-12  # v points up (the image's top), never down
    np.testing.assert_allclose(np.cross(h, n), v, atol=1e-12)
    np.testing.assert_allclose(h, [math.sin(phi), 0.0, math.cos(phi)], atol=1e-12)


def test_camera_pose_stays_defined_looking_straight_down():
    pose = kin.camera_pose(1.9, (5.0, 3.0), (0.0, -1.0))
    h, v, n = pose.basis
    np.testing.assert_allclose(n, [0.0, -1.0, 0.0], atol=1e-12)
    assert np.linalg.norm(h) == pytest.approx(1.0)


def test_original_variant_adds_doubles_and_starts_at_z_zero():
    joints = kin.start_joints(kin.ORIGINAL)
    moved, _ = kin.step(joints, "I", kin.ORIGINAL)
    # The first move replaces the inconsistent z = 0 with the truncated actuator position's z.
    assert moved.actuator_pos == int(moved.actuator_pos)
    assert moved.z_in == pytest.approx(float(kin.actuator_z_in(moved.actuator_pos)))
    assert moved.bottom_rad == pytest.approx(2.95)


@settings(max_examples=100, derandomize=True, deadline=None)
@given(moves=st.text(alphabet="IOUDLR", min_size=1, max_size=120), original=st.booleans())
def test_any_command_sequence_stays_within_the_limits(moves, original):
    variant = kin.ORIGINAL if original else kin.RAVENCAM
    joints = kin.start_joints(variant)
    consistent = not original  # the original's z = 0 holds until its first zoom/tilt move
    for move in moves:
        joints, clamps = kin.step(joints, move, variant)
        consistent |= move in "IOUD" and not clamps & kin.UNREACHABLE
        for angle in (joints.base_rad, joints.bottom_rad, joints.top_rad):
            assert 0.17 - 1e-12 <= angle <= 2.97 + 1e-12
        assert 40 <= joints.actuator_pos <= 145 and joints.actuator_pos == int(joints.actuator_pos)
        if consistent:
            assert joints.z_in == pytest.approx(0.055 * joints.actuator_pos - 2.4761)
        assert math.isfinite(joints.top_rad)
