"""Asynchronous perception: the worker takes the newest frame and never queues, the perceiver never waits
and tracks in between; the simulated scene runs on the clock (latency-faithful) or waits (lockstep)."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from support.cameras import SMALL

from ravencam.config import Settings
from ravencam.errors import ConfigError
from ravencam.geometry.detections import Detection, StereoDetections
from ravencam.pipeline.demo import run_simulated
from ravencam.pipeline.perceiver import AsyncPerceiver, DetectionWorker, timing_figures
from ravencam.sources import StereoFrame
from ravencam.sources.sim import timed_scenes
from ravencam.sources.world import SimWorld


class FakeClock:
    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


class GatedDetect:
    """A detector that reports which frame it was given and waits for the test to let it finish."""

    def __init__(self, clock: FakeClock, seconds: float = 0.6) -> None:
        self.clock, self.seconds = clock, seconds
        self.started = threading.Semaphore(0)
        self.release = threading.Semaphore(0)
        self.seen: list[int] = []

    def __call__(self, frame) -> StereoDetections:
        self.seen.append(frame.index)
        self.started.release()
        assert self.release.acquire(timeout=10)
        self.clock.t += self.seconds  # what the detection "took" on the injected clock
        return StereoDetections((), ())


def frame(k: int, t_s: float, left=None, right=None) -> StereoFrame:
    z = np.zeros((8, 8, 3), np.uint8)
    return StereoFrame(z if left is None else left, z if right is None else right, t_s, k, "test")


def test_the_worker_takes_the_newest_frame_and_never_queues():
    clock = FakeClock()
    detect = GatedDetect(clock)
    with DetectionWorker(detect, clock=clock) as worker:
        worker.submit(frame(0, 0.0))
        assert detect.started.acquire(timeout=10)  # frame 0 is being detected
        for k in range(1, 6):  # five frames arrive while it works: only the newest waits
            worker.submit(frame(k, 0.1 * k))
        assert worker.stats.dropped == 4 and worker.busy
        assert worker.poll() is None  # nothing finished yet, and poll never blocks
        detect.release.release()
        assert detect.started.acquire(timeout=10)  # the next detection started at once ...
        assert detect.seen == [0, 5]  # ... on the newest frame; 1–4 were never detected
        detect.release.release()
        assert worker.wait_idle()
        result = worker.poll()
        assert result.frame.index == 5 and worker.poll() is None  # one result, the newest
        s = worker.stats
        assert (s.submitted, s.dropped, s.detected) == (6, 4, 2)
        assert s.latency_s[0] == pytest.approx(0.6)  # submitted at 0.0, done at 0.6 on the injected clock


def test_an_error_in_the_detector_reaches_the_loop_thread():
    def broken(frame):
        raise RuntimeError("the model fell over")

    with DetectionWorker(broken) as worker:
        worker.submit(frame(0, 0.0))
        assert worker.wait_idle()
        with pytest.raises(RuntimeError, match="the model fell over"):
            worker.poll()


def textured(seed: int, x: float, disparity_px: float = 60.0, h: int = 240, w: int = 480):
    """A still random background with a textured 60 px square at column ``x`` (both eyes)."""
    import cv2

    rng = np.random.default_rng(0)
    bg = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 3.0)
    patch = cv2.GaussianBlur(
        np.random.default_rng(seed).uniform(0, 255, (60, 60)).astype(np.float32), (0, 0), 1.5
    )
    eyes = []
    for d in (0.0, disparity_px):
        img = bg.copy()
        x0 = round(x - d)
        img[90:150, x0 : x0 + 60] = patch
        g = np.clip((img - img.mean()) * 3 + 128, 0, 255).astype(np.uint8)
        eyes.append(np.repeat(g[..., None], 3, axis=2))
    return eyes


def test_the_perceiver_never_waits_and_tracks_between_detections():
    """While the (gated) detector works on frame 0, the loop goes on; its result is carried to the
    newest frame and followed there, with the age of the detection behind it."""
    clock = FakeClock()
    release, started = threading.Semaphore(0), threading.Semaphore(0)

    def detect(f):
        started.release()
        assert release.acquire(timeout=10)
        x = 200.0 + 3.0 * f.index  # where the square is in that frame
        box = lambda d: (x - d, 90.0, x - d + 60, 150.0)  # noqa: E731
        return StereoDetections(
            (Detection("red_block", 0.9, box(0.0), (x + 30, 120.0)),),
            (Detection("red_block", 0.9, box(60.0), (x - 30, 120.0)),),
        )

    with AsyncPerceiver(detect, Settings(), clock=clock) as perceive:
        outs = []
        for k in range(6):
            clock.t = 0.1 * k
            outs.append(perceive(frame(k, 0.1 * k, *textured(1, 200.0 + 3.0 * k))))
            if k == 0:
                assert started.acquire(timeout=10)  # the worker is on frame 0
            if k == 3:
                release.release()  # frame 0's detection finishes during step 3
                assert perceive.worker.wait_result()
        for _ in range(3):
            release.release()  # let the frame in progress finish, so the worker can close
        assert [len(o.left) for o in outs[:4]] == [0, 0, 0, 0]  # nothing detected yet: nothing waited for
        # the result of frame 0 arrived at step 4 and is carried to frames 4 and 5
        (left,) = outs[5].left
        assert left.point[0] == pytest.approx(200.0 + 15.0 + 30.0, abs=0.5)
        assert left.age_s == pytest.approx(0.5)  # frame 5 at 0.5 s, its detection of frame 0 at 0.0 s
        # frames 1 and 2 were replaced while frame 0 was detected, then 4 or 3 while the next one ran
        assert perceive.stats.dropped == 3 and perceive.stats.submitted == 6
        timing = timing_figures(
            [{"t_s": 0.1 * k, "detections": o.to_json(), "decision": {}} for k, o in enumerate(outs)],
            perceive,
            "latency-faithful",
        )
        assert timing["mode"] == "latency-faithful" and timing["detection_age_median_s"] == pytest.approx(
            0.45
        )
        # the detector's answers as they came (one, of frame 0), not the tracked objects of each frame
        assert (timing["detected_left"], timing["detected_right"]) == (1, 1)


def test_closing_the_perceiver_stops_the_worker_then_closes_its_detector():
    """A detector with a ``close`` (the detector's process, DetectProcess) is closed with the perceiver,
    after the worker's thread has stopped: also when the run's end closes it (on_end)."""
    events = []

    class Closing:
        def __call__(self, f):
            return StereoDetections((), ())

        def close(self):
            events.append(("close", perceive.worker._thread.is_alive()))

    perceive = AsyncPerceiver(Closing(), Settings())
    perceive.on_end({})
    assert events == [("close", False)]


def test_timed_scenes_follow_the_clock_not_the_frames_read():
    clock = FakeClock(100.0)
    world = SimWorld.scenario("transfer", frames=30, camera=SMALL)
    scenes = timed_scenes(world, clock, fps=10.0)
    assert repr(scenes(0)) == repr(world.scene_at(0))
    clock.t = 100.95  # nearly a second later, one read later: the script is at its 9th frame
    assert repr(scenes(1)) == repr(world.scene_at(9)) != repr(world.scene_at(1))
    clock.t = 102.95
    assert repr(scenes(2)) == repr(world.scene_at(29))
    clock.t = 103.0  # past the script's 30 frames (3 s): the source ends
    assert scenes(3) is None


def _truth_positions(record):
    return [o["position_mm"] for o in record["truth"]["objects"]]


def test_lockstep_shows_script_frame_k_at_step_k_and_latency_faithful_follows_the_clock():
    """Lockstep (today's figures): step k renders the script's frame k, however long a step takes.
    Latency-faithful: the script plays at 10 frames/s whatever the loop does, so a run of 8 script frames
    lasts 0.8 s of loop time and ends with the script."""
    settings = Settings(camera=SMALL)
    world = SimWorld.scenario("transfer", frames=8, camera=SMALL)
    expected = [world.view(world.scene_at(k), world.anchor_arm, 0)[1] for k in range(8)]
    lock = run_simulated("transfer", steps=8, settings=settings, lockstep=True)
    assert lock.mode == "lockstep" and len(lock.records) == 8
    for record, truth in zip(lock.records, expected):
        assert np.allclose(_truth_positions(record), [o.reference_mm for o in truth.objects])
    assert lock.timing["mode"] == "lockstep" and lock.timing["steps"] == 8
    fast = run_simulated("transfer", steps=8, settings=settings, lockstep=False)
    assert fast.mode == "latency-faithful" and fast.timing["mode"] == "latency-faithful"
    ts = [r["t_s"] for r in fast.records]
    assert ts[-1] - ts[0] < 0.8 + 1e-9  # the source ended when the script did
    shown = [
        next(
            k
            for k, t in enumerate(expected)
            if np.allclose(_truth_positions(r), [o.reference_mm for o in t.objects])
        )
        for r in fast.records
    ]
    assert shown == sorted(shown)  # the script only moves forward


def test_auto_stereo_is_one_eye_on_a_cpu_in_real_time_and_both_otherwise():
    from ravencam.config.loader import settings_from_options
    from ravencam.pipeline.perceiver import stereo_mode

    auto = Settings()
    assert auto.perception.stereo == "auto"
    assert stereo_mode(auto, "cpu", lockstep=False) == "left+match"
    assert stereo_mode(auto, "cpu", lockstep=True) == "both"
    assert stereo_mode(auto, "cuda:0", lockstep=False) == "both"
    both = settings_from_options(None, ["perception.stereo=both"], env={}).settings
    assert stereo_mode(both, "cpu", lockstep=False) == "both"


def test_one_look_has_its_own_thresholds_of_the_blocks_and_graspers_where_set():
    from ravencam.config.loader import settings_from_options
    from ravencam.pipeline.perceiver import class_min_scores

    default = Settings()
    assert default.perception.one_look_min_score_block == 0.2
    assert default.perception.one_look_min_score_grasper is None  # min_score
    assert class_min_scores(default, "left+match") == {"red_block": 0.2, "green_block": 0.2}
    assert class_min_scores(default, "both") == {}  # two looks: min_score in either eye
    each = settings_from_options(
        None, ["perception.one_look_min_score_grasper=0.4", "perception.one_look_min_score_block=0.5"], env={}
    ).settings
    assert class_min_scores(each, "left+match") == {
        "left_grasper": 0.4,
        "right_grasper": 0.4,
        "red_block": 0.5,
        "green_block": 0.5,
    }
    with pytest.raises(ConfigError, match=r"perception\.one_look_min_score_block.*1\.5"):
        settings_from_options(None, ["perception.one_look_min_score_block=1.5"], env={})


def test_auto_precision_is_bfloat16_or_int8_in_real_time_on_a_cpu_and_float32_elsewhere():
    from ravencam.config.loader import settings_from_options
    from ravencam.pipeline.perceiver import detector_precision

    auto = Settings()
    assert auto.perception.precision == "auto"
    assert detector_precision(auto, "cpu", lockstep=False, cpu_bf16=True, int8=True) == "bfloat16"
    assert detector_precision(auto, "cpu", lockstep=False, cpu_bf16=False, int8=True) == "int8"
    assert detector_precision(auto, "cpu", lockstep=False, cpu_bf16=False, int8=False) == "float32"
    assert detector_precision(auto, "cpu", lockstep=True, cpu_bf16=True, int8=True) == "float32"
    assert detector_precision(auto, "cuda:0", lockstep=False, cpu_bf16=True, int8=True) == "float32"
    for chosen in ("float32", "bfloat16", "int8"):
        s = settings_from_options(None, [f"perception.precision={chosen}"], env={}).settings
        assert detector_precision(s, "cpu", lockstep=True, cpu_bf16=False, int8=True) == chosen


def test_int8_asked_for_where_it_cannot_run_is_one_sentence():
    from ravencam.config.loader import settings_from_options
    from ravencam.pipeline.perceiver import detector_precision

    s = settings_from_options(None, ["perception.precision=int8"], env={}).settings
    with pytest.raises(
        ConfigError, match=r"^perception\.precision = int8 runs on the CPU; the detector is on cuda:0$"
    ):
        detector_precision(s, "cuda:0", lockstep=False, int8=True)
    with pytest.raises(
        ConfigError,
        match=r"^perception\.precision = int8 needs torch's FX quantization .*use float32 or auto$",
    ):
        detector_precision(s, "cpu", lockstep=False, int8=False)


def test_a_precision_that_is_not_one_of_the_four_is_refused_with_the_choices():
    from ravencam.config.loader import settings_from_options

    with pytest.raises(
        ConfigError,
        match=r"perception\.precision = 'float16' from flag: input should be 'auto', 'float32', 'bfloat16' or 'int8'",
    ):
        settings_from_options(None, ["perception.precision=float16"], env={})


def test_auto_compiles_the_backbone_in_real_time_on_a_cpu_in_every_precision_where_a_compiler_is():
    from ravencam.config.loader import settings_from_options
    from ravencam.pipeline.perceiver import backbone_compiled

    auto = Settings()
    assert auto.perception.compile == "auto"
    gxx = "/usr/bin/g++"
    assert backbone_compiled(auto, "cpu", "int8", lockstep=False, compiler=gxx)
    assert backbone_compiled(auto, "cpu", "float32", lockstep=False, compiler=gxx)
    assert backbone_compiled(auto, "cpu", "bfloat16", lockstep=False, compiler=gxx)
    assert not backbone_compiled(auto, "cpu", "bfloat16", lockstep=True, compiler=gxx)
    assert not backbone_compiled(auto, "cpu", "int8", lockstep=True, compiler=gxx)  # lockstep: eager
    assert not backbone_compiled(auto, "cuda:0", "float32", lockstep=False, compiler=gxx)
    assert not backbone_compiled(auto, "cpu", "int8", lockstep=False, compiler=None)
    on = settings_from_options(None, ["perception.compile=on"], env={}).settings
    assert backbone_compiled(on, "cpu", "float32", lockstep=True, compiler=gxx)
    off = settings_from_options(None, [], env={"RAVENCAM_PERCEPTION__COMPILE": "off"}).settings
    assert not backbone_compiled(off, "cpu", "int8", lockstep=False, compiler=gxx)


def test_compile_on_without_a_cxx_compiler_is_one_sentence_and_a_bad_value_names_the_choices():
    from ravencam.config.loader import settings_from_options
    from ravencam.pipeline.perceiver import backbone_compiled

    on = settings_from_options(None, ["perception.compile=on"], env={}).settings
    with pytest.raises(
        ConfigError,
        match=r"^perception\.compile = on needs the C\+\+ compiler torch\.compile builds with \(\$CXX, else "
        r"g\+\+ on the PATH\); none found: install one, or use auto or off$",
    ):
        backbone_compiled(on, "cpu", "int8", lockstep=False, compiler=None)
    with pytest.raises(
        ConfigError, match=r"perception\.compile = 'yes' from flag: input should be 'auto', 'on' or 'off'"
    ):
        settings_from_options(None, ["perception.compile=yes"], env={})


def test_the_cxx_compiler_is_cxx_else_g_plus_plus_as_torch_compile_picks_it(tmp_path, monkeypatch):
    from ravencam.pipeline.perceiver import cxx_compiler

    mine = tmp_path / "my-c++"
    mine.write_text("#!/bin/sh\n")
    mine.chmod(0o755)
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.setenv("CXX", "my-c++")
    assert cxx_compiler() == str(mine)
    (tmp_path / "g++").symlink_to(mine)
    monkeypatch.setenv("CXX", "/nonexistent/c++")
    assert cxx_compiler() is None  # torch.compile would build with $CXX alone, and fail
    monkeypatch.delenv("CXX")
    assert cxx_compiler() == str(tmp_path / "g++")


def test_each_frame_goes_to_the_detector_with_where_its_tracks_are():
    """A ``detect(frame, hints)`` gets the tracks as the frame before left them: each object's left box
    and the disparity of its reference point; a one-argument ``detect`` is called without them."""
    from ravencam.config.loader import settings_from_options
    from ravencam.perception.stereo_match import DisparityHint

    clock = FakeClock()
    calls = []

    def detect(f, hints):
        calls.append((f.index, list(hints)))
        x = 200.0 + 3.0 * f.index
        return StereoDetections(
            (Detection("red_block", 0.9, (x, 90.0, x + 60, 150.0), None),),
            (Detection("red_block", 0.9, (x - 60, 90.0, x, 150.0), None),),
        )

    on = settings_from_options(None, ["perception.match_from_tracks=true"], env={}).settings
    with AsyncPerceiver(detect, on, clock=clock) as perceive:
        for k in range(3):
            clock.t = 0.1 * k
            perceive(frame(k, 0.1 * k, *textured(1, 200.0 + 3.0 * k)))
            assert perceive.worker.wait_idle()
    assert calls[0] == (0, [])  # nothing tracked yet
    index, hints = calls[-1]
    assert index == 2 and len(hints) == 1
    (hint,) = hints
    assert isinstance(hint, DisparityHint) and hint.label == "red_block"
    assert hint.disparity_px == pytest.approx(60.0, abs=0.5)
    assert hint.box_left[0] == pytest.approx(203.0, abs=0.5)  # the track in frame 1

    with AsyncPerceiver(detect, Settings(), clock=clock) as perceive:
        assert not perceive.hints  # off by default
    seen = []
    with AsyncPerceiver(lambda f: seen.append(f.index) or StereoDetections((), ()), on) as perceive:
        perceive(frame(0, 0.0))
        assert perceive.worker.wait_idle() and seen == [0] and not perceive.hints


def test_the_detector_is_warmed_up_on_grey_frames_of_the_cameras_size():
    from ravencam.pipeline.perceiver import WARM_UP_PASSES, warm_up

    seen = []
    warm_up(lambda f: seen.append((f.left.shape, int(f.left.mean()), f.source)), Settings())
    cam = Settings().camera
    assert seen == [((cam.height, cam.width, 3), 128, "warm-up")] * WARM_UP_PASSES


def test_the_summary_counts_the_steps_held_for_staleness_after_the_first_detection():
    from ravencam.pipeline.report import summary_lines

    seen = {"left": [{"label": "left_grasper", "score": 0.9, "box": [0, 0, 9, 9]}], "right": []}
    hold = {"reason": "hold: the detection behind left_grasper is 0.61 s old > 0.50 s and its tracking"}

    def records(reasons):
        return [
            {"t_s": 0.1 * k, "detections": seen if k else {"left": [], "right": []}, "decision": d}
            for k, d in enumerate(reasons)
        ]

    metrics = {
        "steps": 4,
        "duration_s": 0.3,
        "commands": 0,
        "moves_per_minute": 0.0,
        "in_view_share": 1.0,
        "centring_error_median": None,
        "centring_error_p90": None,
        "settle_step": None,
        "reversals": 0,
        "reversals_after_settle": 0,
        "latency": {},
    }
    # steps up to the first detection's (step 1) hold at the start, not for staleness
    for reasons, shown in (
        ([hold, hold, hold, {}], "1 step after"),
        ([hold, {}, hold, hold], "2 steps after"),
    ):
        timing = timing_figures(records(reasons), lambda frame: None, "lockstep")
        (line,) = [row for row in summary_lines(metrics, timing=timing) if row.startswith("held for")]
        assert line.split(None, 3)[-1] == f"{shown} the first detection"


def test_stale_holds_within_the_rate_limits_wait_after_a_command_are_counted_apart():
    """A stale hold 0.1 s after a command (the policy's 5 Hz rate limit would have sent nothing then)
    kept the arm from no move; one 0.3 s after did. Both count as held; the first also as in the wait."""
    from ravencam.pipeline.report import summary_lines

    seen = {"left": [{"label": "left_grasper", "score": 0.9, "box": [0, 0, 9, 9]}], "right": []}
    hold = {"reason": "hold: the detection behind left_grasper is 0.61 s old > 0.50 s and its tracking"}
    steps = [({}, ""), ({}, "OO"), (hold, ""), ({}, ""), ({}, "O"), ({}, ""), ({}, ""), (hold, "")]
    records = [
        {"t_s": 0.1 * k, "detections": seen, "decision": d, "sent": sent} for k, (d, sent) in enumerate(steps)
    ]
    timing = timing_figures(records, lambda frame: None, "lockstep", command_rate_hz=5.0)
    assert timing["stale_holds_after_first_detection"] == 2 and timing["stale_holds_in_rate_wait"] == 1
    metrics = {"steps": 8, "duration_s": 0.7, "commands": 2, "moves_per_minute": 0.0, "in_view_share": 1.0}
    metrics |= {"centring_error_median": None, "centring_error_p90": None, "settle_step": None}
    metrics |= {"reversals": 0, "reversals_after_settle": 0, "latency": {}}
    (line,) = [row for row in summary_lines(metrics, timing=timing) if row.startswith("held for")]
    assert line.split(None, 3)[-1] == (
        "2 steps after the first detection (1 within the rate limit's wait after a command)"
    )
    without = timing_figures(records, lambda frame: None, "lockstep")  # no rate given: no split
    assert without["stale_holds_in_rate_wait"] is None


def test_the_summary_says_how_many_objects_each_eye_found_and_the_right_eyes_share():
    """In left+match the right eye holds what the matcher placed: the summary gives its share."""
    from ravencam.pipeline.report import summary_lines

    det = {"label": "red_block", "score": 0.9, "box": [0, 0, 9, 9]}
    steps = [{"left": [det, det], "right": [det]}, {"left": [det, det], "right": []}]
    records = [{"t_s": 0.1 * k, "detections": d, "decision": {}} for k, d in enumerate(steps)]
    timing = timing_figures(records, lambda frame: None, "lockstep")  # every step detected its frame
    assert (timing["detected_left"], timing["detected_right"]) == (4, 1)
    metrics = {"steps": 2, "duration_s": 0.1, "commands": 0, "moves_per_minute": 0.0, "in_view_share": 1.0}
    metrics |= {"centring_error_median": None, "centring_error_p90": None, "settle_step": None}
    metrics |= {"reversals": 0, "reversals_after_settle": 0, "latency": {}}
    (line,) = [row for row in summary_lines(metrics, timing=timing) if row.startswith("objects detected")]
    assert line.split(None, 4)[-1] == "left 4, right 1 (25 % of the left eye's)"
    none = timing_figures(
        records[:0] + [{"t_s": 0.0, "detections": {"left": [], "right": []}}], None, "lockstep"
    )
    (line,) = [row for row in summary_lines(metrics, timing=none) if row.startswith("objects detected")]
    assert line.split(None, 4)[-1] == "left 0, right 0"  # no share of nothing
