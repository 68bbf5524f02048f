"""The rasteriser against independent geometry: silhouettes, near-plane clipping, layer rules."""

import subprocess
import sys

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scene_helpers import BOARD_Y, grasper_at, scene_of

from ravencam.config import StereoCamera
from ravencam.geometry.pose import CameraPose
from ravencam.scene import Block, Material, Renderer, pair_truth
from ravencam.scene.raster import NEAR_MM, clip_near
from ravencam.scene.render import project_points

CAM = StereoCamera().scaled(640, 360)


@settings(max_examples=20, deadline=None, derandomize=True)
@given(
    z=st.floats(-60, 60),
    x=st.floats(250, 350),
    yaw=st.floats(-3.1, 3.1),
    side=st.floats(10, 30),
    elevation=st.floats(0.6, 1.5),
    hole=st.sampled_from([0.0, 0.45]),
)
def test_a_lone_block_fills_its_projected_silhouette(z, x, yaw, side, elevation, hole):
    """A convex solid's silhouette is the hull of its projected vertices, and a block with a hole is
    three convex strips: pixel centres well inside a strip's hull are in the mask, those well outside
    every hull are not (the independent check of masks and projection)."""
    blk = Block.resting(
        "red_block", np.array([x, BOARD_Y, z]), yaw, side, 9.0, Material((0.8, 0.1, 0.1)), hole
    )
    pose = CameraPose(
        np.array([120.0, BOARD_Y + 180.0 * np.tan(elevation), 0.0]),
        np.array([180.0, -180.0 * np.tan(elevation), 0.0]),
    )
    pair = Renderer(CAM).render(scene_of([blk]), pose)
    ys, xs = np.mgrid[0 : CAM.height, 0 : CAM.width]
    centres = np.column_stack([xs.ravel() + 0.5, ys.ravel() + 0.5])
    for k, eye in enumerate((pair.left, pair.right)):
        depth = np.full(len(centres), -np.inf)  # how far inside the union of hulls, px (< 0: outside)
        for part in blk.parts():
            depth = np.maximum(depth, _inside_by(project_points(part.vertices_mm, pose, CAM)[k], centres))
        mask = eye.mask(1).ravel()
        assert mask[depth > 1.0].all()
        assert not mask[depth < -1.0].any()


def _inside_by(points_px: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """For each query ``(Q, 2)``, the least distance to the hull's edge lines, positive inside: the exact
    distance to the border inside, a lower bound on the distance outside."""
    hull = cv2.convexHull(points_px.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    a, b = hull, np.roll(hull, -1, axis=0)
    edge = b - a
    inward = np.column_stack([-edge[:, 1], edge[:, 0]]) / np.linalg.norm(edge, axis=1, keepdims=True)
    if (hull.mean(axis=0) - a[0]) @ inward[0] < 0:  # the hull's winding decides the side
        inward = -inward
    return np.min(np.einsum("qkd,kd->qk", queries[:, None, :] - a[None], inward), axis=1)


def test_clip_near_keeps_the_part_in_front():
    square = np.array([[-1.0, 0, -5], [1.0, 0, -5], [1.0, 0, 5], [-1.0, 0, 5]])
    clipped = clip_near(square, NEAR_MM)
    assert clipped[:, 2].min() == NEAR_MM and clipped[:, 2].max() == 5
    assert len(clip_near(square - [0, 0, 20], NEAR_MM)) == 0


def test_a_shaft_passing_behind_the_camera_is_clipped_not_folded():
    pose = CameraPose(np.array([200.0, BOARD_Y + 150.0, 0.0]), np.array([1.0, -1.0, 0.0]))
    # The shaft runs from in front of the camera back over and behind it.
    g = grasper_at((300.0, BOARD_Y + 20.0, 0.0), axis=(1.0, -0.9, 0.05))
    scene = scene_of(graspers=[g])
    pair = Renderer(CAM).render(scene, pose)
    depth = pose.to_camera(np.vstack([part.vertices_mm for part, _ in g.parts()]))[:, 2]
    assert depth.min() < 0 < depth.max()  # the shaft really crosses the eye's plane
    truth = pair_truth(scene, pair).objects[0]
    for eye in (pair.left, pair.right):
        mask = eye.mask(1)
        assert mask.any()
        assert np.all(1.0 / eye.inv_depth[mask] >= NEAR_MM - 1e-3)
        n_parts, _ = cv2.connectedComponents(mask.astype(np.uint8))
        assert n_parts == 2  # one component (plus background): nothing wrapped around
    assert truth.left.truncated and truth.right.truncated


def test_the_scene_layer_imports_only_what_design_allows():
    allowed = {"ravencam.scene", "ravencam.geometry", "ravencam.config", "ravencam.errors"}
    code = (
        "import sys, ravencam.scene, ravencam.scene.dataset, ravencam.scene.preview\n"
        "heavy = ('torch', 'torchvision', 'serial', 'pycocotools')\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in heavy)\n"
        "ours = sorted({'.'.join(m.split('.')[:2]) for m in sys.modules if m.startswith('ravencam.')})\n"
        "assert not bad, bad\n"
        f"assert set(ours) <= {allowed!r}, ours\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stdout + result.stderr
