"""The renderer against the camera model: projection, depth, occlusion, masks, flags, determinism."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scene_helpers import BOARD_Y, block_at, grasper_at, looking_down, scene_of

from ravencam.config import StereoCamera
from ravencam.geometry.pose import CameraPose
from ravencam.scene import Renderer, pair_truth, project_points, random_scene
from ravencam.scene.model import UP
from ravencam.scene.randomise import board_point_at_pixel

CAM = StereoCamera()


def triangulate(pose: CameraPose, cam: StereoCamera, left_px, right_px) -> np.ndarray:
    """docs/design.md's triangulation (paper eqs. 1–4 with a principal point), written out independently."""
    (lx, ly), (rx, ry) = left_px, right_px
    disparity = lx - rx
    d = cam.fx * cam.baseline_mm / disparity  # eq. 1
    d_h = cam.baseline_mm * (0.5 + (rx - cam.cx) / disparity)  # eq. 2
    d_v = d * (cam.cy - 0.5 * (ly + ry)) / cam.fy  # eq. 3
    h, v, n = pose.basis
    return pose.position_mm + d * n + d_h * h + d_v * v  # eq. 4


def test_true_pixel_centres_triangulate_to_the_true_centre_at_250_mm():
    pose = looking_down(250.0 + 4.5)  # the block's centre (4.5 mm above the board) at 250 mm
    scene = scene_of([block_at((300.0, BOARD_Y, 10.0), height=9.0)])
    pair = Renderer(CAM).render(scene, pose)
    obj = pair_truth(scene, pair).objects[0]
    assert obj.left.in_view and obj.right.in_view
    depth = pose.to_camera(obj.reference_mm[None])[0, 2]
    assert depth == pytest.approx(250.0)
    assert (
        np.linalg.norm(triangulate(pose, CAM, obj.left.centre_px, obj.right.centre_px) - obj.reference_mm)
        < 0.5
    )


@settings(max_examples=25, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000))
def test_every_random_object_triangulates_back_to_its_centre(seed):
    scene, pose = random_scene(seed=seed)
    left, right, depth = project_points(
        np.array([o.tip_mm if hasattr(o, "tip_mm") else o.centre_mm for o in scene.instances]), pose, CAM
    )
    for i in range(len(depth)):
        truth_mm = (
            scene.instances[i].tip_mm
            if hasattr(scene.instances[i], "tip_mm")
            else scene.instances[i].centre_mm
        )
        assert np.linalg.norm(triangulate(pose, CAM, left[i], right[i]) - truth_mm) < 1e-6 * max(
            1.0, depth[i]
        )


def test_rendered_depth_is_the_geometry_of_the_block_top():
    """The depth buffer under the projected centre of the top face is that face's true depth."""
    pose = looking_down(200.0)
    blk = block_at((300.0, BOARD_Y, -5.0), height=9.0)
    scene = scene_of([blk])
    pair = Renderer(CAM).render(scene, pose)
    top = blk.centre_mm + 4.5 * UP
    for eye, px in zip((pair.left, pair.right), project_points(top[None], pose, CAM)[:2]):
        x, y = int(px[0, 0]), int(px[0, 1])  # continuous coordinates: pixel index = floor
        assert eye.instance_map[y, x] == 1
        assert 1.0 / eye.inv_depth[y, x] == pytest.approx(200.0 - 9.0, rel=1e-4)
    # The board around it lies at the full distance.
    assert 1.0 / pair.left.inv_depth[5, 5] == pytest.approx(
        pose.to_camera(np.array([[0, BOARD_Y, 0]]))[0, 2] / 1.0, rel=0.2
    )


def _alone(scene, keep: int):
    """The scene with only instance ``keep`` (1-based) left."""
    from dataclasses import replace

    n_g = len(scene.graspers)
    graspers = tuple(g for i, g in enumerate(scene.graspers, start=1) if i == keep)
    blocks = tuple(b for i, b in enumerate(scene.blocks, start=n_g + 1) if i == keep)
    return replace(scene, graspers=graspers, blocks=blocks, pegs=(), bars=())


@pytest.mark.parametrize("seed", [1, 4, 11])
def test_masks_are_exactly_the_visible_pixels(seed, small_camera):
    scene, pose = random_scene(seed=seed)
    renderer = Renderer(small_camera)
    pair = renderer.render(scene, pose)
    truth = pair_truth(scene, pair)
    for obj in truth.objects:
        solo_scene = _alone(scene, obj.instance_id)
        solo = renderer.render(solo_scene, pose)
        solo_id = 1  # alone, the instance is the first of its scene
        for name in ("left", "right"):
            eye, alone = getattr(pair, name), getattr(solo, name)
            mask, alone_mask = eye.mask(obj.instance_id), alone.mask(solo_id)
            assert not (mask & ~alone_mask).any(), "a mask pixel the instance does not cover"
            hidden = alone_mask & ~mask
            # Every pixel of the instance not in its mask has something nearer in front of it.
            assert (eye.inv_depth[hidden] > alone.inv_depth[hidden]).all()
            seen = obj.eye(name)
            assert seen.visible_px == int(mask.sum())
            assert seen.unoccluded_px == int(alone_mask.sum())


def test_a_block_behind_another_loses_exactly_the_hidden_part():
    pose = CameraPose(np.array([200.0, BOARD_Y + 120.0, 0.0]), np.array([1.0, -0.9, 0.0]))
    front = block_at((300.0, BOARD_Y, 0.0), side=20.0, height=11.0, yaw=0.0)
    back = block_at((318.0, BOARD_Y, 4.0), label="green_block", side=20.0, height=11.0, yaw=0.5)
    renderer = Renderer(CAM)
    pair = renderer.render(scene_of([front, back]), pose)
    t = pair_truth(scene_of([front, back]), pair)
    f, b = t.objects
    assert f.left.visible_fraction == pytest.approx(1.0)
    assert 0.05 < b.left.visible_fraction < 0.95
    alone = renderer.render(scene_of([back]), pose)
    hidden = alone.left.mask(1) & ~pair.left.mask(2)
    # The hidden part of the back block is where the front block is seen.
    assert hidden.any() and (pair.left.instance_map[hidden] == 1).all()


def _block_seen_at(pose, cam, u_mid_px, v_px, **kw):
    """A block whose centre the midpoint camera sees at ``(u_mid, v)`` px."""
    height = kw.get("height", 9.0)
    centre = board_point_at_pixel(
        pose, cam.fx, cam.fy, cam.cx, cam.cy, u_mid_px, v_px, BOARD_Y + 0.5 * height
    )
    return block_at(centre - 0.5 * height * UP, **kw)


def test_out_of_view_truncated_and_one_eye_only_objects_are_flagged():
    pose = looking_down(150.0)
    cam = CAM
    disparity = cam.fx * cam.baseline_mm / (150.0 - 4.5)
    far = block_at((300.0, BOARD_Y, 2000.0), label="green_block")
    edge = _block_seen_at(pose, cam, cam.cx, 0.0, yaw=0.0)  # straddles the top border in both eyes
    one_eye = _block_seen_at(pose, cam, -80.0 + 0.5 * disparity, cam.cy)  # right eye: centre at x = -80
    scene = scene_of([far, edge, one_eye])
    t = pair_truth(scene, Renderer(cam).render(scene, pose))
    far_t, edge_t, one_t = t.objects
    for eye in (far_t.left, far_t.right):
        assert not eye.in_view and eye.box is None and eye.visible_px == 0 and eye.visible_fraction == 0.0
        assert not eye.truncated
    for eye in (edge_t.left, edge_t.right):
        assert eye.truncated and eye.in_view and eye.box[1] == 0.0
        assert eye.visible_fraction == 1.0  # cut by the border, not hidden
    assert one_t.right.centre_px[0] == pytest.approx(-80.0)
    assert one_t.left.in_view and not one_t.left.truncated
    assert not one_t.right.in_view and not one_t.right.truncated


def test_grasper_tips_lie_in_the_jaws(small_camera):
    cam = CAM
    pose = looking_down(180.0)
    for opening in (0.0, 0.7):
        g = grasper_at((300.0, BOARD_Y + 20.0, 10.0), opening=opening, roll=0.4)
        scene = scene_of(graspers=[g])
        pair = Renderer(cam).render(scene, pose)
        obj = pair_truth(scene, pair).objects[0]
        for name in ("left", "right"):
            seen = obj.eye(name)
            assert seen.in_view and seen.truncated  # the shaft leaves the image
            tip = np.array(seen.tip_px)
            ys, xs = np.nonzero(getattr(pair, name).mask(1))
            pts = np.column_stack([xs + 0.5, ys + 0.5])
            near = pts[np.linalg.norm(pts - tip, axis=1) < 60]  # the jaws' pixels
            import cv2

            hull = cv2.convexHull(near.astype(np.float32))
            assert cv2.pointPolygonTest(hull, (float(tip[0]), float(tip[1])), True) >= -1.0
            if opening == 0.0:  # closed: the tip is on the jaws themselves
                assert np.min(np.linalg.norm(pts - tip, axis=1)) <= 1.5


def test_rendering_is_deterministic_for_a_seed(small_camera):
    renderer = Renderer(small_camera)
    a = renderer.render(*random_scene(seed=5), noise_seed=3)
    b = Renderer(small_camera).render(*random_scene(seed=5), noise_seed=3)
    c = renderer.render(*random_scene(seed=6), noise_seed=3)
    assert np.array_equal(a.left.image, b.left.image) and np.array_equal(a.right.image, b.right.image)
    assert np.array_equal(a.left.instance_map, b.left.instance_map)
    assert not np.array_equal(a.left.image, c.left.image)


def test_faces_are_shaded_apart_and_edges_antialiased():
    pose = CameraPose(np.array([200.0, BOARD_Y + 120.0, 30.0]), np.array([1.0, -0.9, -0.2]))
    blk = block_at((300.0, BOARD_Y, 0.0), side=24.0, height=12.0, yaw=0.4)
    scene = scene_of([blk])
    renderer = Renderer(CAM)
    pair = renderer.render(scene, pose)
    ids = pair.left.instance_map
    img = pair.left.image.astype(int)
    # Faces: the block's visible pixels take several clearly different colours.
    colours = {tuple(c) for c in img[ids == 1][::7]}
    distinct = {tuple(np.array(c) // 24) for c in colours}
    assert len(distinct) >= 2
    # Edges: pixels on the block's outline are blends, absent from the aliased rendering.
    hard = Renderer(CAM, antialias=False).render(scene, pose).left.image.astype(int)
    edge = ids[:, 1:] != ids[:, :-1]
    ys, xs = np.nonzero(edge)
    assert np.mean(np.abs(img[ys, xs] - hard[ys, xs]).sum(axis=1) > 0) > 0.5


def test_truth_refuses_a_render_without_coverage(small_camera):
    from ravencam.errors import SceneError

    scene, pose = random_scene(seed=2)
    pair = Renderer(small_camera).render(scene, pose, want_coverage=False)
    assert pair.left.unoccluded is None
    with pytest.raises(SceneError, match="pair_truth needs a render made with want_coverage=True"):
        pair_truth(scene, pair)


def test_above_the_horizon_there_is_no_floor(small_camera):
    pose = CameraPose(np.array([100.0, BOARD_Y + 60.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    scene = scene_of([])
    pair = Renderer(small_camera).render(scene, pose)
    inv = pair.left.inv_depth
    assert (inv[: small_camera.height // 2 - 1] == 0).all()  # the horizon is the middle row
    assert (inv[small_camera.height // 2 + 1 :] > 0).all()
    drape = pair.left.image[0, 0].astype(int)
    assert np.abs(pair.left.image[: small_camera.height // 2 - 1].astype(int) - drape).max() <= 12


def test_sensor_noise_has_the_scene_sigma_frame_after_frame_and_after_a_change(small_camera):
    from dataclasses import replace

    from ravencam.scene import Imaging

    renderer = Renderer(small_camera)
    pose = looking_down(250.0)
    quiet = renderer.render(scene_of([]), pose).left.image.astype(int)  # the floor alone, grey 180
    for sigma in (2.0, 6.0, 2.0):
        imaging = Imaging(exposure=1.0, vignetting=0.0, blur_sigma_px=0.0, noise_sigma=sigma)
        scene = replace(scene_of([]), imaging=imaging)
        # a new sigma's first pair mixes the noise in float, the pairs after it add the rounded noise
        images = [renderer.render(scene, pose, noise_seed=seed).left.image for seed in (1, 1, 2)]
        first, again, _ = (im.astype(int) for im in images)
        assert np.abs(first - again).max() <= 1 and np.mean(first != again) < 1e-3  # ties round apart
        for image in images:
            noise = image.astype(int) - quiet
            assert abs(noise.mean()) < 0.05 * sigma
            # whole-pixel rounding of σ·N(0, 1) has variance σ² + 1/12
            assert abs(noise.std() - np.sqrt(sigma**2 + 1 / 12)) < 0.04 * sigma, (sigma, noise.std())


def test_a_part_casts_its_shadow_on_the_floor_away_from_the_light():
    from dataclasses import replace

    from ravencam.scene.model import Lighting

    light = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)  # from arm +x, 45° up
    blk = block_at((300.0, BOARD_Y, 0.0), side=20.0, height=15.0)
    lit = replace(
        scene_of([blk]), lighting=Lighting(direction=light, shadow_strength=0.5, shadow_blur_mm=0.5)
    )
    unlit = replace(lit, lighting=replace(lit.lighting, shadow_strength=0.0))
    pose = looking_down(250.0)
    a, b = (Renderer(CAM).render(s, pose).left for s in (lit, unlit))
    floor = a.instance_map == 0
    darker = floor & (a.image.astype(int).sum(axis=2) < b.image.astype(int).sum(axis=2) - 30)
    assert darker.sum() > 200  # a shadow some 15 mm long beside a 20 mm block
    # on the side away from the light: from the block's base toward arm −x, in the left image
    ys, xs = np.nonzero(darker)
    pts = project_points(np.array([[300.0, BOARD_Y, 0.0], [290.0, BOARD_Y, 0.0]]), pose, CAM)[0]
    away = pts[1] - pts[0]
    centre = np.array([xs.mean(), ys.mean()])
    assert (centre - pts[0]) @ away > 0
