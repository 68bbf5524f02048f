"""The rasteriser against independent geometry: silhouettes, near-plane clipping, layer rules."""

import subprocess
import sys

import cv2
import numpy as np
from conftest import BOARD_Y, block_at, grasper_at, scene_of
from hypothesis import given, settings
from hypothesis import strategies as st

from ravencam.config import StereoCamera
from ravencam.geometry.pose import CameraPose
from ravencam.scene import Renderer, pair_truth
from ravencam.scene.raster import NEAR_MM, clip_near
from ravencam.scene.render import project_points

CAM = StereoCamera().scaled(640, 360)


@settings(max_examples=30, deadline=None, derandomize=True)
@given(
    z=st.floats(-60, 60),
    x=st.floats(250, 350),
    yaw=st.floats(-3.1, 3.1),
    side=st.floats(10, 30),
    elevation=st.floats(0.6, 1.5),
)
def test_a_lone_block_fills_its_projected_silhouette(z, x, yaw, side, elevation):
    """A convex solid's silhouette is the hull of its projected vertices: pixel centres well inside it
    are in the mask, those well outside are not (the independent check of masks and projection)."""
    blk = block_at((x, BOARD_Y, z), side=side, yaw=yaw)
    pose = CameraPose(
        np.array([120.0, BOARD_Y + 180.0 * np.tan(elevation), 0.0]),
        np.array([180.0, -180.0 * np.tan(elevation), 0.0]),
    )
    scene = scene_of([blk])
    pair = Renderer(CAM).render(scene, pose)
    verts = blk.parts()[0].vertices_mm
    for eye, px in zip((pair.left, pair.right), project_points(verts, pose, CAM)[:2]):
        hull = cv2.convexHull(px.astype(np.float32))
        ys, xs = np.mgrid[0 : CAM.height, 0 : CAM.width]
        centres = np.column_stack([xs.ravel() + 0.5, ys.ravel() + 0.5]).astype(np.float32)
        # Signed distance of every pixel centre to the hull (positive inside), on a coarse grid for speed.
        sample = np.arange(0, len(centres), 7)
        dist = np.array(
            [cv2.pointPolygonTest(hull, (float(c[0]), float(c[1])), True) for c in centres[sample]]
        )
        mask = eye.mask(1).ravel()[sample]
        assert mask[dist > 1.0].all()
        assert not mask[dist < -1.0].any()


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
