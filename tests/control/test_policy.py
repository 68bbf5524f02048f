"""The temporal policy, on an injected timeline (frames at 30 Hz unless a test says otherwise).

Proposals are built directly with h_visible = 100 mm so that u, v, r below read as fractions of it;
defaults: ring 0.5 ± 0.1, tolerance 0.3, hysteresis 0.5 (pan exits at 0.15, zoom out exits at 0.55).
"""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from ravencam.config.policy import PolicyConfig
from ravencam.config.rules import ControlRules
from ravencam.control import CameraPolicy, Limit, Observation, Proposal

DT = 1 / 30


def P(u=0.0, v=0.0, r=0.5, n=2, depth=300.0, zoom="none", tilt="none", pan="none"):
    return Proposal(
        zoom=zoom,
        tilt=tilt,
        pan=pan,
        n_objects=n,
        centroid_uv_mm=(100 * u, 100 * v),
        mean_radius_mm=100 * r,
        h_visible_mm=100.0,
        nearest_depth_mm=depth,
    )


def run(policy, values, start=0.0, dt=DT, objects=()):
    """Feed (u, v, r) triples at a fixed frame rate; return the decisions."""
    out = []
    for k, (u, v, r) in enumerate(values):
        t = start + k * dt
        out.append(policy.step(Observation(t, P(u, v, r), objects), t))
    return out


def quick(**kw):
    base = dict(
        smoothing_tau_s=0.0, min_dwell_s=0.0, max_command_rate_hz=1000.0, expected=(), min_reversal_s=0.0
    )
    base.update(kw)
    return CameraPolicy(PolicyConfig(**base))


def test_policy_off_passes_the_frame_proposal_through():
    pol = CameraPolicy(PolicyConfig(enabled=False))
    d = pol.step(Observation(0.0, P(zoom="in", pan="left")), 10.0)  # even stale: the paper had no such check
    assert (d.zoom, d.tilt, d.pan) == ("in", "none", "left")


def test_hysteresis_keeps_a_started_pan_going_until_well_inside():
    pol = quick()
    pans = [
        d.pan
        for d in run(pol, [(0.35, 0, 0.5), (0.2, 0, 0.5), (0.16, 0, 0.5), (0.14, 0, 0.5), (0.2, 0, 0.5)])
    ]
    assert pans == ["right", "right", "right", "none", "none"]  # 0.2 after stopping does not restart
    pol = quick(hysteresis=0.0)
    assert [d.pan for d in run(pol, [(0.35, 0, 0.5), (0.2, 0, 0.5)])] == ["right", "none"]


def test_zoom_hysteresis_both_ways():
    pol = quick()
    zooms = [
        d.zoom
        for d in run(
            pol, [(0, 0, 0.61), (0, 0, 0.56), (0, 0, 0.54), (0, 0, 0.39), (0, 0, 0.44), (0, 0, 0.46)]
        )
    ]
    assert zooms == ["out", "out", "none", "in", "in", "none"]


def test_dwell_ignores_a_one_frame_spike_and_a_reversal_stops_first():
    pol = quick(min_dwell_s=0.1)
    spike = [d.pan for d in run(pol, [(0, 0, 0.5), (0.5, 0, 0.5), (0, 0, 0.5), (0, 0, 0.5)])]
    assert spike == ["none"] * 4
    pol = quick(min_dwell_s=0.1)
    frames = [(0.5, 0, 0.5)] * 5 + [(-0.5, 0, 0.5)] * 5
    pans = [d.pan for d in run(pol, frames)]
    # right after 0.1 s (frame 3 at 0.1 s), then left only after its own 0.1 s of dwell: no instant reversal
    assert pans == ["none", "none", "none", "right", "right", "none", "none", "none", "left", "left"]


def test_a_zoom_out_to_keep_an_object_in_view_or_find_one_does_not_wait_its_dwell():
    pol = quick(min_dwell_s=0.1)
    at_edge = (("red_block", 0.9, 0.0),)
    assert pol.step(Observation(0.0, P(r=0.5, n=1), at_edge), 0.0).zoom == "out"  # the edge guard, at once
    pol = quick(min_dwell_s=0.1, expected=("left_grasper",), lost_after_s=0.0)
    d = pol.step(Observation(0.0, P(r=0.5, n=1), (("red_block", 0.0, 0.0),)), 0.0)
    assert d.zoom == "out" and "zoom out 2 steps to find left_grasper" in d.reason
    pol = quick(min_dwell_s=0.1)  # a zoom out the radius asks for still waits
    assert [d.zoom for d in run(pol, [(0, 0, 0.9)] * 5)] == ["none"] * 3 + ["out"] * 2


def test_smoothing_damps_a_single_outlier():
    pol = CameraPolicy(PolicyConfig(smoothing_tau_s=0.15, min_dwell_s=0.0, max_command_rate_hz=1000))
    ds = run(pol, [(0, 0, 0.5)] * 30 + [(1.0, 0, 0.5)])
    alpha = 1 - math.exp(-(1 / 30) / 0.15)  # ≈ 0.199
    assert ds[-1].smoothed[0] == pytest.approx(alpha)
    assert ds[-1].pan == "none"


def test_command_rate_limit():
    pol = quick(max_command_rate_hz=5.0)
    ds = run(pol, [(0.5, 0, 0.5)] * 30)  # one second of frames wanting to pan
    sent = [k for k, d in enumerate(ds) if d.commands]
    assert len(sent) == 5 and sent[0] == 0
    assert "rate limit 5 Hz" in ds[1].reason


def test_motion_budget_per_minute():
    pol = quick(max_moves_per_minute=3)
    ds = run(pol, [(0.5, 0, 0.5)] * 10, dt=1.0)
    assert sum(bool(d.commands) for d in ds) == 3
    assert "motion budget 3/min spent" in ds[5].reason
    later = run(pol, [(0.5, 0, 0.5)], start=61.0)
    assert later[0].commands == "R"


def test_hold_on_stale_perception_and_too_few_objects():
    pol = quick()
    d = pol.step(Observation(0.0, P(0.5, 0, 0.5)), 0.6)
    assert d.commands == "" and d.reason == "hold: perception is 0.60 s old > 0.50 s"
    d = pol.step(Observation(1.0, P(0.5, 0, 0.5, n=1)), 1.0)
    assert d.commands == "R"
    pol = CameraPolicy(PolicyConfig(min_objects=2, smoothing_tau_s=0, min_dwell_s=0, expected=()))
    d = pol.step(
        Observation(
            1.0,
            Proposal(
                n_objects=1, centroid_uv_mm=(50, 0), mean_radius_mm=0, h_visible_mm=100, nearest_depth_mm=300
            ),
        ),
        1.0,
    )
    assert d.commands == "" and d.reason == "hold: 1 objects < 2"


def test_hold_when_the_detection_behind_an_object_is_old_move_when_it_is_tracked_fresh():
    """The stale rule looks at each object's detection, not at the frame: a fresh frame whose objects
    come from an old detection holds unless tracking vouches for them (good quality, not too old)."""
    objs = (("left_grasper", 0.1, 0.0), ("red_block", 0.4, 0.0))
    pol = quick(stale_after_s=0.5, track_min_quality=0.5, track_max_age_s=2.0)
    # the frame is new (age 0), the block's detection 0.7 s old and its track poor: hold
    d = pol.step(Observation(1.0, P(0.5, 0, 0.5), objs, (0.1, 0.7), (0.9, 0.3)), 1.0)
    assert d.commands == ""
    assert d.reason == (
        "hold: the detection behind red_block is 0.70 s old > 0.50 s and its tracking quality 0.30 < 0.50"
    )
    # the same detection age, tracked well: the object counts, the camera moves
    d = pol.step(Observation(1.1, P(0.5, 0, 0.5), objs, (0.2, 0.8), (0.9, 0.8)), 1.1)
    assert d.commands == "R"
    # tracked well but for too long
    d = pol.step(Observation(3.0, P(0.5, 0, 0.5), objs, (0.1, 2.2), (0.9, 0.9)), 3.0)
    assert d.commands == "" and d.reason == (
        "hold: the detection behind red_block is 2.20 s old > 2.00 s (policy.track_max_age_s)"
    )
    # the frame's own age counts too: 0.3 s in the loop + 0.3 s since the detection
    pol = quick(stale_after_s=0.5, track_min_quality=0.5)
    d = pol.step(Observation(1.0, P(0.5, 0, 0.5), objs, (0.3, 0.3), (0.2, 0.2)), 1.3)
    assert d.commands == "" and "is 0.60 s old > 0.50 s" in d.reason
    # fresh detections: moves whatever the quality
    d = pol.step(Observation(2.0, P(0.5, 0, 0.5), objs, (0.1, 0.1), (0.2, 0.2)), 2.0)
    assert d.commands == "R"


def test_zoom_in_guard_holds_inside_the_policy():
    pol = CameraPolicy(
        PolicyConfig(smoothing_tau_s=0, min_dwell_s=0, expected=()), ControlRules(min_working_distance_mm=100)
    )
    d = pol.step(Observation(0.0, P(0, 0, 0.1, depth=104.0)), 0.0)
    assert d.zoom == "none" and "minimum working distance" in d.reason


def test_lost_object_recovery_zooms_out_toward_where_it_left_then_forgets():
    pol = quick(lost_after_s=0.2, recovery_max_moves=4, max_command_rate_hz=10)
    seen = (("red_block", 0.9, 0.1),)  # near the right edge
    t = 0.0
    pol.step(Observation(t, P(0, 0, 0.5, n=1), seen), t)
    decisions = []
    for k in range(1, 40):  # the block is gone: nothing in view
        t = k * DT
        decisions.append(pol.step(Observation(t, Proposal(), ()), t))
    assert pol.lost_labels == ("red_block",)
    early = [d for d in decisions if d.commands][:1]
    assert early and early[0].zoom == "out" and early[0].pan == "right"
    first_move_t = (decisions.index(early[0]) + 1) * DT
    assert first_move_t >= 0.2 - 1e-9
    # recovery_max_moves: 4 steps, two a command (the object is out of view: the long zoom out)
    assert [d.commands for d in decisions if d.commands] == ["OOR", "OOR"]
    assert decisions[-1].reason == "hold: lost objects not found"
    assert "recover: looking for red_block; zoom out 2 steps" in early[0].reason
    t += DT
    pol.step(Observation(t, P(0, 0, 0.5, n=1), (("red_block", 0.5, 0.1),)), t)
    assert pol.lost_labels == ()


def test_an_object_leaving_mid_view_is_not_searched_for():
    pol = quick(lost_after_s=0.0)
    pol.step(Observation(0.0, P(n=2), (("red_block", 0.1, 0.1), ("green_block", 0.2, 0.0))), 0.0)
    d = pol.step(Observation(DT, P(n=1), (("green_block", 0.2, 0.0),)), DT)  # occluded in the middle
    assert pol.lost_labels == () and d.zoom == "none"


def test_with_others_in_view_a_lost_object_only_zooms_out():
    pol = quick(lost_after_s=0.0)
    pol.step(Observation(0.0, P(n=2), (("red_block", -0.95, 0.0), ("green_block", 0.0, 0.0))), 0.0)
    d = pol.step(Observation(DT, P(n=1), (("green_block", 0.0, 0.0),)), DT)
    assert (d.zoom, d.pan) == ("out", "none") and "find red_block" in d.reason


def test_no_pan_or_tilt_turns_the_view_away_from_where_a_lost_object_left():
    pol = quick(lost_after_s=10.0)  # not yet searched for: only the veto acts
    both = (("left_grasper", -0.95, -0.9), ("right_grasper", 0.4, 0.4))
    pol.step(Observation(0.0, P(n=2), both), 0.0)
    # the left grasper left at the top left (image y down); the right one alone pulls the view right
    # and down (the proposal's v is up)
    d = pol.step(Observation(DT, P(u=0.6, v=-0.6, n=1), both[1:]), DT)
    assert (d.pan, d.tilt) == ("none", "none")
    assert "pan right held: left_grasper left the view on the other side" in d.reason
    assert "tilt down held: left_grasper left the view on the other side" in d.reason
    d = pol.step(Observation(2 * DT, P(u=-0.6, v=0.6, n=1), both[1:]), 2 * DT)  # toward it: allowed
    assert (d.pan, d.tilt) == ("left", "up")
    gave_up = quick(lost_after_s=10.0, recovery_max_moves=0)  # a search that has given up vetoes nothing
    gave_up.step(Observation(0.0, P(n=2), both), 0.0)
    d = gave_up.step(Observation(DT, P(u=0.6, v=-0.6, n=1), both[1:]), DT)
    assert (d.pan, d.tilt) == ("right", "down")
    back = (("left_grasper", -0.5, -0.5), both[1])
    pol.step(Observation(3 * DT, P(u=0.6, v=-0.6, n=2), back), 3 * DT)  # back in view: no veto
    d = pol.step(Observation(4 * DT, P(u=0.6, v=-0.6, n=2), back), 4 * DT)
    assert (d.pan, d.tilt) == ("right", "down")


def test_an_object_far_out_or_cut_by_the_border_zooms_out_two_steps_in_one_command():
    def edge_decision(x, **kw):
        return quick(**kw).step(Observation(0.0, P(r=0.5, n=1), (("left_grasper", x, 0.0),)), 0.0)

    near = edge_decision(0.85)  # beyond the 0.8 line, well in view: one step
    assert (near.zoom, near.zoom_steps, near.commands) == ("out", 1, "O")
    assert "left_grasper at 0.85 of the half view > 0.80: zoom out to keep it in view" in near.reason
    far = edge_decision(0.92)
    assert (far.zoom_steps, far.commands) == (2, "OO")
    assert "at 0.92 of the half view > 0.80: zoom out 2 steps to keep it in view" in far.reason
    cut = edge_decision(-1.0)  # the loop places an object that one eye sees cut at the border
    assert cut.commands == "OO" and "left_grasper cut by the border: zoom out 2 steps" in cut.reason
    assert edge_decision(-1.0, far_zoom_out_steps=3).commands == "OOO"
    assert edge_decision(-1.0, far_zoom_out_steps=1).commands == "O"  # as every other move
    # the steps go in one command frame: the rate limit counts it once
    pol = quick(max_command_rate_hz=5.0)
    cut_obj = (("left_grasper", 1.0, 0.0),)
    sent = [pol.step(Observation(t, P(r=0.5, n=1), cut_obj), t).commands for t in (0.0, 0.1, 0.2)]
    assert sent == ["OO", "", "OO"]
    # a search for a grasper not in view at all takes the long zoom out too (it is out of view already),
    # within the search's budget: recovery_max_moves 3 is two steps, then one
    pol = quick(expected=("left_grasper",), lost_after_s=0.0, recovery_max_moves=3)
    alone = (("red_block", 0.0, 0.0),)
    d = pol.step(Observation(0.0, P(r=0.5, n=1), alone), 0.0)
    assert d.commands == "OO" and "zoom out 2 steps to find left_grasper" in d.reason
    d = pol.step(Observation(DT, P(r=0.5, n=1), alone), DT)
    assert d.commands == "O" and d.reason.endswith("zoom out to find left_grasper")
    assert pol.step(Observation(2 * DT, P(r=0.5, n=1), alone), 2 * DT).commands == ""  # given up
    pol = quick(expected=("left_grasper",), lost_after_s=0.0, far_zoom_out_steps=1)
    assert pol.step(Observation(0.0, P(r=0.5, n=1), alone), 0.0).commands == "O"  # one step, as asked


AT_ZOOM_END = {"O": Limit(0, "it would clamp at actuator_min (limits: actuator_min)")}


def test_a_move_that_would_clamp_is_not_decided_and_spends_no_rate_slot_budget_or_search():
    # the camera at the end of its zoom, a grasper cut by the border: the keep-in-view zoom out is
    # wanted on every frame and cannot go; it must not use up the slots and the budget a pan needs
    pol = quick(max_command_rate_hz=5.0, max_moves_per_minute=5)
    cut = (("left_grasper", -1.0, 0.0),)
    ds = [
        pol.step(Observation(t, P(r=0.5, n=1), cut, limits=AT_ZOOM_END), t)
        for t in [k * 0.1 for k in range(100)]
    ]
    assert all(d.commands == "" for d in ds)
    assert ds[0].at_limit == "zoom out ×2 not sent: it would clamp at actuator_min (limits: actuator_min)"
    assert "left_grasper cut by the border: zoom out 2 steps to keep it in view" in ds[0].reason
    assert "rate limit" not in ds[-1].reason and "motion budget" not in ds[-1].reason
    # the centroid moves left (toward the cut grasper): the pan goes at once, the zoom out still left out
    d = pol.step(Observation(10.0, P(u=-0.5, r=0.5, n=1), cut, limits=AT_ZOOM_END), 10.0)
    assert d.commands == "L" and d.at_limit.startswith("zoom out ×2 not sent")
    # one step before the end: one of the two goes, and the rest is said
    one_left = {"O": Limit(1, "it would clamp at actuator_min (limits: …)")}
    d = quick().step(Observation(0.0, P(r=0.5, n=1), cut, limits=one_left), 0.0)
    assert (d.commands, d.zoom_steps) == ("O", 1)
    assert d.at_limit == "zoom out ×2 not sent: it would clamp at actuator_min (limits: …); zoom out ×1 sent"
    # a search for a missing grasper at the zoom's end spends nothing of its budget
    pol = quick(expected=("left_grasper",), lost_after_s=0.0, recovery_max_moves=3)
    alone = (("red_block", 0.0, 0.0),)
    for k in range(20):
        assert pol.step(Observation(k * DT, P(r=0.5, n=1), alone, limits=AT_ZOOM_END), k * DT).commands == ""
    d = pol.step(Observation(1.0, P(r=0.5, n=1), alone), 1.0)  # the zoom free again: the search goes on
    assert d.commands == "OO" and "zoom out 2 steps to find left_grasper" in d.reason
    # with the policy off (the paper's rules) a move at its limit is left out too
    off = CameraPolicy(PolicyConfig(enabled=False))
    d = off.step(Observation(0.0, P(zoom="out", pan="left"), limits=AT_ZOOM_END), 0.0)
    assert d.commands == "L" and d.at_limit.startswith("zoom out ×1 not sent")


def test_far_zoom_out_steps_is_checked():
    with pytest.raises(ValueError, match="far_zoom_out_steps"):
        PolicyConfig(far_zoom_out_steps=0)


def test_no_pan_or_tilt_pushes_an_object_at_the_edge_further_out():
    pol = quick()
    # a grasper at the bottom left, beyond the 0.8 line; the others above pull the view up and right
    objects = (("left_grasper", -0.85, 0.9), ("red_block", 0.3, -0.5))
    d = pol.step(Observation(0.0, P(u=0.5, v=0.5, r=0.5, n=2), objects), 0.0)
    assert (d.zoom, d.pan, d.tilt) == ("out", "none", "none")
    assert "tilt up held: left_grasper at the edge would leave the view" in d.reason
    assert "pan right held: left_grasper at the edge would leave the view" in d.reason
    d = pol.step(Observation(DT, P(u=-0.5, v=-0.5, r=0.5, n=2), objects), DT)  # toward it: allowed
    assert (d.pan, d.tilt) == ("left", "down")


def test_reset_forgets_state():
    pol = quick()
    run(pol, [(0.35, 0, 0.5)])
    pol.reset()
    assert [d.pan for d in run(pol, [(0.2, 0, 0.5)], start=1.0)] == ["none"]


def test_a_missing_expected_grasper_is_looked_for_then_given_up():
    pol = quick(expected=("left_grasper", "right_grasper"), lost_after_s=0.2, recovery_max_moves=3)
    seen = (("left_grasper", -0.3, 0.0), ("red_block", 0.1, 0.2))
    ds = [pol.step(Observation(k * DT, P(n=2), seen), k * DT) for k in range(30)]
    zooms = [d.zoom for d in ds]
    assert zooms[:6] == ["none"] * 6  # 0.2 s before it counts as missing
    assert [d.commands for d in ds if d.commands] == ["OO", "O"]  # 3 steps: the budget
    assert "zoom out 2 steps to find right_grasper" in ds[6].reason
    both = seen + (("right_grasper", 0.4, 0.0),)
    pol.step(Observation(1.0, P(n=3), both), 1.0)
    assert pol.lost_labels == ()


def test_no_zoom_in_while_an_expected_grasper_is_missing():
    pol = quick(expected=("left_grasper", "right_grasper"), lost_after_s=10.0)
    d = pol.step(Observation(0.0, P(0, 0, 0.2), (("left_grasper", 0.0, 0.0),)), 0.0)
    assert d.zoom == "none" and "zoom in held: right_grasper not in view" in d.reason
    both = (("left_grasper", -0.1, 0.0), ("right_grasper", 0.1, 0.0))
    assert pol.step(Observation(0.1, P(0, 0, 0.2), both), 0.1).zoom == "in"


def test_no_reversal_within_min_reversal_s_except_zooming_out():
    pol = quick(min_reversal_s=2.0, hysteresis=0.0)
    assert run(pol, [(0.5, 0, 0.5)])[0].pan == "right"
    later = [pol.step(Observation(t, P(-0.5, 0, 0.5)), t) for t in (0.5, 1.5, 2.1)]
    assert [d.pan for d in later] == ["none", "none", "left"]
    pol = quick(min_reversal_s=2.0, hysteresis=0.0)
    assert pol.step(Observation(0.0, P(0, 0, 0.2)), 0.0).zoom == "in"
    assert pol.step(Observation(0.5, P(0, 0, 0.8)), 0.5).zoom == "out"  # the safe way is never held


def test_expected_classes_must_be_known():
    from pydantic import ValidationError

    from ravencam.config import Settings

    with pytest.raises(ValidationError, match=r"policy.expected names unknown classes \['scalpel'\]"):
        Settings(policy=PolicyConfig(expected=("scalpel",)))


_MOVES = {"zoom": ("none", "in", "out"), "tilt": ("none", "up", "down"), "pan": ("none", "left", "right")}


@given(
    zoom=st.sampled_from(_MOVES["zoom"]),
    tilt=st.sampled_from(_MOVES["tilt"]),
    pan=st.sampled_from(_MOVES["pan"]),
    zoom_steps=st.integers(1, 4),
    limits=st.dictionaries(st.sampled_from("IOUDLR"), st.integers(0, 4), max_size=6),
)
def test_no_move_left_in_a_decision_would_clamp_and_what_was_left_out_is_said(
    zoom, tilt, pan, zoom_steps, limits
):
    from ravencam.control.policy import PolicyDecision, within_limits

    decision = PolicyDecision(zoom, tilt, pan, "r", zoom_steps=zoom_steps if zoom != "none" else 1)
    out = within_limits(decision, {k: Limit(v, f"it would clamp at {k}") for k, v in limits.items()})
    wanted = decision.commands
    for letter in set(out.commands):
        assert out.commands.count(letter) <= limits.get(letter, 99)  # none beyond the steps that fit
        assert letter in wanted
    cut = [m for m in dict.fromkeys(wanted) if wanted.count(m) > limits.get(m, 99)]
    assert sorted(m for m in dict.fromkeys(wanted) if out.commands.count(m) < wanted.count(m)) == sorted(cut)
    assert bool(out.at_limit) == bool(cut) and all(f"clamp at {m}" in out.at_limit for m in cut)
    assert out.reason == "r" and (out.commands == wanted) == (not cut)
