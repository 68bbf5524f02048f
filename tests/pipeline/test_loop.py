"""The closed loop against the real driver and the arm simulator (in-process URL: no sleeps, short runs)."""

import time

import numpy as np
import pytest
from support.cameras import SMALL

from ravencam.config import Settings
from ravencam.geometry import StereoDetections
from ravencam.ibis import kinematics as kin
from ravencam.ibis.driver import ArmDriver
from ravencam.ibis.sim import ArmSimulator, close_url, serve_url
from ravencam.pipeline.drive import _Health
from ravencam.pipeline.loop import DriveLoop
from ravencam.pipeline.report import _health_rows
from ravencam.scene import truth_detections
from ravencam.sources import StereoFrame
from ravencam.sources.world import SimWorld


@pytest.fixture
def arm(request):
    sim = ArmSimulator("framed", reboot_delay_s=0.0)
    for letter in "I" * 20:  # away from the boot pose's joint limits
        sim.move(letter)
    url = serve_url(sim, f"loop-{request.node.name}")
    with ArmDriver(url) as driver:
        driver.wait_for_state()
        yield sim, driver
    close_url(url)  # the suite's guard (tests/conftest.py) fails a test that leaves it registered


def frames(world, sim, n):
    for i in range(n):
        t = time.monotonic()
        render, truth = world.render(i, kin.pose_of_joints(sim.joints))
        yield StereoFrame(render.left.image, render.right.image, t, i, "sim", truth)


def detect(frame):
    return truth_detections(frame.truth)


def settings_fast():
    # no dwell or smoothing, and a missing grasper is looked for at once: frames here come faster than 0.3 s
    return Settings(camera=SMALL).model_copy(
        update={
            "policy": Settings().policy.model_copy(
                update={"min_dwell_s": 0.0, "smoothing_tau_s": 0.0, "lost_after_s": 0.0}
            )
        }
    )


def test_shadow_proposes_and_logs_but_never_moves(arm):
    sim, driver = arm
    world = SimWorld.scenario("displaced", seed=3, frames=8, camera=SMALL, start="I" * 20)
    loop = DriveLoop(settings_fast(), driver, autonomy="shadow")
    records = [loop.step(f, detect) for f in frames(world, sim, 6)]
    assert any(r.decision.commands for r in records)  # it would move…
    assert all(r.sent == "" for r in records) and sim.executed == list("I" * 20)  # …but never does
    line = records[0].to_json()
    assert line["t_s"] == records[0].t_s and list(line)[0] == "t_s" and "proposal" in line
    assert (
        line["arm"]["joints"]["actuator_pos"] == sim.joints.actuator_pos and line["arm"]["firmware_ms"] >= 0
    )


def test_on_moves_the_arm_and_the_view_follows(arm):
    sim, driver = arm
    world = SimWorld.scenario("displaced", seed=3, frames=30, camera=SMALL, start="I" * 20)
    loop = DriveLoop(settings_fast(), driver, autonomy="on")
    sent = []
    for f in frames(world, sim, 12):
        rec = loop.step(f, detect)
        sent.append(rec.sent)
        driver.wait_for_state(newer_than_s=driver.clock.now())  # the move's effect is reported
    assert "".join(sent), "the displaced start must make the loop move"
    assert sim.executed[20:] == list("".join(sent))


def test_off_only_logs(arm):
    sim, driver = arm
    world = SimWorld.scenario("displaced", seed=3, frames=4, camera=SMALL, start="I" * 20)
    loop = DriveLoop(settings_fast(), driver, autonomy="off")
    rec = loop.step(next(frames(world, sim, 1)), detect)
    assert rec.analysis is None and rec.decision is None and rec.detections.left


def test_a_pressed_pedal_pauses_autonomy(arm):
    sim, driver = arm
    world = SimWorld.scenario("displaced", seed=3, frames=4, camera=SMALL, start="I" * 20)
    loop = DriveLoop(settings_fast(), driver, autonomy="on", pedal_pause_s=60.0)
    sim.press_pedals(0x10)  # pan left held
    driver.wait_for_state(newer_than_s=driver.clock.now())
    deadline = time.monotonic() + 2.0
    while not driver.state.pedals and time.monotonic() < deadline:
        driver.wait_for_state(newer_than_s=driver.clock.now())
    sim.press_pedals(0)
    rec = loop.step(next(frames(world, sim, 1)), detect)
    assert rec.refused == "a pedal is (or was just) pressed: autonomy paused" and rec.sent == ""


def test_no_pose_no_proposal():
    loop = DriveLoop(Settings(camera=SMALL), None, autonomy="on")
    empty = StereoFrame(np.zeros((180, 320, 3), np.uint8), np.zeros((180, 320, 3), np.uint8), 0.0, 0, "test")
    rec = loop.step(empty, lambda f: StereoDetections((), ()))
    assert rec.refused == "no arm state yet" and rec.analysis is None


def test_bad_autonomy():
    with pytest.raises(ValueError, match="autonomy must be on, shadow or off, got 'maybe'"):
        DriveLoop(Settings(), None, autonomy="maybe")


def test_an_object_one_eye_sees_cut_by_the_border_counts_as_at_the_edge(arm):
    from dataclasses import replace

    from ravencam.pipeline.frame import analyze_frame
    from ravencam.pipeline.loop import _normalised_objects

    sim, driver = arm
    world = SimWorld.scenario("displaced", seed=3, frames=4, camera=SMALL, start="I" * 20)
    frame = next(frames(world, sim, 1))
    true = detect(frame)
    grasper = next(d for d in true.left if "grasper" in d.label)
    w = SMALL.width
    cut = replace(grasper, box=(0.0, 40.0, 30.0, 90.0), point=(5.0, 60.0))  # cut by the left border
    inside = replace(grasper, box=(100.0, 40.0, 130.0, 90.0), point=(110.0, 60.0))
    right_cut = replace(grasper, box=(w - 30.0, 40.0, float(w), 90.0), point=(w - 5.0, 60.0))
    for extra, expected in ((cut, -1.0), (inside, None), (right_cut, 1.0)):
        dets = StereoDetections((*true.left, extra), true.right)
        analysis = analyze_frame(dets, settings=Settings(camera=SMALL), camera_pose=world.anchor_arm)
        paired = _normalised_objects(analysis, SMALL)
        objects = _normalised_objects(analysis, SMALL, dets)
        assert objects[: len(paired)] == paired
        if expected is None:
            assert objects == paired  # one eye's alone inside the view: no evidence it is leaving
        else:
            assert len(objects) == len(paired) + 1
            label, x, y = objects[-1]
            assert label == grasper.label and x == expected and -1 < y < 1
    # the same grasper cut by the left border in both eyes, paired in neither: one object, not two (two
    # that pair into one a frame later would be one that left the view, and the policy would search)
    right_eye_cut = replace(grasper, box=(0.0, 40.0, 20.0, 90.0), point=(3.0, 60.0))
    dets = StereoDetections((*true.left, cut), (*true.right, right_eye_cut))
    analysis = analyze_frame(dets, settings=Settings(camera=SMALL), camera_pose=world.anchor_arm)
    alone = [u for u in analysis.pairing.unmatched if u.label == grasper.label]
    assert sorted(u.eye for u in alone) == ["left", "right"]
    paired = _normalised_objects(analysis, SMALL)
    assert _normalised_objects(analysis, SMALL, dets) == (
        *paired,
        (grasper.label, -1.0, 65.0 / SMALL.cy - 1.0),
    )
    # cut by another border in the other eye (a near grasper's box in the left eye reaches the left
    # border, in the right eye the top): one object still, the left eye's
    top_cut = replace(right_eye_cut, box=(60.0, 0.0, 90.0, 30.0), point=(70.0, 3.0))
    dets = StereoDetections((*true.left, cut), (*true.right, top_cut))
    analysis = analyze_frame(dets, settings=Settings(camera=SMALL), camera_pose=world.anchor_arm)
    assert len([u for u in analysis.pairing.unmatched if u.label == grasper.label]) == 2
    objects = _normalised_objects(analysis, SMALL, dets)
    assert objects[-1][:2] == (grasper.label, -1.0) and len(objects) == len(paired) + 1
    # two of the class in one eye, one in the other: the two
    dets = StereoDetections((*true.left, cut, right_cut), (*true.right, top_cut))
    analysis = analyze_frame(dets, settings=Settings(camera=SMALL), camera_pose=world.anchor_arm)
    objects = _normalised_objects(analysis, SMALL, dets)
    assert [o[1] for o in objects[len(paired) :]] == [-1.0, 1.0]


def test_a_second_box_of_a_paired_object_cut_by_the_border_is_that_object(arm):
    from dataclasses import replace

    from ravencam.pipeline.frame import analyze_frame
    from ravencam.pipeline.loop import _normalised_objects

    sim, driver = arm
    world = SimWorld.scenario("displaced", seed=3, frames=4, camera=SMALL, start="I" * 20)
    true = detect(next(frames(world, sim, 1)))
    settings = Settings(camera=SMALL)
    pair = next(
        p
        for p in analyze_frame(true, settings=settings, camera_pose=world.anchor_arm).pairing.pairs
        if "grasper" in p.label
    )

    def moved(d, dx):  # the grasper dx px to the left, cut by the left border
        x0, y0, x1, y1 = d.box
        point = None if d.point is None else (d.point[0] - dx, d.point[1])
        return replace(d, box=(max(x0 - dx, 0.0), y0, x1 - dx, y1), point=point)

    dx = true.left[pair.left].box[0]
    left = tuple(moved(d, dx) if k == pair.left else d for k, d in enumerate(true.left))
    right = tuple(moved(d, dx) if k == pair.right else d for k, d in enumerate(true.right))
    grasper = left[pair.left]
    _, y0, x1, y1 = grasper.box
    # both mode's matcher found it from the right eye's box too: the matched box paired, the detector's
    # own stayed alone. Over IoU 0.5 with the paired box it is that object (listed, it would be one of
    # two graspers a frame later gone near the edge, and searched for)
    same = replace(grasper, box=(0.0, y0, 0.85 * x1, y1))
    other = replace(grasper, box=(0.0, y1 + 5.0, 20.0, y1 + 25.0))  # cut by the border elsewhere
    for extra, listed in ((same, 0), (other, 1)):
        dets = StereoDetections((*left, extra), right)
        analysis = analyze_frame(dets, settings=settings, camera_pose=world.anchor_arm)
        paired_boxes = {dets.left[p.left].box for p in analysis.pairing.pairs if p.label == grasper.label}
        alone = [dets.left[u.index].box for u in analysis.pairing.unmatched]
        assert len(paired_boxes) == 1 and len(alone) == 1  # one of the two pairs, the other stays alone
        assert paired_boxes | set(alone) == {grasper.box, extra.box}
        objects = _normalised_objects(analysis, SMALL, dets)
        assert len(objects) == len(_normalised_objects(analysis, SMALL)) + listed


def test_at_the_end_of_the_zoom_the_policy_leaves_the_zoom_out_and_the_loop_says_why(request):
    # the boot pose: the actuator at its zoom-out limit. A zoom out wanted on every frame (to find the
    # graspers, or to keep one in view) must not be decided, so that it spends no rate slot or budget
    sim = ArmSimulator("framed", reboot_delay_s=0.0)
    url = serve_url(sim, f"loop-{request.node.name}")
    try:
        with ArmDriver(url) as driver:
            driver.wait_for_state()
            world = SimWorld.scenario("transfer", seed=3, frames=8, camera=SMALL, start="")
            loop = DriveLoop(settings_fast(), driver, autonomy="on")
            health = _Health(2.0, time.monotonic())
            records = []
            for f in frames(world, sim, 4):
                records.append(loop.step(f, detect))
                health.see(driver, records[-1], time.monotonic())
            summary = health.summary(driver)
    finally:
        close_url(url)
    wanted = [r for r in records if r.decision is not None and r.decision.at_limit]
    assert wanted, "the boot pose must make the loop want a zoom out"
    for r in wanted:
        assert "O" not in r.decision.commands and "O" not in r.sent
        assert r.refused.startswith("zoom out ×") and "not sent: it would clamp at" in r.refused
        assert r.to_json()["decision"]["at_limit"] == r.decision.at_limit  # in the run log, shadow or on
    assert "O" not in sim.executed
    # the run's summary says how many of the refused steps wanted a move at a joint limit
    assert summary["at_limit_steps"] == len(wanted) and summary["refused_steps"] >= len(wanted)
    row = dict(_health_rows(summary))["steps refused or held"]
    assert row == f"{summary['refused_steps']} ({len(wanted)} wanted a move at a joint limit)"
