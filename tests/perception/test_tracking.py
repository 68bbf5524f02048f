"""The tracker: textured patches moved by known shifts in both eyes, identities through a crossing."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ravencam.config import Settings
from ravencam.geometry.detections import Detection, StereoDetections
from ravencam.perception.detector import encode_mask
from ravencam.perception.tracking import (
    Tracker,
    box_iou,
    camera_motion,
    camera_shift_px,
    flow_points,
    image_shift_px,
)

W, H = 640, 360


def texture(seed: int, h: int, w: int, sigma: float = 1.5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), sigma)
    t = (t - t.mean()) / t.std()
    return np.clip(128 + 45 * t, 0, 255).astype(np.float32)


BACKGROUND = texture(0, H, W, 3.0)
PATCHES = {1: texture(1, 60, 60), 2: texture(2, 60, 60)}


def render(objects: dict[int, tuple[float, float]], disparity_px: float = 0.0) -> np.ndarray:
    """``(H, W, 3)`` uint8: the background with each patch id at its top-left ``(x, y)`` px (sub-pixel,
    by an affine warp), drawn in id order (higher ids in front), every object shifted by ``−disparity``."""
    img = BACKGROUND.copy()
    for pid in sorted(objects):
        x, y = objects[pid]
        m = np.float32([[1, 0, x - disparity_px], [0, 1, y]])
        patch = cv2.warpAffine(PATCHES[pid], m, (W, H), flags=cv2.INTER_LINEAR)
        alpha = cv2.warpAffine(np.ones((60, 60), np.float32), m, (W, H), flags=cv2.INTER_LINEAR)
        img = alpha * patch + (1 - alpha) * img
    g = np.clip(img, 0, 255).astype(np.uint8)
    return np.repeat(g[..., None], 3, axis=2)


def pair(objects, disparity_px=60.0):
    return render(objects), render(objects, disparity_px)


def detections(objects, labels, disparity_px=60.0) -> StereoDetections:
    left, right = [], []
    for pid, (x, y) in objects.items():
        for eye, d in ((left, 0.0), (right, disparity_px)):
            box = (x - d, y, x - d + 60, y + 60)
            eye.append(Detection(labels[pid], 0.9, box, (x - d + 30, y + 30)))
    return StereoDetections(tuple(left), tuple(right))


def test_flow_points_follow_a_known_shift():
    a, b = render({1: (100.0, 100.0)}), render({1: (103.4, 98.7)})
    pts = np.array([[115, 115], [130, 140], [145, 120]], np.float32)
    new, ok = flow_points(cv2.cvtColor(a, cv2.COLOR_RGB2GRAY), cv2.cvtColor(b, cv2.COLOR_RGB2GRAY), pts)
    assert ok.all()
    np.testing.assert_allclose(new - pts, [[3.4, -1.3]] * 3, atol=0.15)


@pytest.mark.parametrize("shift", [(2.5, 0.0), (-3.0, 1.75), (0.4, -4.2)])
def test_a_patch_moved_by_known_shifts_is_followed_in_both_eyes(shift):
    labels = {1: "red_block"}
    tracker = Tracker(Settings())
    pos = np.array([200.0, 150.0])
    out = tracker.update(*pair({1: tuple(pos)}), 0.0, detections({1: tuple(pos)}, labels))
    assert len(out.left) == 1 and out.left[0].age_s == 0.0
    for k in range(1, 9):
        pos = pos + shift
        out = tracker.update(*pair({1: tuple(pos)}), 0.1 * k)
        (left,), (right,) = out.left, out.right
        np.testing.assert_allclose(left.point, pos + 30, atol=0.5)
        np.testing.assert_allclose(right.point, pos + 30 - [60.0, 0.0], atol=0.5)
        np.testing.assert_allclose(left.box, [*pos, *(pos + 60)], atol=0.5)
        assert left.age_s == pytest.approx(0.1 * k) and 0.5 < left.quality <= 1.0
    assert tracker.tracks[0].track_id == 1


def test_a_detection_of_an_older_frame_is_carried_to_the_newest():
    labels = {1: "red_block"}
    tracker = Tracker(Settings())
    old = (200.0, 150.0)
    old_pair = pair({1: old})
    tracker.update(*old_pair, 0.0)  # nothing detected yet
    now = (212.0, 146.0)
    out = tracker.update(*pair({1: now}), 0.4, detections({1: old}, labels), detected_s=0.0)
    (left,) = out.left
    np.testing.assert_allclose(left.point, np.add(now, 30), atol=0.5)
    assert left.age_s == pytest.approx(0.4)


def test_a_track_whose_points_are_lost_is_dropped():
    labels = {1: "red_block"}
    tracker = Tracker(Settings())
    tracker.update(*pair({1: (200.0, 150.0)}), 0.0, detections({1: (200.0, 150.0)}, labels))
    out = tracker.update(*pair({}), 0.1)  # the patch is gone: its points find nothing to follow
    assert out.left == () and tracker.tracks == []


def test_identities_are_kept_through_a_crossing():
    """Two blocks of one class cross (one passes partly in front of the other); detections come every
    third frame; each keeps its track id, and each id stays on its own patch."""
    labels = {1: "red_block", 2: "red_block"}
    tracker = Tracker(Settings())
    ids_at_start = None
    for k in range(25):
        a = (150.0 + 12.0 * k, 140.0)  # moves right
        b = (438.0 - 12.0 * k, 176.0)  # moves left, in front; it hides 40 % of the other around k = 12
        objs = {1: a, 2: b}
        dets = detections(objs, labels) if k % 3 == 0 else None
        tracker.update(*pair(objs), 0.1 * k, dets)
        by_id = {t.track_id: np.asarray(t.left.box[:2]) for t in tracker.tracks}
        if ids_at_start is None:
            # the track whose box is at patch 1 and the one at patch 2
            ids_at_start = {
                pid: min(by_id, key=lambda i, p=p: np.linalg.norm(by_id[i] - p)) for pid, p in objs.items()
            }
            assert len(set(ids_at_start.values())) == 2
        if dets is not None:  # right after a detection: each id sits on its own patch
            for pid, p in objs.items():
                assert np.linalg.norm(by_id[ids_at_start[pid]] - p) < 6.0, (k, pid)
    assert sorted(t.track_id for t in tracker.tracks) == sorted(ids_at_start.values())


def test_association_is_per_class():
    """A left and a right grasper pass each other between two detections (their tracks meet): the
    detection after the crossing goes to the track of its class, whichever lies nearer."""
    labels = {1: "left_grasper", 2: "right_grasper"}
    tracker = Tracker(Settings())
    first = None
    for k in range(13):
        objs = {1: (200.0 + 10.0 * k, 120.0), 2: (320.0 - 10.0 * k, 190.0)}
        tracker.update(*pair(objs), 0.1 * k, detections(objs, labels) if k in (0, 12) else None)
        first = first or {t.label: t.track_id for t in tracker.tracks}
    assert {t.label: t.track_id for t in tracker.tracks} == first
    by_label = {t.label: t.left.box[0] for t in tracker.tracks}
    assert by_label == pytest.approx({"left_grasper": 320.0, "right_grasper": 200.0}, abs=1.0)


def test_box_iou():
    iou = box_iou([[0, 0, 10, 10]], [[0, 0, 10, 10], [5, 0, 15, 10], [20, 20, 30, 30]])
    np.testing.assert_allclose(iou, [[1.0, 1 / 3, 0.0]])


def test_a_dropped_track_gets_its_id_back_when_detected_again_soon():
    """An object hidden for a moment (its points lost, the track dropped) and detected again near where
    it was lost keeps its id; one detected again after ``lost_s`` is a new object."""
    labels = {1: "red_block"}
    tracker = Tracker(Settings(), lost_s=2.0)
    tracker.update(*pair({1: (200.0, 150.0)}), 0.0, detections({1: (200.0, 150.0)}, labels))
    (first,) = [t.track_id for t in tracker.tracks]
    assert tracker.update(*pair({}), 0.1).left == ()  # hidden: dropped
    tracker.update(*pair({1: (204.0, 150.0)}), 0.5, detections({1: (204.0, 150.0)}, labels))
    assert [t.track_id for t in tracker.tracks] == [first]
    tracker.update(*pair({}), 0.6)
    tracker.update(*pair({}), 3.0)
    tracker.update(*pair({1: (204.0, 150.0)}), 3.1, detections({1: (204.0, 150.0)}, labels))
    assert [t.track_id for t in tracker.tracks] != [first] and len(tracker.tracks) == 1


def test_a_track_that_two_detections_in_a_row_do_not_find_is_dropped():
    """The patch is still there to follow, but the detector no longer reports it (a false detection
    once, or an object it now sees as something else): one miss is forgiven, the second drops it."""
    labels = {1: "red_block"}
    tracker = Tracker(Settings())
    objs = {1: (200.0, 150.0)}
    tracker.update(*pair(objs), 0.0, detections(objs, labels))
    tracker.update(*pair(objs), 0.1, StereoDetections((), ()))
    assert len(tracker.tracks) == 1 and tracker.tracks[0].misses == 1
    tracker.update(*pair(objs), 0.2, detections(objs, labels))  # found again: forgiven
    assert tracker.tracks[0].misses == 0
    tracker.update(*pair(objs), 0.3, StereoDetections((), ()))
    tracker.update(*pair(objs), 0.4, StereoDetections((), ()))
    assert tracker.tracks == []


def test_points_lost_once_cost_quality_for_a_moment_not_for_the_tracks_life():
    """Half the patch goes flat in one frame (a grasper's jaw turning away): the quality drops to about
    the share of points that frame kept, then climbs back while the rest is followed; a track losing
    most of its points in one frame falls at once."""
    labels = {1: "red_block"}
    tracker = Tracker(Settings())
    objs = {1: (200.0, 150.0)}
    tracker.update(*pair(objs), 0.0, detections(objs, labels))

    def half_flat(img):
        img = img.copy()
        img[150:210, 230:260] = 128  # the right half of the patch in the left eye
        img[150:210, 170:200] = 128  # and in the right eye (disparity 60)
        return img

    left, right = (half_flat(e) for e in pair(objs))
    q1 = tracker.update(left, right, 0.1).left[0].quality
    assert 0.3 <= q1 < 0.8
    qualities = [tracker.update(left, right, 0.1 * k).left[0].quality for k in range(2, 9)]
    assert all(b >= a for a, b in zip(qualities, qualities[1:])) and qualities[-1] > 0.95
    # the patch gone but for a sliver: the few points left say little, and the track is dropped
    left[150:210, 200:228] = 128
    right[150:210, 140:168] = 128
    assert tracker.update(left, right, 0.9).left == ()


def shifted(img: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """The whole view moved by ``(dx, dy)`` px, as a step of the camera's tilt or pan moves it."""
    m = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(
        img, m, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
    )


@settings(max_examples=25, deadline=None)
@given(dx=st.floats(-60, 60), dy=st.floats(-60, 60))
def test_image_shift_recovers_a_shift_of_the_whole_view(dx, dy):
    a = cv2.cvtColor(render({1: (200.0, 150.0)}), cv2.COLOR_RGB2GRAY)
    shift, response = image_shift_px(a, shifted(a, dx, dy))
    assert response > 0.2
    # measured at 1/4 size: within a pixel and a half, a start from which Lucas–Kanade refines
    np.testing.assert_allclose(shift, [dx, dy], atol=1.5)


def test_a_still_camera_has_no_camera_shift():
    a, b = (cv2.cvtColor(render({1: (200.0, 150.0 + y)}), cv2.COLOR_RGB2GRAY) for y in (0.0, 6.0))
    assert not camera_shift_px(a, b).any()  # the patch moved, the view did not


def zoomed(img: np.ndarray, scale: float, dx: float = 0.0, dy: float = 0.0) -> np.ndarray:
    """The whole view zoomed by ``scale`` about the image centre, then moved by ``(dx, dy)`` px."""
    m = zoom_matrix(img, scale, dx, dy)
    return cv2.warpAffine(
        img, m, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
    )


def zoom_matrix(img, scale, dx=0.0, dy=0.0):
    cx, cy = img.shape[1] / 2, img.shape[0] / 2
    return np.float32([[scale, 0, (1 - scale) * cx + dx], [0, scale, (1 - scale) * cy + dy]])


WIDE = texture(5, 720, 1280, 1.0).astype(np.uint8)  # a view of the camera's size


@settings(max_examples=25, deadline=None)
@given(
    scale=st.one_of(st.floats(0.92, 0.95), st.floats(1.05, 1.08)),  # inside the ±10 % searched
    dx=st.floats(-30, 30),
    dy=st.floats(-30, 30),
)
def test_camera_motion_recovers_a_zoom_and_shift_that_no_shift_explains(scale, dx, dy):
    moved = zoomed(WIDE, scale, dx, dy)
    assert image_shift_px(WIDE, moved)[1] < 0.5  # the shift alone: a weak peak
    motion = camera_motion(WIDE, moved)
    grid = np.array([[x, y] for x in (80.0, 640.0, 1200.0) for y in (60.0, 360.0, 660.0)])
    m = zoom_matrix(WIDE, scale, dx, dy)
    true = grid @ m[:, :2].T + m[:, 2] - grid
    # measured at 1/4 size on scales 1 % apart: within 8 px at the corners (1.5 % is 8 px there), a start
    # that Lucas–Kanade's two guided pyramid levels refine
    assert abs(motion.scale - scale) <= 0.015
    np.testing.assert_allclose(motion.at(grid), true, atol=8.0)


def test_a_view_that_a_shift_explains_has_no_zoom():
    still = camera_motion(WIDE, WIDE)
    assert still.scale == 1.0 and not still.shift_px.any()
    tilt = camera_motion(WIDE, shifted(WIDE, 0.0, 45.0))  # one tilt step
    assert tilt.scale == 1.0 and np.allclose(tilt.shift_px, [0.0, 45.0], atol=1.5)


def test_tracks_follow_a_zoom_of_the_camera():
    objects = {1: (60.0, 150.0), 2: (520.0, 250.0)}  # near the sides, where a zoom moves them most
    labels = {1: "left_grasper", 2: "right_grasper"}
    tracker = Tracker(Settings())
    left, right = pair(objects)
    tracker.update(left, right, 0.0, detections(objects, labels), detected_s=0.0)
    m = zoom_matrix(left, 0.96)
    out = tracker.update(zoomed(left, 0.96), zoomed(right, 0.96), 0.07)
    assert len(out.left) == 2
    for det, (x, y) in zip(out.left, objects.values()):
        centre = m[:, :2] @ [x + 30, y + 30] + m[:, 2]  # where the zoom took the patch's centre
        np.testing.assert_allclose(np.add(det.box[:2], det.box[2:]) / 2, centre, atol=1.5)


@pytest.mark.parametrize("with_camera_shift", [True, False])
def test_tracks_follow_a_jump_of_the_camera(with_camera_shift):
    objects = {1: (200.0, 150.0), 2: (400.0, 120.0)}
    labels = {1: "left_grasper", 2: "right_grasper"}
    tracker = Tracker(Settings(), camera_motion=with_camera_shift)
    left, right = pair(objects)
    tracker.update(left, right, 0.0, detections(objects, labels), detected_s=0.0)
    jump = (0.0, 55.0)  # one tilt step
    out = tracker.update(shifted(left, *jump), shifted(right, *jump), 0.07)
    if not with_camera_shift:
        assert len(out.left) < 2  # Lucas–Kanade alone loses them
        return
    assert len(out.left) == 2
    for det, (x, y) in zip(out.left, objects.values()):
        np.testing.assert_allclose(det.box[:2], (x + jump[0], y + jump[1]), atol=1.0)
    # the jump is the camera's, not the objects': the next, still frame does not carry them on
    out = tracker.update(shifted(left, *jump), shifted(right, *jump), 0.14)
    for det, (x, y) in zip(out.left, objects.values()):
        np.testing.assert_allclose(det.box[:2], (x + jump[0], y + jump[1]), atol=1.0)


def test_points_carried_off_the_image_do_not_count_against_quality():
    labels = {1: "red_block"}
    tracker = Tracker(Settings())
    start = {1: (562.0, 150.0)}
    tracker.update(*pair(start), 0.0, detections(start, labels), detected_s=0.0)
    qualities = []
    for k, x in enumerate((570.0, 578.0, 586.0, 594.0, 602.0), start=1):  # 8 px a frame, off the border
        out = tracker.update(*pair({1: (x, 150.0)}), 0.1 * k)
        qualities.append(out.left[0].quality)
    # the last frames lose the points beyond x = 640 (a third of the patch); they left the view, so the
    # track is trusted as before, not brought down as if the object were hidden
    assert len(out.left) == 1 and min(qualities) > 0.85, qualities
    np.testing.assert_allclose(out.left[0].box[0], 602.0, atol=1.0)


def _left_only(*boxes, label="red_block") -> StereoDetections:
    return StereoDetections(tuple(Detection(label, 0.9, b) for b in boxes), ())


def test_an_object_cut_by_the_border_seen_by_one_eye_is_tracked_in_that_eye_between_detections():
    """A block coming in over the left border: its box is cut there (no pair: its centre is no physical
    point) and the right eye, a baseline away, does not see it. It becomes a one-eye track, listed after
    the paired ones in the left eye only, carried by the flow (the side on the border stays there), and
    dropped when two detections in a row do not find it."""
    tracker = Tracker(Settings())
    x = -20.0
    out = tracker.update(*pair({1: (x, 150.0)}), 0.0, _left_only((0.0, 150.0, x + 60, 210.0)))
    assert len(out.left) == 1 and out.right == ()
    (track,) = tracker.tracks
    assert track.right is None and track.quality == 1.0
    for k in range(1, 5):
        x += 3.0
        out = tracker.update(*pair({1: (x, 150.0)}), 0.1 * k)
        (left,) = out.left
        assert out.right == ()
        np.testing.assert_allclose(left.box[2], x + 60, atol=1.0)  # its right edge moves with it
        assert left.box[0] == 0.0  # and it is still cut by the border: more of it comes into view
        assert left.age_s == pytest.approx(0.1 * k)
    assert [t.track_id for t in tracker.tracks] == [track.track_id]
    for k in range(5, 7):  # two detections that do not find it
        tracker.update(*pair({1: (x, 150.0)}), 0.1 * k, StereoDetections((), ()))
    assert tracker.tracks == []


def test_a_left_eye_detection_without_a_partner_keeps_the_stereo_track_it_falls_on():
    """The matcher (or the right eye's detector) misses an object the tracker holds in both eyes: the
    left-eye detection still confirms the track (its id, a fresh detection age), whose right eye goes on
    by tracking; without this the track would be dropped by the second such detection."""
    labels = {1: "red_block"}
    tracker = Tracker(Settings())
    pos = np.array([200.0, 150.0])
    tracker.update(*pair({1: tuple(pos)}), 0.0, detections({1: tuple(pos)}, labels))
    (first,) = [t.track_id for t in tracker.tracks]
    for k in range(1, 7):
        pos = pos + (2.0, 1.0)
        box = (*pos, *(pos + 60))
        out = tracker.update(*pair({1: tuple(pos)}), 0.1 * k, _left_only(box))
        (left,), (right,) = out.left, out.right
        assert left.age_s == 0.0
        np.testing.assert_allclose(right.box, [pos[0] - 60, pos[1], pos[0], pos[1] + 60], atol=0.5)
    assert [t.track_id for t in tracker.tracks] == [first]


def test_a_one_eye_track_gets_its_right_eye_from_a_paired_detection():
    tracker = Tracker(Settings())
    tracker.update(*pair({1: (-20.0, 150.0)}), 0.0, _left_only((0.0, 150.0, 40.0, 210.0)))
    (one_eye,) = [t.track_id for t in tracker.tracks]
    for k, x in enumerate((-10.0, 0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0), start=1):
        tracker.update(*pair({1: (x, 150.0)}), 0.1 * k)
    pos = (70.0, 150.0)
    out = tracker.update(*pair({1: pos}), 1.0, detections({1: pos}, {1: "red_block"}))
    assert len(out.left) == len(out.right) == 1
    assert [t.track_id for t in tracker.tracks] == [one_eye] and tracker.tracks[0].right is not None


def test_a_second_detection_of_a_paired_object_starts_no_one_eye_track():
    """The detector gives a block at the top border twice: once with a reference point (paired), once
    without (cut by the border, unpaired); the second is the same object, not a one-eye track."""
    tracker = Tracker(Settings())
    objects = {1: (200.0, 0.0)}
    dets = detections(objects, {1: "red_block"})
    twice = StereoDetections(
        dets.left + (Detection("red_block", 0.8, (195.0, 0.0, 255.0, 55.0)),), dets.right
    )
    out = tracker.update(*pair(objects), 0.0, twice)
    assert len(out.left) == len(out.right) == 1 and len(tracker.tracks) == 1


def test_a_stereo_track_that_loses_its_right_eye_goes_on_in_the_left():
    labels = {1: "red_block"}
    tracker = Tracker(Settings())
    pos = (200.0, 150.0)
    tracker.update(*pair({1: pos}), 0.0, detections({1: pos}, labels))
    (first,) = [t.track_id for t in tracker.tracks]
    out = tracker.update(render({1: (202.0, 150.0)}), render({}), 0.1)  # the right eye no longer sees it
    (left,) = out.left
    assert out.right == () and tracker.tracks[0].right is None and tracker.tracks[0].track_id == first
    np.testing.assert_allclose(left.box[:2], (202.0, 150.0), atol=0.5)


@pytest.mark.parametrize("zoom_search", [True, False])
def test_tracks_keep_two_zoom_out_steps_of_the_simulated_arm(zoom_search, monkeypatch):
    """The demo's rendered start, a perfect detector, then the view after two zoom-out steps in one
    command (the edge guard's for an object cut by the border). Without the zoom search (the code before
    it) the shift alone peaks at some 72 px down, and Lucas–Kanade keeps few of the points."""
    from ravencam.ibis import kinematics as kin
    from ravencam.perception import tracking
    from ravencam.pipeline.frame import camera_pose_of
    from ravencam.scene import truth_detections
    from ravencam.sources.world import DEMO_OFFSET, SimWorld, anchor_joints

    if not zoom_search:
        monkeypatch.setattr(tracking, "ZOOM_BELOW", 0.0)
    cfg = Settings()
    geometry = cfg.arm.geometry
    world = SimWorld.scenario(
        "transfer", frames=20, seed=0, geometry=geometry, mount=cfg.mount, offset=DEMO_OFFSET
    )
    joints = anchor_joints(world.start, geometry)
    pose = camera_pose_of(kin.pose_of_joints(joints, geometry), cfg)
    before, truth = world.view(world.scene_at(0), pose, 0)
    for letter in "OO":
        joints, _ = kin.step(joints, letter, kin.RAVENCAM, geometry)
    pose = camera_pose_of(kin.pose_of_joints(joints, geometry), cfg)
    after, truth_after = world.view(world.scene_at(0), pose, 1)
    gray = [cv2.cvtColor(r.left.image, cv2.COLOR_RGB2GRAY) for r in (before, after)]
    assert image_shift_px(*gray)[1] < 0.5
    tracker = Tracker(cfg)
    tracker.update(before.left.image, before.right.image, 0.0, truth_detections(truth), detected_s=0.0)
    out = tracker.update(after.left.image, after.right.image, 0.1)
    truth_left = truth_detections(truth_after).left
    errors = {
        d.label: min(np.hypot(*np.subtract(d.point, t.point)) for t in truth_left if t.label == d.label)
        for d in out.left[: len(out.right)]
    }
    quality = {d.label: d.quality for d in out.left[: len(out.right)]}
    assert {"red_block", "right_grasper"} <= set(errors) and errors["red_block"] < 1.0
    if zoom_search:  # every track still trusted by the policy (policy.track_min_quality 0.5)
        assert camera_motion(*gray).scale < 0.97 and min(quality.values()) >= 0.5
    else:  # the right grasper's points mostly lost: the policy would hold for it
        assert quality["right_grasper"] < 0.5


def test_a_blank_view_has_no_camera_motion():
    blank = np.zeros((180, 320), np.uint8)
    for nxt in (blank, np.full_like(blank, 40)):
        motion = camera_motion(blank, nxt)
        assert motion.scale == 1.0 and not motion.shift_px.any()


def test_a_block_under_a_tools_shaft_keeps_its_points_off_the_shaft():
    """A plain block with a strongly textured shaft lying across it (the transfer scene's red block
    under the left grasper); the shaft slides along its length, the block stays. The corners on the
    shaft's edge are the strongest in the block's grown mask: seeded there, the block's track slid with
    the shaft. Kept clear of the shaft's mask, it stays on the block; the shaft's own track follows it."""
    rng = np.random.default_rng(5)
    block = (200, 150, 290, 230)  # x0, y0, x1, y1 px
    shaft_x = (180, 215)  # the shaft covers the block's left strip, x 200 … 215
    shaft = cv2.GaussianBlur(rng.uniform(0, 255, (H + 200, 35)).astype(np.float32), (0, 0), 1.5)
    shaft = np.clip(128 + 110 * (shaft - shaft.mean()) / shaft.std(), 0, 255)

    def view(dy: float, disparity_px: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The image, the block's visible mask and the shaft's mask ``(H, W)`` bool."""
        img = BACKGROUND.copy()
        d = round(disparity_px)
        x0, y0, x1, y1 = block
        img[y0:y1, x0 - d : x1 - d] = 100 + (texture(7, y1 - y0, x1 - x0) - 128) / 8  # faint texture
        m = np.float32([[1, 0, shaft_x[0] - d], [0, 1, dy - 100]])
        drawn = cv2.warpAffine(shaft, m, (W, H), flags=cv2.INTER_LINEAR, borderValue=-1)
        img = np.where(drawn >= 0, drawn, img)
        shaft_mask = np.zeros((H, W), bool)
        shaft_mask[:, shaft_x[0] - d : shaft_x[1] - d] = True
        block_mask = np.zeros((H, W), bool)
        block_mask[y0:y1, x0 - d : x1 - d] = True
        block_mask &= ~shaft_mask
        g = np.clip(img, 0, 255).astype(np.uint8)
        return np.repeat(g[..., None], 3, axis=2), block_mask, shaft_mask

    dets = {}
    for eye, d in (("left", 0.0), ("right", 60.0)):
        _, block_mask, shaft_mask = view(0.0, d)
        x0, y0, x1, y1 = block
        dets[eye] = (
            Detection(
                "red_block",
                0.9,
                (x0 - d, y0, x1 - d, y1),
                (0.5 * (x0 + x1) - d, 0.5 * (y0 + y1)),
                mask=encode_mask(block_mask),
            ),
            Detection(
                "left_grasper",
                0.9,
                (shaft_x[0] - d, 0, shaft_x[1] - d, H),
                (197.5 - d, 300.0),
                mask=encode_mask(shaft_mask),
            ),
        )
    tracker = Tracker(Settings())
    tracker.update(view(0.0, 0.0)[0], view(0.0, 60.0)[0], 0.0, StereoDetections(dets["left"], dets["right"]))
    for k in range(1, 7):
        dy = 3.0 * k
        out = tracker.update(view(dy, 0.0)[0], view(dy, 60.0)[0], 0.1 * k)
        by_label = {d.label: d for d in out.left}
        np.testing.assert_allclose(by_label["red_block"].point, (245.0, 190.0), atol=1.0, err_msg=str(k))
        np.testing.assert_allclose(by_label["left_grasper"].point, (197.5, 300.0 + dy), atol=1.0)
