"""The stereo matcher: sub-pixel disparity of boxes along the epipolar band, on textures and rendered pairs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ravencam.config import Settings, StereoCamera
from ravencam.errors import InputError
from ravencam.geometry.detections import Detection, StereoDetections
from ravencam.geometry.pairing import pair_stereo
from ravencam.perception import stereo_match
from ravencam.perception.stereo_match import (
    DisparityHint,
    complete_stereo,
    detection_mask,
    disparity_range_px,
    match_boxes,
    match_detections,
    shifted_detection,
)
from ravencam.scene import Renderer, pair_truth, random_scene
from ravencam.scene.rle import encode_rle


def shifted_texture(seed: int, disparity_px: float, sigma_px: float, h: int = 64, w: int = 320):
    """A band-limited random texture and the same texture moved left by ``disparity_px`` (exact, by a
    phase shift), as the left and right eye of a rectified pair: ``right(x) = left(x + d)``."""
    rng = np.random.default_rng(seed)
    spectrum = np.fft.fft2(rng.standard_normal((h, w)))
    fy, fx = np.fft.fftfreq(h)[:, None], np.fft.fftfreq(w)[None, :]
    spectrum *= np.exp(-2 * (np.pi * sigma_px) ** 2 * (fx**2 + fy**2))
    left = np.fft.ifft2(spectrum).real
    right = np.fft.ifft2(spectrum * np.exp(2j * np.pi * fx * disparity_px)).real
    mean, std = left.mean(), left.std()

    def to_rgb(a):
        grey = np.clip(128 + 40 * (a - mean) / std, 0, 255).astype(np.uint8)
        return np.repeat(grey[..., None], 3, axis=2)

    return to_rgb(left), to_rgb(right)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    disparity_px=st.floats(4.0, 70.0),
    sigma_px=st.floats(1.0, 3.0),
    x0=st.integers(90, 160),
)
def test_a_texture_shifted_by_a_subpixel_disparity_is_recovered_within_a_quarter_pixel(
    seed, disparity_px, sigma_px, x0
):
    left, right = shifted_texture(seed, disparity_px, sigma_px)
    d, score = match_boxes(left, right, [[x0, 8, x0 + 64, 56]], disparity_range_px=(2.0, 80.0))
    assert abs(d[0] - disparity_px) <= 0.25, (d, disparity_px)
    assert score[0] > 0.9


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    disparity_px=st.floats(30.0, 70.0),
    sigma_px=st.floats(1.0, 3.0),
    data=st.data(),
)
def test_a_window_cut_by_the_right_eyes_left_border_is_recovered_within_a_quarter_pixel(
    seed, disparity_px, sigma_px, data
):
    """The window's left edge lands left of the right eye's border (x0 < d): the right eye sees all but
    1–40 of its 64 columns. Searched whole, only disparities up to x0 fit inside."""
    x0 = data.draw(st.integers(max(0, int(disparity_px) - 40), int(disparity_px) - 1), label="x0")
    left, right = shifted_texture(seed, disparity_px, sigma_px)
    d, score = match_boxes(left, right, [[x0, 8, x0 + 64, 56]], disparity_range_px=(2.0, 80.0))
    assert abs(d[0] - disparity_px) <= 0.25, (d, disparity_px)
    assert score[0] > 0.9


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("gap_px", [1, 2, 3])
def test_a_window_just_past_the_border_is_recovered(seed, gap_px):
    """1–3 px past d = x0 the whole window fits well at the end of what it can search, d = x0, which is
    refused as the range's end: that sends it to the cut search, as a window that fits nowhere does. 14
    rows: too short for quadrants, which would hide a miss."""
    left, right = shifted_texture(seed, 50.4, 2.0)
    x0 = 50 - gap_px
    d, score = match_boxes(left, right, [[x0, 8, x0 + 64, 22]], disparity_range_px=(2.0, 80.0))
    assert abs(d[0] - 50.4) <= 0.25, d
    assert score[0] > 0.9


def test_a_cut_windows_answer_is_the_best_of_its_parts():
    """A wider part, which cannot reach the true disparity (61.9 px, beyond its own left edge), finds a
    chance fit at 42 px that the columns inside there confirm weakly (0.45); the narrower part finds the
    true one, which scores best."""
    left, right = shifted_texture(1985255483, 61.93, 2.68)
    d, score = match_boxes(left, right, [[22, 8, 86, 56]], disparity_range_px=(2.0, 80.0))
    assert abs(d[0] - 61.93) <= 0.25, d
    assert score[0] > 0.9


def test_a_weak_whole_window_fit_gives_way_to_a_cut_part_that_fits_far_better():
    """The whole window's best place within d ≤ x0 = 17 is a chance one (5.4 px, score 0.42, under
    ``CUT_RETRY_SCORE``); its part inside the right eye at the true 36.9 px scores over 0.9."""
    left, right = shifted_texture(1645142140, 36.93, 2.67)
    d, score = match_boxes(left, right, [[17, 8, 81, 56]], disparity_range_px=(2.0, 80.0))
    assert abs(d[0] - 36.93) <= 0.25, d
    assert score[0] > stereo_match.CUT_RETRY_SCORE + stereo_match.CUT_BETTER


@pytest.mark.parametrize("seed", [3, 8, 25])
def test_a_cut_window_that_the_right_eye_does_not_hold_is_not_placed(seed):
    """Against an unrelated right image a cut window's parts, 32 columns and 14 rows, find chance fits
    scoring 0.60–0.64: under ``CUT_MIN_SCORE``, they are refused."""
    left, _ = shifted_texture(seed, 50.0, 2.0)
    _, unrelated = shifted_texture(seed + 1000, 50.0, 2.0)
    d, _ = match_boxes(left, unrelated, [[20, 8, 84, 22]], disparity_range_px=(2.0, 80.0))
    assert np.isnan(d[0]), d


def test_a_window_the_right_eye_sees_less_than_cut_min_px_of_is_not_placed():
    """The cut search's parts keep ``CUT_MIN_PX`` columns (a part narrower fits too many places): with
    54 columns inside it places the window, with 14 it does not. 14 rows: no quadrants."""
    left, right = shifted_texture(8, 60.0, 2.0)
    d, _ = match_boxes(left, right, [[50, 8, 50 + 64, 22]], disparity_range_px=(2.0, 80.0))
    assert abs(d[0] - 60.0) <= 0.25  # 54 columns inside
    x0 = 60 - 64 + stereo_match.CUT_MIN_PX - 2  # 14 columns inside
    d, _ = match_boxes(left, right, [[x0, 8, x0 + 64, 22]], disparity_range_px=(2.0, 80.0))
    assert np.isnan(d[0])


def test_a_disparity_outside_the_range_is_not_reported():
    left, right = shifted_texture(3, 40.3, 2.0)
    d, _ = match_boxes(left, right, [[120, 8, 184, 56]], disparity_range_px=(2.0, 30.0))
    assert np.isnan(d[0])  # the best place inside the range is its end, or scores too low
    d, _ = match_boxes(left, right, [[120, 8, 184, 56]], disparity_range_px=(30.0, 60.0))
    assert abs(d[0] - 40.3) < 0.25


def test_an_unrelated_right_image_gives_nan_and_a_low_score():
    left, _ = shifted_texture(1, 10.0, 2.0)
    other, _ = shifted_texture(2, 10.0, 2.0)
    d, score = match_boxes(left, other, [[120, 8, 184, 56]], disparity_range_px=(2.0, 80.0), min_score=0.8)
    assert np.isnan(d[0]) and score[0] < 0.8


def test_two_places_that_fit_alike_give_nan_not_a_guess():
    left, _ = shifted_texture(5, 0.0, 1.5)
    patch = left[:, 150:190]
    right = np.full_like(left, 128)
    right[:, 90:130] = patch  # the patch at disparity 60 …
    right[:, 40:80] = patch  # … and at 110, alike
    box = [[150, 0, 190, 64]]
    d, score = match_boxes(left, right, box, disparity_range_px=(20, 140))
    assert np.isnan(d[0]) and score[0] > 0.9
    right[:, 40:80] = 128  # one place left: found
    d, _ = match_boxes(left, right, box, disparity_range_px=(20, 140))
    assert abs(d[0] - 60) < 0.25


def _as_grey(rgb):
    return np.repeat(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)[..., None], 3, axis=2)


def test_colour_tells_a_red_block_from_a_green_one_of_the_same_grey():
    red = np.array([200, 40, 40], np.uint8)
    greens = np.array([[40, g, 40] for g in range(256)], np.uint8)
    greys = cv2.cvtColor(greens[None], cv2.COLOR_RGB2GRAY)[0]
    green = greens[int(np.argmax(greys == _as_grey(red[None, None])[0, 0, 0]))]
    assert (_as_grey(green[None, None]) == _as_grey(red[None, None])).all()
    left = np.full((64, 320, 3), 128, np.uint8)
    right = left.copy()
    left[20:44, 200:230] = red
    right[20:44, 170:200] = red  # the red block at disparity 30 …
    right[20:44, 100:130] = green  # … and a green one at 100, the same in grey
    box = [[196, 16, 234, 48]]  # the block and a rim of the board
    d, score = match_boxes(_as_grey(left), _as_grey(right), box, disparity_range_px=(10, 150))
    assert np.isnan(d[0]) and score[0] > 0.9  # in grey the two fit alike
    d, score = match_boxes(left, right, box, disparity_range_px=(10, 150))
    assert abs(d[0] - 30) < 0.25 and score[0] > 0.9


def _part_seen_alike(rows_alike: slice, cols_alike: slice, seed: int = 4):
    """A pair in which only the part ``rows_alike × cols_alike`` of the window [100, 164) × [8, 56) is
    seen alike by both eyes (moved 20 px); the rest of the window differs between the eyes, with three
    times the contrast (a near block's side faces, each seen by one eye)."""
    left, right = shifted_texture(seed, 20.0, 1.5, h=64, w=320)
    rng = np.random.default_rng(seed + 1)
    alike = np.zeros((64, 320), bool)
    alike[rows_alike, cols_alike] = True
    for image, shift in ((left, 0), (right, 20)):
        other = np.clip(128 + 120 * rng.standard_normal((64, 320)), 0, 255).astype(np.uint8)
        window = np.zeros((64, 320), bool)
        window[8:56, 100 - shift : 164 - shift] = True
        seen_alike = np.roll(alike, -shift, axis=1)
        image[window & ~seen_alike] = other[window & ~seen_alike, None]
    return left, right


def test_a_window_seen_alike_only_in_part_is_placed_where_two_quadrants_agree():
    box = [[100, 8, 164, 56]]
    left, right = _part_seen_alike(slice(8, 32), slice(100, 164))  # the top half: two quadrants
    d, score = match_boxes(left, right, box, disparity_range_px=(2.0, 80.0))
    assert abs(d[0] - 20.0) < 0.5 and score[0] > 0.9
    # the whole window alone finds nothing: the quadrants are what placed it
    whole = stereo_match._match_whole(
        stereo_match._pair(left, right), np.array(box[0], float), None, (2.0, 80.0), 0.4
    )
    assert whole[0] is None
    left, right = _part_seen_alike(slice(8, 32), slice(100, 132))  # one quadrant alone: not trusted
    d, _ = match_boxes(left, right, box, disparity_range_px=(2.0, 80.0))
    assert np.isnan(d[0])


def test_no_boxes_give_empty_outputs():
    left, right = shifted_texture(1, 10.0, 2.0)
    d, score = match_boxes(left, right, np.zeros((0, 4)), (2.0, 80.0))
    assert d.shape == (0,) and score.shape == (0,)


def patch_on_background(disparity_px: float):
    """A 40 × 24 px patch at ``disparity_px`` (31–32) in front of a background at 12 px: the pair and
    the patch's mask in the left eye."""
    bg_left, bg_right = shifted_texture(5, 12.0, 2.0)
    fg_left, fg_right = shifted_texture(6, disparity_px, 1.5)
    mask = np.zeros(bg_left.shape[:2], bool)
    mask[20:44, 150:190] = True
    left = np.where(mask[..., None], fg_left, bg_left)
    mask_right = np.roll(mask, -31, axis=1) | np.roll(mask, -32, axis=1)
    right = np.where(mask_right[..., None], fg_right, bg_right)
    return left, right, mask


def test_a_mask_keeps_the_background_out_of_the_match():
    """A patch in front of a background at another disparity: boxed alone it may follow the
    background; with its mask it follows the patch."""
    left, right, mask = patch_on_background(31.5)
    d, _ = match_boxes(left, right, [[130, 4, 210, 60]], (2.0, 60.0), masks_left=[mask])
    assert abs(d[0] - 31.5) < 0.5


@pytest.fixture(scope="module")
def rendered():
    out = []
    for seed in range(6):
        scene, pose = random_scene(seed=seed)
        pair = Renderer().render(scene, pose)
        out.append((pair, pair_truth(scene, pair)))
    return out


def test_rendered_blocks_are_found_at_their_true_disparity(rendered):
    """Each block seen whole in both eyes, matched with its (grown) mask: the disparity of its visible
    surface (the median of the renderer's per-pixel truth) within 2 px in median, no gross mismatch."""
    camera = StereoCamera()
    errors = []
    for pair, truth in rendered:
        objs = [
            o
            for o in truth.objects
            if o.label.endswith("block")
            and o.left.in_view
            and o.right.in_view
            and not o.left.truncated
            and not o.right.truncated
        ]
        masks = [
            cv2.dilate((pair.left.instance_map == o.instance_id).astype(np.uint8), np.ones((7, 7))) > 0
            for o in objs
        ]
        boxes = [
            (
                max(0, o.left.box[0] - 3),
                max(0, o.left.box[1] - 3),
                min(1280, o.left.box[2] + 3),
                min(720, o.left.box[3] + 3),
            )
            for o in objs
        ]
        d, _ = match_boxes(
            pair.left.image,
            pair.right.image,
            np.array(boxes).reshape(-1, 4),
            disparity_range_px(camera, Settings().pairing),
            masks_left=masks,
        )
        for o, dk in zip(objs, d):
            visible = pair.left.instance_map == o.instance_id
            true = np.median(camera.fx * camera.baseline_mm * pair.left.inv_depth[visible])
            errors.append(abs(dk - true))
    errors = np.asarray(errors)
    assert len(errors) >= 10
    assert np.mean(np.isfinite(errors)) >= 0.85  # the rest ambiguous (another block alike on its rows)
    finite = errors[np.isfinite(errors)]
    assert np.median(finite) <= 2.0
    assert np.max(finite) <= 10.0


def _truth_detections(pair, truth, eye: str) -> tuple[Detection, ...]:
    out = []
    for o in truth.objects:
        et = o.eye(eye)
        if et.box is None or et.visible_px < 20:
            continue
        ref = et.tip_px if et.tip_px is not None else et.centre_px
        point = ref if 0 <= ref[0] <= 1280 and 0 <= ref[1] <= 720 else None
        mask = encode_rle(getattr(pair, eye).instance_map == o.instance_id)
        out.append(Detection(o.label, 1.0, et.box, point, mask))
    return tuple(out)


def test_left_plus_match_pairs_the_objects_that_both_eyes_pair(rendered):
    """``left+match`` on the left eye's truth pairs about as many objects as the truth of both eyes."""
    cfg = Settings()
    n_both = n_match = 0
    for pair, truth in rendered:
        both = StereoDetections(
            _truth_detections(pair, truth, "left"), _truth_detections(pair, truth, "right")
        )
        n_both += len(pair_stereo(both.left, both.right, cfg.camera, cfg.classes, cfg.pairing).pairs)
        matched, recovered = complete_stereo(
            StereoDetections(both.left, ()), pair.left.image, pair.right.image, cfg, mode="left+match"
        )
        assert recovered == len(matched.right)
        n_match += len(pair_stereo(matched.left, matched.right, cfg.camera, cfg.classes, cfg.pairing).pairs)
    assert n_match >= 0.85 * n_both


def test_a_reference_point_gets_its_own_disparity_not_its_windows_mean():
    """A slanted surface (disparity 60 px at x = 80, rising 0.05 px per px): a detection with its point
    at x = 80 is placed in the right eye by the disparity there, not by the mean over its box."""
    left, _ = shifted_texture(11, 0.0, 1.5, h=64, w=400)
    d0, slope, x_ref = 60.0, 0.05, 80.0
    # right(x_r) = left(x_l) where x_l − D(x_l) = x_r, D(x) = d0 + slope · (x − x_ref)
    x_r = np.arange(400, dtype=np.float32)
    x_l = (x_r + d0 - slope * x_ref) / (1 - slope)
    map_x = np.repeat(x_l[None, :], 64, axis=0).astype(np.float32)
    map_y = np.repeat(np.arange(64, dtype=np.float32)[:, None], 400, axis=1)
    right = cv2.remap(left, map_x, map_y, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    det = Detection("left_grasper", 0.9, (70.0, 4.0, 330.0, 60.0), (x_ref, 32.0), None)
    cfg = Settings()
    out, _ = complete_stereo(StereoDetections((det,), ()), left, right, cfg, mode="left+match")
    (found,) = out.right
    assert abs((x_ref - found.point[0]) - d0) < 0.5


def slanted_pair(d0: float, slope_x: float, slope_y: float, centre: tuple[float, float], h=96, w=400):
    """A texture on a surface slanted in depth: ``left(x, y) = right(x − D(x, y), y)`` with ``D(x, y) =
    d0 + slope_x · (x − cx) + slope_y · (y − cy)`` px (the right eye drawn from the left by inverting
    ``x_r = x_l − D(x_l, y)``, exact for a plane)."""
    left, _ = shifted_texture(21, 0.0, 1.5, h=h, w=w)
    cx, cy = centre
    y = np.arange(h, dtype=np.float32)[:, None]
    x_r = np.arange(w, dtype=np.float32)[None, :]
    x_l = (x_r + d0 - slope_x * cx + slope_y * (y - cy)) / (1 - slope_x)
    map_x = x_l.astype(np.float32)
    map_y = np.repeat(y, w, axis=1)
    right = cv2.remap(left, map_x, map_y, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    return left, right


@pytest.mark.parametrize("slope_x, slope_y", [(0.06, 0.0), (-0.05, 0.04), (0.0, -0.08)])
def test_a_slanted_surface_gets_the_disparity_at_the_boxs_centre_and_its_slopes(slope_x, slope_y):
    """The search fits one shift to the window; the plane fitted around it gives the disparity at the
    box's centre (what pairing triangulates) and the surface's slant."""
    centre = (230.0, 48.0)
    left, right = slanted_pair(40.3, slope_x, slope_y, centre)
    box = [200.0, 18.0, 260.0, 78.0]
    d, score = match_boxes(left, right, [box], disparity_range_px=(10.0, 80.0))
    assert abs(d[0] - 40.3) < 0.1, d
    det = Detection("red_block", 0.9, tuple(box), None, None)
    m = match_detections([det], [None], left, right, (10.0, 80.0))
    assert abs(m.disparity_px[0] - 40.3) < 0.1
    assert m.at_px[0] == pytest.approx(centre)
    assert m.slopes[0] == pytest.approx((slope_x, slope_y), abs=0.01)


@settings(max_examples=30, deadline=None)
@given(
    d0=st.floats(12.0, 60.0),
    slope_x=st.floats(-0.08, 0.08),
    slope_y=st.floats(-0.08, 0.08),
)
def test_any_slanted_plane_in_range_is_recovered_at_the_centre(d0, slope_x, slope_y):
    left, right = slanted_pair(d0, slope_x, slope_y, (230.0, 48.0))
    det = Detection("red_block", 0.9, (200.0, 18.0, 260.0, 78.0), None, None)
    m = match_detections([det], [None], left, right, (5.0, 80.0))
    assert abs(m.disparity_px[0] - d0) < 0.15, (m.disparity_px, d0)
    assert m.slopes[0] == pytest.approx((slope_x, slope_y), abs=0.015)


def test_a_textured_patchs_grown_mask_keeps_the_disparity_within_a_tenth_of_a_pixel():
    """``match_boxes`` compares and fits a mask as given: grown by a few pixels, it takes in background at
    another disparity, whose large residuals weigh nothing; on a textured patch the small ones move the
    plane by under 0.1 px (on a flat one they move it further: the next test)."""
    left, right, mask = patch_on_background(31.3)
    grown = cv2.dilate(mask.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    d, _ = match_boxes(left, right, [[147, 17, 193, 47]], (2.0, 60.0), masks_left=[grown])
    assert abs(d[0] - 31.3) < 0.1, d


def _flat_patch_on_background():
    """A bright, faintly shaded 46 × 28 px patch at 70 px in front of a darker textured background at
    50 px (as a rendered block on the board): the pair and the patch's mask in the left eye."""
    bg_left, bg_right = shifted_texture(5, 50.0, 1.5)
    fg_left, fg_right = shifted_texture(6, 70.0, 4.0)

    def level(a, gain, mean):
        return np.clip(mean + gain * (a.astype(float) - 128), 0, 255).astype(np.uint8)

    mask = np.zeros(bg_left.shape[:2], bool)
    mask[18:46, 150:196] = True
    left = np.where(mask[..., None], level(fg_left, 0.3, 190), level(bg_left, 0.5, 110))
    right = np.where(
        np.roll(mask, -70, axis=1)[..., None], level(fg_right, 0.3, 190), level(bg_right, 0.5, 110)
    )
    return left, right, mask


def test_a_flat_objects_plane_is_fitted_on_its_silhouette_as_drawn():
    """``left+match`` searches with the mask grown by its rim and fits the plane on the mask as drawn:
    fitted on the rim too, whose background lies at another disparity, one plane lies half a pixel off,
    and a fifth of a pixel with the rim weighed as a face of its own (:func:`_faces`)."""
    left, right, mask = _flat_patch_on_background()
    det = Detection("red_block", 0.9, (150.0, 18.0, 196.0, 46.0), None, encode_rle(mask))
    out, n = complete_stereo(StereoDetections((det,), ()), left, right, Settings(), mode="left+match")
    assert n == 1 and abs((det.box[0] - out.right[0].box[0]) - 70.0) < 0.05
    # the same search with the plane fitted on the grown mask
    pair = stereo_match._pair(left, right)
    grown = stereo_match._grown(mask, stereo_match.RIM_PX)
    window = np.array(stereo_match._match_window(det, True, 320, 64))
    args = (pair, window, grown, (44.0, 100.0), stereo_match.MIN_SCORE)
    one_plane, _ = stereo_match._match_whole(*args, faces=False)
    assert abs(one_plane.at(173.0, 32.0) - 70.0) > 0.3
    by_faces, _ = stereo_match._match_whole(*args)
    assert abs(by_faces.at(173.0, 32.0) - 70.0) > 0.15


def _masks_seen(monkeypatch):
    """Record the masks each search (``_search_columns``) and each plane fit (``_refine_plane``) is given,
    the real functions running: ``(searched, fitted)``."""
    searched, fitted = [], []
    search, refine = stereo_match._search_columns, stereo_match._refine_plane

    def searching(pair, x0, x1, rows, mask, *args):
        searched.append(mask)
        return search(pair, x0, x1, rows, mask, *args)

    def refining(pair, x0, y0, x1, y1, mask, d_peak, *faces):
        fitted.append(mask)
        return refine(pair, x0, y0, x1, y1, mask, d_peak, *faces)

    monkeypatch.setattr(stereo_match, "_search_columns", searching)
    monkeypatch.setattr(stereo_match, "_refine_plane", refining)
    return searched, fitted


def _ellipse(height: int, width: int, box) -> np.ndarray:
    x0, y0, x1, y1 = box
    rows, cols = np.mgrid[0:height, 0:width]
    cx, cy, ax, ay = 0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (x1 - x0), 0.5 * (y1 - y0)
    return ((cols + 0.5 - cx) / ax) ** 2 + ((rows + 0.5 - cy) / ay) ** 2 <= 1.0


@pytest.mark.parametrize("path", ["whole", "hint", "quadrants", "context"])
def test_every_search_compares_the_grown_mask_and_every_plane_the_drawn_one(monkeypatch, path):
    """On each way ``match_detections`` places a detection (its window, a track's hint, a jaw tip's
    context), the search compares the mask grown once by ``RIM_PX`` and the plane is fitted on the mask
    as drawn (the context's own square: unmasked); two agreeing quadrants are fitted on the grown mask,
    as their planes are what must agree."""
    d_range = (2.0, 160.0)
    hints = ()
    if path in ("whole", "hint"):
        left, right, _ = _flat_patch_on_background()
        box, point, d_true = (150.0, 18.0, 196.0, 46.0), None, 70.0
        hints = [DisparityHint("red_block", box, 68.0)] if path == "hint" else ()
    elif path == "quadrants":
        left, right = _part_seen_alike(slice(8, 32), slice(100, 164))
        box, point, d_true, d_range = (100.0, 8.0, 164.0, 56.0), None, 20.0, (2.0, 80.0)
    else:
        left, right, _ = _shaft_pair()
        box, point, d_true = (150.0, 24.0, 200.0, 40.0), (151.0, 32.0), 60.0
    drawn = _ellipse(*left.shape[:2], box)
    grown = stereo_match._grown(drawn, stereo_match.RIM_PX)
    searched, fitted = _masks_seen(monkeypatch)
    m = match_detections(
        [Detection("red_block", 0.9, box, point, None)], [drawn], left, right, d_range, hints=hints
    )
    assert abs(m.disparity_px[0] - d_true) < 0.5
    assert searched and all(s is None or np.array_equal(s, grown) for s in searched)
    if path == "quadrants":  # the whole window, then its four quarters, two of which place it
        assert len(searched) == 5 and len(fitted) >= 2
        assert all(np.array_equal(f, grown) for f in fitted)
        return
    assert fitted and all(f is None or f is drawn for f in fitted)
    assert any(s is not None for s in searched) and any(f is drawn for f in fitted)
    if path == "context":
        assert any(s is None for s in searched)  # the square around the tip


def test_a_window_too_small_to_fit_a_plane_keeps_the_searchs_answer():
    """Under 20 compared pixels the plane is not fitted; the search's peak (parabola-refined) stands."""
    left, right = shifted_texture(3, 17.4, 1.0)
    mask = np.zeros(left.shape[:2], bool)
    mask[30:33, 150:156] = True  # 18 pixels
    d, score = match_boxes(left, right, [[150, 30, 156, 33]], (10.0, 25.0), masks_left=[mask])
    assert abs(d[0] - 17.4) < 0.5 and score[0] > 0.9


def test_both_mode_recovers_an_object_missed_in_one_eye(rendered):
    cfg = Settings()
    pair, truth = rendered[0]
    left, right = _truth_detections(pair, truth, "left"), _truth_detections(pair, truth, "right")
    pairs = pair_stereo(left, right, cfg.camera, cfg.classes, cfg.pairing).pairs
    target = next(p for p in pairs if "block" in p.label)
    dropped = tuple(d for k, d in enumerate(right) if k != target.right)
    completed, recovered = complete_stereo(
        StereoDetections(left, dropped), pair.left.image, pair.right.image, cfg
    )
    assert recovered >= 1
    again = pair_stereo(completed.left, completed.right, cfg.camera, cfg.classes, cfg.pairing)
    found = [p for p in again.pairs if p.left == target.left]
    assert found and abs(found[0].right_px[0] - target.right_px[0]) < 4.0
    # the same, missing in the left eye: found by matching right → left
    dropped = tuple(d for k, d in enumerate(left) if k != target.left)
    completed, recovered = complete_stereo(
        StereoDetections(dropped, right), pair.left.image, pair.right.image, cfg
    )
    again = pair_stereo(completed.left, completed.right, cfg.camera, cfg.classes, cfg.pairing)
    found = [p for p in again.pairs if p.right == target.right]
    assert recovered >= 1 and found and abs(found[0].left_px[0] - target.left_px[0]) < 4.0


def test_an_unknown_mode_is_one_sentence(rendered):
    pair, _ = rendered[0]
    with pytest.raises(InputError, match=r"perception.stereo = 'right'; expected 'both' or 'left\+match'"):
        complete_stereo(StereoDetections((), ()), pair.left.image, pair.right.image, Settings(), mode="right")


IMG = np.zeros((40, 60, 3), np.uint8)


@pytest.mark.parametrize(
    ("left", "right", "boxes", "d_range", "message"),
    [
        (
            np.zeros((0, 0, 3), np.uint8),
            IMG,
            [[0, 0, 5, 5]],
            (0, 10),
            r"left_rgb: expected a non-empty \(H, W, 3\)",
        ),
        (
            IMG,
            IMG[:, :, 0],
            [[0, 0, 5, 5]],
            (0, 10),
            r"right_rgb: expected a non-empty \(H, W, 3\) uint8 RGB",
        ),
        (
            IMG.astype(np.float32),
            IMG,
            [[0, 0, 5, 5]],
            (0, 10),
            "left_rgb: expected uint8 pixels, got float32",
        ),
        (
            IMG,
            IMG[:30],
            [[0, 0, 5, 5]],
            (0, 10),
            r"left_rgb is 60 × 40 px, right_rgb 60 × 30 px; a rectified",
        ),
        (
            IMG,
            IMG,
            [[50, 0, 70, 5]],
            (0, 10),
            r"boxes_left_px\[0\] = \[50.0, 0.0, 70.0, 5.0\] lies outside the 60 × 40",
        ),
        (IMG, IMG, [[5, 5, 5, 9]], (0, 10), r"boxes_left_px\[0\] = .* is not a box"),
        (IMG, IMG, [[0, 0, 5]], (0, 10), r"boxes_left_px: expected an \(N, 4\) array"),
        (IMG, IMG, [[0, 0, 5, 5]], (10, 10), r"disparity_range_px = \(10.0, 10.0\) must have lo < hi"),
        (IMG, IMG, [[0, 0, 5, 5]], (20, 10), r"disparity_range_px = \(20.0, 10.0\) must have lo < hi"),
        (IMG, IMG, [[0, 0, 5, 5]], "ab", r"disparity_range_px = 'ab' must be two numbers"),
    ],
)
def test_bad_input_is_one_sentence(left, right, boxes, d_range, message):
    with pytest.raises(InputError, match=message) as info:
        match_boxes(left, right, boxes, d_range)
    assert isinstance(info.value, ValueError) and "\n" not in str(info.value)


@settings(max_examples=60, deadline=None)
@given(
    y=st.integers(0, 71),
    x=st.integers(0, 127),
    h=st.integers(1, 30),
    w=st.integers(1, 40),
    rim=st.integers(0, 4),
    seed=st.integers(0, 2**16),
)
def test_the_grown_mask_is_the_whole_image_dilation(y, x, h, w, rim, seed):
    # detection_mask dilates the object's crop only; it must give what dilating the whole image gives
    m = np.zeros((72, 128), bool)
    m[y : y + h, x : x + w] = True
    m &= np.random.default_rng(seed).random(m.shape) > 0.3
    grown = detection_mask(Detection("red_block", 1.0, (0, 0, 1, 1), None, encode_rle(m)), 72, 128, rim)
    k = np.ones((2 * rim + 1, 2 * rim + 1), np.uint8)
    expected = cv2.dilate(m.astype(np.uint8), k) > 0
    assert np.array_equal(grown, expected)
    # decoded and grown on the box's columns only, as matching does: the same mask
    det = Detection("red_block", 1.0, (x, y, min(128, x + w), min(72, y + h)), None, encode_rle(m))
    columns = stereo_match._box_columns(det, 128)
    assert np.array_equal(detection_mask(det, 72, 128, rim, columns=columns), expected)
    assert np.array_equal(stereo_match._grown(m, rim, columns), expected)


def _two_places():
    """A patch at x 150…190 of the left eye, and two copies of it in the right eye: disparities 60 and
    110 (another block of the same colour along the row)."""
    left, _ = shifted_texture(5, 0.0, 1.5)
    patch = left[:, 150:190]
    right = np.full_like(left, 128)
    right[:, 90:130] = patch
    right[:, 40:80] = patch
    return left, right


def test_a_tracks_disparity_picks_between_two_places_that_fit_alike():
    left, right = _two_places()
    det = Detection("red_block", 0.9, (150.0, 0.0, 190.0, 64.0), None, None)
    cfg = Settings()
    found = StereoDetections((det,), ())
    out, n = complete_stereo(found, left, right, cfg, mode="left+match")
    assert n == 0 and out.right == ()  # ambiguous: neither
    for hint_px, true_px in ((62.0, 60.0), (107.0, 110.0)):
        hints = [DisparityHint("red_block", (152.0, 0.0, 192.0, 64.0), hint_px)]
        out, n = complete_stereo(found, left, right, cfg, mode="left+match", hints=hints)
        assert n == 1 and abs((det.box[0] - out.right[0].box[0]) - true_px) < 0.25
    # a hint of another class, or of a box elsewhere, is no hint
    for hint in (
        DisparityHint("green_block", (150.0, 0.0, 190.0, 64.0), 62.0),
        DisparityHint("red_block", (250.0, 0.0, 290.0, 64.0), 62.0),
    ):
        out, n = complete_stereo(found, left, right, cfg, mode="left+match", hints=[hint])
        assert n == 0
    # in both mode, an object the left eye missed is found there near its track's disparity too
    right_det = Detection("red_block", 0.9, (90.0, 4.0, 130.0, 60.0), None, None)  # inside: not cut
    twice = np.full_like(left, 128)
    twice[:, 150:190] = left[:, 150:190]  # in the left eye at disparity 60 from the right one …
    twice[:, 200:240] = left[:, 150:190]  # … and at 110
    lonely = StereoDetections((), (right_det,))
    out, n = complete_stereo(lonely, twice, right, cfg, mode="both")
    assert n == 0
    hints = [DisparityHint("red_block", (148.0, 4.0, 188.0, 60.0), 58.0)]
    out, n = complete_stereo(lonely, twice, right, cfg, mode="both", hints=hints)
    assert n == 1 and abs(out.left[0].box[0] - 150.0) < 0.25


def _shaft_pair(seed: int = 3):
    """A tool's shaft (rows 24…40, columns 150…200 of the left eye, its jaw tip at x = 151) at disparity
    60 over a board at 54 whose rows 16…48 are flat grey, and in the right eye the shaft at 60 and a
    second one like it at 120 (the same shaft further along the row): the pair and the shaft's mask."""
    bg_left, bg_right = shifted_texture(seed, 54.0, 2.0)
    bg_left[16:48] = bg_right[16:48] = 128
    shaft, _ = shifted_texture(seed + 1, 0.0, 1.5)
    left, right = bg_left.copy(), bg_right.copy()
    left[24:40, 150:200] = shaft[24:40, 150:200]
    right[24:40, 90:140] = right[24:40, 30:80] = shaft[24:40, 150:200]
    mask = np.zeros(left.shape[:2], bool)
    mask[24:40, 150:200] = True
    return left, right, mask


def test_a_jaw_tip_window_that_fits_two_places_alike_is_placed_by_its_context():
    """The tip's window, cut to the box and masked to the shaft, fits both shafts alike; the square
    around the tip also holds the textured board beyond the shaft, which only one place fits. The
    square's own disparity mixes the board's 54 px with the shaft's: the answer is the masked window's."""
    left, right, mask = _shaft_pair()
    det = Detection("left_grasper", 0.9, (150.0, 24.0, 200.0, 40.0), (151.0, 32.0), None)
    m = match_detections([det], [mask], left, right, (2.0, 160.0))
    assert abs(m.disparity_px[0] - 60.0) < 0.25 and m.score[0] > 0.9
    # a box without a point has no context to ask: two places alike stay refused
    box = Detection("red_block", 0.9, det.box, None, None)
    assert np.isnan(match_detections([box], [mask], left, right, (2.0, 160.0)).disparity_px[0])
    # nor has a point outside the image (its window is the whole box)
    outside = Detection("left_grasper", 0.9, det.box, (-5.0, 32.0), None)
    assert np.isnan(match_detections([outside], [mask], left, right, (2.0, 160.0)).disparity_px[0])


def _tool_beside_its_tip():
    """A tool (rows 20…44, columns 200…300 of the left eye) at disparity 40 over a board at 20, and its
    detection as the model can give it: a box reaching 50 px left of the tool, and the jaw tip at the
    box's corner, off the mask (the tip and the mask come from two branches)."""
    bg_left, bg_right = shifted_texture(7, 20.0, 2.0)
    fg_left, fg_right = shifted_texture(8, 40.0, 1.5)
    mask = np.zeros(bg_left.shape[:2], bool)
    mask[20:44, 200:300] = True
    left = np.where(mask[..., None], fg_left, bg_left)
    right = np.where(np.roll(mask, -40, axis=1)[..., None], fg_right, bg_right)
    det = Detection("left_grasper", 0.9, (150.0, 20.0, 300.0, 44.0), (152.0, 40.0), None)
    return left, right, mask, det


def test_a_jaw_tip_off_its_mask_is_matched_on_the_mask_nearest_it(monkeypatch):
    """The window around such a tip holds none of the tool's mask: matched there, nothing is compared.
    Moved onto the mask's pixel nearest the tip, the window finds the tool's disparity, read at the tip."""
    left, right, mask, det = _tool_beside_its_tip()
    m = match_detections([det], [mask], left, right, (2.0, 100.0))
    assert abs(m.disparity_px[0] - 40.0) < 0.25
    x0, _, x1, _ = m.windows_px[0]
    assert x0 < 200.0 < x1 and x1 - x0 <= 2 * stereo_match.TIP_WINDOW_PX  # a tip's square, on the tool
    monkeypatch.setattr(stereo_match, "TIP_MIN_MASK_SHARE", 0.0)  # the window stays at the tip
    assert np.isnan(match_detections([det], [mask], left, right, (2.0, 100.0)).disparity_px[0])
    # a tip on its mask keeps its window
    on = Detection("left_grasper", 0.9, det.box, (296.0, 32.0), None)
    monkeypatch.undo()
    kept = match_detections([on], [mask], left, right, (2.0, 100.0))
    assert kept.windows_px[0][0] == pytest.approx(296.0 - stereo_match.TIP_WINDOW_PX)
    assert abs(kept.disparity_px[0] - 40.0) < 0.25


def test_a_jaw_tips_context_that_fits_weakly_does_not_place_it(monkeypatch):
    """A rendered pair (the test scenes' seed 99, pair 22) whose left grasper's tip window fits two
    places alike, and whose square around the tip fits best 100 px from the truth, under
    ``CONTEXT_MIN_SCORE``: the tip is not placed."""
    from pathlib import Path

    from ravencam.scene import load_scene_config
    from ravencam.scene.dataset import render_pair

    config = load_scene_config(Path(__file__).resolve().parents[2] / "recipes/model/test-scenes.toml")
    scene, render = render_pair(Renderer(config.camera), config, 99, 22)
    o = next(o for o in pair_truth(scene, render).objects if o.label == "left_grasper")
    height, width = render.left.image.shape[:2]
    visible = render.left.instance_map == o.instance_id
    det = Detection(o.label, 1.0, tuple(o.left.box), o.left.tip_px, encode_rle(visible))
    masks = [detection_mask(det, height, width)]
    cfg = Settings().model_copy(update={"camera": config.camera})
    d_range = disparity_range_px(cfg.camera, cfg.pairing)
    d_true = o.left.tip_px[0] - o.right.tip_px[0]
    # the case as described (a change of the renderer that ends it fails here, not silently below)
    pair = stereo_match._pair(render.left.image, render.right.image)
    half = stereo_match.TIP_WINDOW_PX
    square = stereo_match._around((0.0, 0.0, float(width), float(height)), o.left.tip_px, half)
    context, context_score = stereo_match._match_whole(
        pair, np.array(square), None, d_range, stereo_match.MIN_SCORE
    )
    assert context_score < stereo_match.CONTEXT_MIN_SCORE
    assert abs(context.at(*o.left.tip_px) - d_true) > 50.0
    m = match_detections([det], masks, render.left.image, render.right.image, d_range)
    assert np.isnan(m.disparity_px[0])
    # without the score floor the weak context misplaces the tip
    monkeypatch.setattr(stereo_match, "CONTEXT_MIN_SCORE", -1.0)
    m = match_detections([det], masks, render.left.image, render.right.image, d_range)
    assert abs(m.disparity_px[0] - d_true) > 50.0


def test_the_other_eyes_box_is_the_left_box_moved_unless_part_of_the_object_leaves_the_image():
    block = Detection("red_block", 0.8, (300.0, 40.0, 360.0, 90.0), None, None)
    moved = shifted_detection(block, 100.0, 0.5, 640)
    assert moved.box == (200.0, 40.0, 260.0, 90.0) and moved.score == pytest.approx(0.4)
    # a shaft entering by the left border, rising to the right: its first 100 columns leave the right
    # eye's view, and the rows they held go with them
    shaft = np.zeros((240, 640), bool)
    for x in range(200):
        shaft[20 + x // 4 : 26 + x // 4, x] = True
    tool = Detection("left_grasper", 0.9, (0.0, 20.0, 200.0, 75.0), (195.0, 70.0), encode_rle(shaft))
    moved = shifted_detection(tool, 100.0, 1.0, 640, shaft)
    assert moved.box == (0.0, 45.0, 100.0, 75.0) and moved.point == (95.0, 70.0)
    assert shifted_detection(tool, 100.0, 1.0, 640).box == (0.0, 20.0, 100.0, 75.0)  # no mask: moved, clipped
    # a tool cut by the far border runs on beyond it: the other eye sees it up to its own border
    tool = Detection("right_grasper", 0.9, (500.0, 50.0, 640.0, 100.0), (510.0, 90.0), None)
    assert shifted_detection(tool, 60.0, 1.0, 640).box == (440.0, 50.0, 640.0, 100.0)
    block = Detection("red_block", 0.9, (500.0, 50.0, 640.0, 100.0), None, None)
    assert shifted_detection(block, 60.0, 1.0, 640).box == (440.0, 50.0, 580.0, 100.0)  # how far: unknown


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    disparity_px=st.floats(0.0, 82.0),
    sigma_px=st.floats(1.0, 3.0),
    width=st.integers(16, 121),
    rows=st.integers(16, 49),
    colour=st.booleans(),
    masked=st.booleans(),
)
def test_the_coarse_to_fine_search_finds_the_full_size_searchs_peak(
    seed, disparity_px, sigma_px, width, rows, colour, masked
):
    """Searching halved images and then the full size near the coarse peak gives the peak, sub-pixel
    offset and score that the search over every shift at full size gives, odd sizes, colour and peaks
    near the range's ends (2–80 px) included; beyond them (no true peak) neither may find one, and
    where both find one it is the same."""
    left, right = shifted_texture(seed, disparity_px, sigma_px)
    if colour:  # the channels differ: a colour texture, not grey thrice
        left[..., 1], right[..., 1] = np.roll(left[..., 1], 7, axis=0), np.roll(right[..., 1], 7, axis=0)
        left, right = left.astype(np.float32), right.astype(np.float32)
    else:
        left = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY).astype(np.float32)
        right = cv2.cvtColor(right, cv2.COLOR_RGB2GRAY).astype(np.float32)
    x0, d_hi, d_lo = 150, 80, 2
    templ, strip = left[8 : 8 + rows, x0 : x0 + width], right[8 : 8 + rows, x0 - d_hi : x0 - d_lo + width]
    mask = None
    if masked:  # a disc: the mask's weights are halved with the images
        yy, xx = np.mgrid[:rows, :width]
        mask = (((yy - rows / 2) / (rows / 2)) ** 2 + ((xx - width / 2) / (width / 2)) ** 2 <= 1).astype(
            np.float32
        )
    found, score, _ = stereo_match._search(strip, templ, mask, stereo_match.MIN_SCORE)
    r = stereo_match._ncc(strip, templ, mask)
    k = stereo_match._unique_peak(r, stereo_match.MIN_SCORE)
    if 2.5 < disparity_px < 79.5:  # inside the range: found, where the full search finds it
        assert k is not None and found is not None, (found, k)
    if k is not None and found is not None:  # (to float32 rounding: a shorter strip sums in another order)
        assert found == pytest.approx(k + stereo_match._peak_subpixel(r, k), abs=1e-3)
        assert score == pytest.approx(float(r[k]), abs=1e-4)


def test_the_plane_fit_has_settled_when_it_stops(rendered, monkeypatch):
    """The slanted-window fit renews its robust weights on its first steps only and then converges: given
    three times the steps it ends where it ended (a fit that reweighs on every step wanders by tenths of
    a pixel on rendered objects)."""
    cfg = Settings()
    d_range = disparity_range_px(cfg.camera, cfg.pairing)

    def disparities():
        out = []
        for pair, truth in rendered:
            dets = _truth_detections(pair, truth, "left")
            masks = [detection_mask(d, 720, 1280) for d in dets]
            out.append(match_detections(dets, masks, pair.left.image, pair.right.image, d_range).disparity_px)
        return np.concatenate(out)

    settled = disparities()
    monkeypatch.setattr(stereo_match, "PLANE_ITERATIONS", 3 * stereo_match.PLANE_ITERATIONS)
    monkeypatch.setattr(stereo_match, "CONVERGED_PX", 1e-4)
    longer = disparities()
    assert np.array_equal(np.isnan(settled), np.isnan(longer))
    assert np.isfinite(settled).sum() >= 20
    assert np.nanmax(np.abs(settled - longer)) < 0.05


def _one_box_per_object(dets) -> bool:
    return not any(stereo_match._same_object(a, b) for k, a in enumerate(dets) for b in dets[k + 1 :])


def _moved_down(det: Detection, dy: float) -> Detection:
    x0, y0, x1, y1 = det.box
    point = None if det.point is None else (det.point[0], det.point[1] + dy)
    return Detection(det.label, det.score, (x0, y0 + dy, x1, y1 + dy), point, None)


def test_both_mode_replaces_an_unpaired_box_of_the_object_it_matched(rendered):
    """An object both eyes detected that pairing could not join (here its right box sits rows off): the
    left box's match takes the right box's place, and pairs; neither eye holds the object twice."""
    cfg = Settings()
    cfg = cfg.model_copy(update={"pairing": cfg.pairing.model_copy(update={"vertical_tolerance_px": 5.0})})
    pair, truth = rendered[0]
    left, right = _truth_detections(pair, truth, "left"), _truth_detections(pair, truth, "right")
    target = next(
        p for p in pair_stereo(left, right, cfg.camera, cfg.classes, cfg.pairing).pairs if "block" in p.label
    )
    moved = tuple(_moved_down(d, 8.0) if k == target.right else d for k, d in enumerate(right))
    before = pair_stereo(left, moved, cfg.camera, cfg.classes, cfg.pairing)
    assert target.left not in {p.left for p in before.pairs}  # the rows keep them apart
    completed, recovered = complete_stereo(
        StereoDetections(left, moved), pair.left.image, pair.right.image, cfg
    )
    assert recovered >= 1
    assert len(completed.left) == len(left) and len(completed.right) == len(right)
    assert _one_box_per_object(completed.left) and _one_box_per_object(completed.right)
    again = pair_stereo(completed.left, completed.right, cfg.camera, cfg.classes, cfg.pairing)
    found = [p for p in again.pairs if completed.left[p.left] is left[target.left]]
    assert len(found) == 1 and abs(found[0].right_px[0] - target.right_px[0]) < 4.0


def _block_and_twin(rendered):
    """The first rendered pair's truth detections, a block both eyes pair, and a second left box of it
    (a detector's duplicate: a little smaller, a lower score)."""
    cfg = Settings()
    pair, truth = rendered[0]
    left, right = _truth_detections(pair, truth, "left"), _truth_detections(pair, truth, "right")
    target = next(
        p for p in pair_stereo(left, right, cfg.camera, cfg.classes, cfg.pairing).pairs if "block" in p.label
    )
    x0, y0, x1, y1 = left[target.left].box
    twin = Detection(
        left[target.left].label, 0.5, (x0 + 2, y0 + 1, x1 - 1, y1 - 2), None, left[target.left].mask
    )
    return cfg, pair, left, right, target, twin


def test_both_mode_drops_a_match_onto_an_object_already_paired(rendered):
    """A second left box of a paired object (a detector's duplicate, left unassigned by pairing): its
    match lands on the right box that is paired already, and is dropped."""
    cfg, pair, left, right, target, twin = _block_and_twin(rendered)
    result = pair_stereo(left + (twin,), right, cfg.camera, cfg.classes, cfg.pairing)
    assert len(left) not in {p.left for p in result.pairs}  # the twin is alone
    alone, recovered = complete_stereo(StereoDetections((twin,), ()), pair.left.image, pair.right.image, cfg)
    assert recovered == 1 and stereo_match._same_object(alone.right[0], right[target.right])  # it matches
    without, _ = complete_stereo(StereoDetections(left, right), pair.left.image, pair.right.image, cfg)
    completed, _ = complete_stereo(
        StereoDetections(left + (twin,), right), pair.left.image, pair.right.image, cfg
    )
    assert len(completed.right) == len(without.right)  # the twin's match added nothing
    assert _one_box_per_object(completed.right)


def test_both_mode_matches_two_lone_boxes_of_one_object_once(rendered):
    """Two left boxes of one object (a detector's duplicate) whose right box is missing: both match to
    one place, and the right eye gains one box, the better match's."""
    cfg, pair, left, right, target, twin = _block_and_twin(rendered)
    without = tuple(d for k, d in enumerate(right) if k != target.right)
    completed, _ = complete_stereo(
        StereoDetections(left + (twin,), without), pair.left.image, pair.right.image, cfg
    )
    assert len(completed.right) == len(right)  # the one box back, not two
    assert _one_box_per_object(completed.right)


def _ridge_pair(d0: float = 40.0, slope: float = 0.06, ridge_x: float = 230.0, h: int = 96, w: int = 400):
    """Two faces meeting at a ridge at column ``ridge_x`` (nearest there, ``D = d0 − slope · |x − ridge_x|``
    px), the left face red and strongly textured, the right one green and faint (as a block's lit top and
    its shaded side): ``left(x, y) = right(x − D(x), y)``, the right eye drawn from the left by inverting
    ``x_r = x_l − D(x_l)`` on each face (exact for planes). The pair and ``D`` ``(W,)`` px per column."""
    grey, _ = shifted_texture(23, 0.0, 1.5, h=h, w=w)
    t = grey[..., 0].astype(np.float32) - 128.0
    x = np.arange(w, dtype=np.float32)
    on_left_face = x < ridge_x
    tint = np.where(on_left_face[:, None], [[1.0, 0.25, 0.2]], [[0.2, 0.9, 0.3]]).astype(np.float32)
    contrast = np.where(on_left_face, 1.0, 0.3).astype(np.float32)
    left = np.clip(tint[None] * (150.0 + contrast[None, :, None] * t[..., None]), 0, 255).astype(np.uint8)
    # x_r = x_l − d0 + slope · |x_l − ridge_x|: on the left face x_l = (x_r + d0 − slope · ridge_x) / (1 − slope)
    x_r = x
    x_on_left = (x_r + d0 - slope * ridge_x) / (1.0 - slope)
    x_on_right = (x_r + d0 + slope * ridge_x) / (1.0 + slope)
    x_l = np.where(x_on_left < ridge_x, x_on_left, x_on_right).astype(np.float32)
    map_x = np.repeat(x_l[None, :], h, axis=0)
    map_y = np.repeat(np.arange(h, dtype=np.float32)[:, None], w, axis=1)
    right = cv2.remap(left, map_x, map_y, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    return left, right, d0 - slope * np.abs(x - ridge_x)


def test_a_window_of_two_faces_gets_the_least_squares_plane_of_both_not_the_textured_ones():
    """One plane fitted to a window of two faces follows the face with more contrast (the fit weighs
    pixels by their gradients); with the faces weighed by their area (``_faces`` splits the window by
    colour, ``_balanced`` scales each face's weights) the window's plane is the least-squares plane of
    the disparity over all its pixels, as the renderer's truth of a surface is."""
    left, right, d_true = _ridge_pair()
    box = (190, 20, 270, 76)
    xs = np.arange(box[0], box[2])
    ls_slope, ls_at_centre = np.polyfit(xs - 230.0, d_true[xs], 1)
    pair = stereo_match._pair(left, right)
    alone = stereo_match._refine_plane(pair, *box, None, 38.0)
    assert abs(alone.at(230.0, 48.0) - ls_at_centre) > 0.8  # the red face's plane, read at the ridge
    d, _ = match_boxes(left, right, [box], disparity_range_px=(10.0, 80.0))
    assert abs(d[0] - ls_at_centre) < 0.15, (d, ls_at_centre, alone)


def test_a_window_of_two_colours_holds_two_faces_and_one_of_one_flat_colour_none():
    """``_faces`` splits a window by colour (Otsu's threshold on the colours' principal axis) into its
    connected parts, the same way every time, and no face crosses from one colour to the other; a
    window of one flat colour has nothing to split."""
    rng = np.random.default_rng(0)
    rgb = np.empty((40, 60, 3), np.uint8)
    rgb[:, :25] = np.clip(rng.normal([60, 40, 40], 5, (40, 25, 3)), 0, 255)
    rgb[:, 25:] = np.clip(rng.normal([200, 120, 110], 5, (40, 35, 3)), 0, 255)
    pair = stereo_match._pair(rgb, rgb)
    labels, step = stereo_match._faces(pair, 0, 0, 60, 40, None)
    assert step == 1 and labels.shape == (40, 60)
    # no face holds both colours (each colour's own noise may split it again: FACE_DEPTH levels)
    assert not set(np.unique(labels[:, :25])) & set(np.unique(labels[:, 25:]))
    assert labels.min() >= 1
    again, _ = stereo_match._faces(pair, 0, 0, 60, 40, None)
    assert np.array_equal(labels, again)
    flat = np.full((40, 60, 3), 128, np.uint8)
    assert stereo_match._faces(stereo_match._pair(flat, flat), 0, 0, 60, 40, None) is None


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), h=st.integers(8, 90), w=st.integers(8, 90), blobs=st.integers(1, 4))
def test_faces_label_only_the_masks_pixels_and_the_same_way_every_time(seed, h, w, blobs):
    """On any image and mask, ``_faces`` labels the mask's pixels (on its grid) and nothing else, each
    label ≥ 1, and gives the same labels twice."""
    rng = np.random.default_rng(seed)
    rgb = np.clip(rng.normal(128, 60, (100, 100, 3)), 0, 255).astype(np.uint8)
    for _ in range(blobs):  # flat patches of a colour each, as a rendered block's faces
        y, x = rng.integers(0, 90, 2)
        rgb[y : y + rng.integers(5, 40), x : x + rng.integers(5, 40)] = rng.integers(0, 255, 3)
    mask = rng.random((100, 100)) < 0.8
    pair = stereo_match._pair(rgb, rgb)
    out = stereo_match._faces(pair, 5, 5, 5 + w, 5 + h, mask)
    if out is None:
        return
    labels, step = out
    inside = mask[5 : 5 + h : step, 5 : 5 + w : step]
    assert labels.shape == inside.shape
    assert np.array_equal(labels > 0, inside)
    again, _ = stereo_match._faces(pair, 5, 5, 5 + w, 5 + h, mask)
    assert np.array_equal(labels, again)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31), n_groups=st.integers(2, 5))
def test_balanced_weights_give_each_face_its_share_of_the_pixels(seed, n_groups):
    """Rescaled by ``_balanced``, each face's share of the fit's information (weight · gradient²) is its
    share of the pixels, where no face needs more than ``FACE_MAX_SCALE``."""
    rng = np.random.default_rng(seed)
    group = rng.integers(1, n_groups + 1, 400)
    # the faces' contrasts differ by at most 2× in gradient, 4× in information: no clip
    g = rng.normal(0.0, 1.0, (400, 3)) * rng.uniform(1.0, 2.0, n_groups + 1)[group][:, None]
    weight = rng.uniform(0.5, 1.0, (400, 3))
    out = stereo_match._balanced(weight, g, group)
    info = (out * g * g).sum(axis=1)
    for k in np.unique(group):
        share_info = info[group == k].sum() / info.sum()
        share_px = np.mean(group == k)
        assert share_info == pytest.approx(share_px, rel=1e-4)
