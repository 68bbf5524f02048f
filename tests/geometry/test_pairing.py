import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ravencam.config import DEFAULT_CLASSES, PairingConfig, StereoCamera
from ravencam.errors import InputError
from ravencam.geometry import Detection, pair_stereo, pairing

CAM = StereoCamera()
PAPER = PairingConfig(strategy="paper")


def det(label, cx, cy, w=40.0, h=30.0, score=0.9, point=None):
    return Detection(label, score, (cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2), point)


def pairs_of(result):
    return [(p.left, p.right, p.label) for p in result.pairs]


def reasons(result):
    return {(u.eye, u.index): u.reason for u in result.unmatched}


def test_simple_scene_pairs_each_object_with_itself():
    left = [det("red_block", 600, 400), det("left_grasper", 300, 350), det("green_block", 800, 420)]
    right = [det("left_grasper", 180, 352), det("green_block", 690, 421), det("red_block", 480, 401)]
    for cfg in (PairingConfig(), PAPER):
        got = pair_stereo(left, right, CAM, DEFAULT_CLASSES, cfg)
        assert pairs_of(got) == [(0, 2, "red_block"), (1, 0, "left_grasper"), (2, 1, "green_block")]
        assert got.unmatched == ()


def test_optimal_survives_a_missed_detection_where_paper_order_breaks():
    # The right eye missed the leftmost block: in-order pairing shifts every pair by one.
    left = [det("red_block", 300, 400), det("red_block", 600, 300), det("red_block", 900, 500)]
    right = [det("red_block", 500, 301), det("red_block", 800, 499)]
    opt = pair_stereo(left, right, CAM, DEFAULT_CLASSES)
    assert pairs_of(opt) == [(1, 0, "red_block"), (2, 1, "red_block")]
    assert reasons(opt) == {("left", 0): "no_candidate"}
    paper = pair_stereo(left, right, CAM, DEFAULT_CLASSES, PAPER)
    assert pairs_of(paper) == []
    assert reasons(paper) == {
        ("left", 0): "row_mismatch",
        ("right", 0): "row_mismatch",
        ("left", 1): "row_mismatch",
        ("right", 1): "row_mismatch",
        ("left", 2): "no_partner",
    }


def test_paper_drops_class_mismatch():
    got = pair_stereo(
        [det("red_block", 600, 400)], [det("green_block", 500, 400)], CAM, DEFAULT_CLASSES, PAPER
    )
    assert pairs_of(got) == [] and set(reasons(got).values()) == {"class_mismatch"}


def test_optimal_pairs_a_swapped_grasper_label_within_the_group_and_keeps_the_likelier_label():
    left = [det("left_grasper", 400, 350, score=0.95)]
    right = [det("right_grasper", 300, 352, score=0.6)]
    got = pair_stereo(left, right, CAM, DEFAULT_CLASSES)
    assert pairs_of(got) == [(0, 0, "left_grasper")]


def test_never_pairs_across_groups_or_rows_or_with_wrong_disparity():
    left = [det("red_block", 600, 400)]
    cases = {
        "group": [det("left_grasper", 500, 400)],
        "row": [det("red_block", 500, 421)],  # 21 px > 20 px
        "negative disparity": [det("red_block", 610, 400)],
        "too far": [det("red_block", 599, 400)],  # 1 px → 44 m
    }
    for name, right in cases.items():
        got = pair_stereo(left, right, CAM, DEFAULT_CLASSES)
        assert got.pairs == (), name
        assert reasons(got) == {("left", 0): "no_candidate", ("right", 0): "no_candidate"}, name
    # 1050 px of disparity → 42 mm, nearer than min_depth_mm = 50
    for name, (lx, rx) in {"too near": (1100, 50)}.items():
        got = pair_stereo(
            [det("red_block", lx, 400, w=10)], [det("red_block", rx, 400, w=10)], CAM, DEFAULT_CLASSES
        )
        assert got.pairs == (), name
        assert reasons(got) == {("left", 0): "no_candidate", ("right", 0): "no_candidate"}, name


def test_row_tolerance_boundary_is_inclusive():
    got = pair_stereo([det("red_block", 600, 400)], [det("red_block", 500, 420)], CAM, DEFAULT_CLASSES)
    assert len(got.pairs) == 1


def test_truncated_box_is_not_paired_unless_it_carries_a_point():
    left = [Detection("left_grasper", 0.9, (0, 300, 300, 400))]
    right = [Detection("left_grasper", 0.9, (0, 300, 200, 400))]
    got = pair_stereo(left, right, CAM, DEFAULT_CLASSES)
    assert got.pairs == () and set(reasons(got).values()) == {"truncated"}
    left = [Detection("left_grasper", 0.9, (0, 300, 300, 400), point=(290, 390))]
    right = [Detection("left_grasper", 0.9, (0, 300, 200, 400), point=(190, 391))]
    got = pair_stereo(left, right, CAM, DEFAULT_CLASSES)
    assert got.pairs[0].left_px == (290, 390)
    # the paper paired box centres regardless
    got = pair_stereo(
        [Detection("left_grasper", 0.9, (0, 300, 300, 400))],
        [Detection("left_grasper", 0.9, (0, 300, 200, 400))],
        CAM,
        DEFAULT_CLASSES,
        PairingConfig(strategy="paper", use_truncated=True),
    )
    assert len(got.pairs) == 1


def test_empty_eyes():
    got = pair_stereo([], [det("red_block", 500, 400)], CAM, DEFAULT_CLASSES)
    assert got.pairs == () and reasons(got) == {("right", 0): "no_candidate"}
    assert pair_stereo([], [], CAM, DEFAULT_CLASSES).unmatched == ()


def test_display_names_are_accepted():
    got = pair_stereo([det("Red Block", 600, 400)], [det("red_block", 500, 400)], CAM, DEFAULT_CLASSES, PAPER)
    assert len(got.pairs) == 1


scene = st.lists(
    st.tuples(
        st.sampled_from(DEFAULT_CLASSES.ids),
        st.floats(100, 1100),
        st.floats(50, 650),
        st.floats(20, 200),
        st.booleans(),
        st.floats(-3, 3),
    ),
    min_size=0,
    max_size=8,
)


def _content(result, left, right):
    return sorted((left[p.left], right[p.right], p.label) for p in result.pairs)


@settings(max_examples=200, derandomize=True, deadline=None)
@given(objs=scene, perm_seed=st.integers(0, 2**32 - 1), strategy=st.sampled_from(["optimal", "paper"]))
def test_pairing_is_invariant_to_the_order_of_detections(objs, perm_seed, strategy):
    left = [det(lab, x, y) for lab, x, y, disp, seen, dy in objs]
    right = [det(lab, x - disp, y + dy) for lab, x, y, disp, seen, dy in objs if seen]
    cfg = PairingConfig(strategy=strategy)
    base = pair_stereo(left, right, CAM, DEFAULT_CLASSES, cfg)
    rng = np.random.default_rng(perm_seed)
    pl, pr = rng.permutation(len(left)), rng.permutation(len(right))
    left2, right2 = [left[i] for i in pl], [right[j] for j in pr]
    shuffled = pair_stereo(left2, right2, CAM, DEFAULT_CLASSES, cfg)
    key = lambda d: (d.label, d.box)  # noqa: E731
    a = sorted((key(left[p.left]), key(right[p.right])) for p in base.pairs)
    b = sorted((key(left2[p.left]), key(right2[p.right])) for p in shuffled.pairs)
    assert a == b
    # every detection is either paired or reported, exactly once
    assert len(base.pairs) * 2 + len(base.unmatched) == len(left) + len(right)


def test_detections_at_the_same_point_pair_the_same_whatever_their_order():
    left = [det("red_block", 600, 400), det("green_block", 600, 400)]
    right = [det("red_block", 500, 400), det("green_block", 500, 400)]
    for cfg in (PairingConfig(), PAPER):
        a = pair_stereo(left, right, CAM, DEFAULT_CLASSES, cfg)
        b = pair_stereo(left[::-1], right[::-1], CAM, DEFAULT_CLASSES, cfg)
        assert (
            sorted(p.label for p in a.pairs)
            == sorted(p.label for p in b.pairs)
            == ["green_block", "red_block"]
        )
        assert all(left[p.left].label == right[p.right].label for p in a.pairs)


# --- many detections: a cap, and memory linear in the candidates -----------------------------------------


def crowd(n, seed=0, labels=("left_grasper", "right_grasper", "red_block", "green_block")):
    """``n`` objects per eye spread over the image, each seen in both eyes (disparity 110–300 px)."""
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(420, 1130, n), rng.uniform(80, 640, n)
    disp, dy = rng.uniform(110, 300, n), rng.normal(0, 2, n)
    left = [det(labels[k % len(labels)], x[k], y[k]) for k in range(n)]
    right = [det(labels[k % len(labels)], x[k] - disp[k], y[k] + dy[k]) for k in range(n)]
    order = rng.permutation(n)
    return left, [right[k] for k in order]


def test_more_detections_than_the_cap_are_refused_naming_the_setting():
    left, right = crowd(101)
    with pytest.raises(InputError) as err:
        pair_stereo(left, right, CAM, DEFAULT_CLASSES)
    assert str(err.value) == (
        "the left eye has 101 detections, more than pairing.max_detections_per_eye = 100 allows (pairing time "
        "grows with their square); raise the setting to pair them"
    )
    with pytest.raises(InputError, match=r"the right eye has 101 detections"):
        pair_stereo(left[:3], right, CAM, DEFAULT_CLASSES)
    got = pair_stereo(left, right, CAM, DEFAULT_CLASSES, PairingConfig(max_detections_per_eye=101))
    assert len(got.pairs) == 101


def _total(result, left, right, tol=20.0):
    return sum(
        abs(p.left_px[1] - p.right_px[1]) / tol + (left[p.left].label != right[p.right].label)
        for p in result.pairs
    )


def _solve(left, right, config, dense_max):
    """pair_stereo's optimal strategy with the dense/sparse switch at ``dense_max`` entries."""
    eyes = pairing._Eye.both(left, right, DEFAULT_CLASSES.codes(), CAM, config)
    lo, ro = pairing._canonical(*eyes)
    found, rest = pairing._pair_optimal(*eyes, lo, ro, CAM, config, dense_max=dense_max)
    return sorted(found), sorted(rest)


@settings(max_examples=120, derandomize=True, deadline=None)
@given(
    objs=scene,
    extra=st.lists(
        st.tuples(st.sampled_from(DEFAULT_CLASSES.ids), st.floats(100, 1100), st.floats(50, 650)), max_size=6
    ),
)
def test_the_sparse_solver_finds_as_many_pairs_at_the_same_cost_as_the_dense_one(objs, extra):
    left = [det(lab, x, y) for lab, x, y, disp, seen, dy in objs]
    right = [det(lab, x - disp, y + dy) for lab, x, y, disp, seen, dy in objs if seen]
    right += [det(lab, x, y) for lab, x, y in extra]  # clutter: competing candidates
    cfg = PairingConfig()
    dense_found, dense_rest = _solve(left, right, cfg, dense_max=10**12)
    sparse_found, sparse_rest = _solve(left, right, cfg, dense_max=0)
    assert len(sparse_found) == len(dense_found)

    def cost(found):
        return sum(
            abs(left[i].box_centre[1] - right[j].box_centre[1]) / 20 + (left[i].label != right[j].label)
            for i, j in found
        )

    assert cost(sparse_found) == pytest.approx(cost(dense_found), abs=1e-3)
    # the reasons differ only where equally good partners were chosen differently
    assert {r for _, _, r in sparse_rest} <= {"no_candidate", "not_assigned", "truncated"}
    assert len(sparse_rest) == len(dense_rest)


def test_pairing_many_detections_stays_below_one_dense_matrix_of_memory():
    import tracemalloc

    n = 3000
    left, right = crowd(n, seed=3)
    cfg = PairingConfig(max_detections_per_eye=n)
    tracemalloc.start()
    try:
        got = pair_stereo(left, right, CAM, DEFAULT_CLASSES, cfg)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    one_dense_matrix = n * n * 8  # the old code built several of these (dy, disparity, cost, feasible)
    assert peak < one_dense_matrix / 3, f"peak {peak / 2**20:.0f} MiB"
    assert len(got.pairs) == n  # every object is seen in both eyes and found
    assert all(left[p.left].label == right[p.right].label for p in got.pairs)
