import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support.cameras import SMALL

from ravencam.config import Settings
from ravencam.geometry import CameraPose
from ravencam.ibis import kinematics as kin
from ravencam.pipeline import analyze_frame
from ravencam.scene import truth_detections
from ravencam.sources.world import Rigid, SimWorld, anchor_joints, objects_in_view

axes = st.tuples(*[st.floats(-1, 1)] * 3).filter(
    lambda n: np.linalg.norm(n) > 0.3 and abs(n[1]) / np.linalg.norm(n) < 0.9
)


@settings(max_examples=60, derandomize=True)
@given(n1=axes, n2=axes, c1=st.tuples(*[st.floats(-300, 300)] * 3), c2=st.tuples(*[st.floats(-300, 300)] * 3))
def test_rigid_maps_compose_and_invert(n1, n2, c1, c2):
    a, b = (
        Rigid.of_pose(CameraPose(np.array(c1), np.array(n1))),
        Rigid.of_pose(CameraPose(np.array(c2), np.array(n2))),
    )
    pts = np.random.default_rng(0).normal(size=(5, 3)) * 100
    np.testing.assert_allclose((a @ a.inverse()).points(pts), pts, atol=1e-9)
    np.testing.assert_allclose((a @ b).points(pts), a.points(b.points(pts)), atol=1e-9)
    assert np.linalg.det(a.rotation) == pytest.approx(-1)  # columns (h, v, n): left-handed


def test_the_anchor_pose_sees_the_scene_as_composed_and_truth_is_in_the_arm_frame():
    world = SimWorld.scenario("displaced", seed=3, frames=5, camera=SMALL)
    pose = world.scene_pose(world.anchor_arm)
    h, v, n = pose.basis
    assert np.allclose(pose.position_mm, world.scene_pose(world.anchor_arm).position_mm)
    render, truth = world.render(0, world.anchor_arm)
    assert all(objects_in_view(truth, margin=0.05))  # the scenario picked a scene fully in view there
    # Triangulating a perfect detector's reference points in the arm frame gives the arm-frame truth.
    analysis = analyze_frame(truth_detections(truth), world.anchor_arm, Settings(camera=SMALL))
    found = {p.label: analysis.triangulation.points_arm[k] for k, p in enumerate(analysis.pairing.pairs)}
    for obj in truth.objects:
        if obj.label in found and obj.label.endswith("grasper"):
            assert np.linalg.norm(found[obj.label] - obj.reference_mm) < 1e-6


def test_the_displaced_start_is_off_and_moving_the_arm_changes_the_view():
    world = SimWorld.scenario("displaced", seed=3, frames=5, camera=SMALL)
    start = kin.pose_of_joints(anchor_joints(world.start))
    a, _ = world.render(0, world.anchor_arm)
    b, _ = world.render(0, start)
    assert np.abs(a.left.image.astype(int) - b.left.image.astype(int)).mean() > 5


def test_an_offset_that_clamps_is_refused_with_the_limit_named():
    with pytest.raises(ValueError, match=r"step 0 \('O'\) of 'O' clamps at bottom_max"):
        anchor_joints("O")  # the boot pose already sits at the bottom servo's limit


def test_unknown_scenario():
    with pytest.raises(
        ValueError, match="unknown scenario 'juggling'; known: displaced, transfer, leaving, one_grasper"
    ):
        SimWorld.scenario("juggling", camera=SMALL)


def test_truth_detections_give_points_only_inside_the_image():
    world = SimWorld.scenario("displaced", seed=3, frames=5, camera=SMALL)
    _, truth = world.render(0, kin.pose_of_joints(anchor_joints(world.start)))
    dets = truth_detections(truth)
    for d in dets.left + dets.right:
        assert d.score == 1.0
        if d.point is not None:
            assert 0 <= d.point[0] <= SMALL.width and 0 <= d.point[1] <= SMALL.height
