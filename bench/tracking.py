"""Tracking between detections, and the loop that keeps up on a CPU (asynchronous detection + tracking).

Part 1, the tracker alone (``--part tracker``): the transfer scenario rendered from the arm's anchor
pose at 10 script frames per second; a perfect detector (the renderer's truth, with masks) whose answer
for frame k arrives ``--latency`` frames later, one detection every ``--every`` frames; the tracker
carries the objects through every frame. Printed: the tracked reference points (grasper jaw tips, block
centres) against their true projections on the frames between detections (median and p90, px, per
group, and by the track's quality), the graspers' image speed, and identity: per true object the number of track ids it had, and
the frames on which a track sat on another object of its class than the one it started on (swaps).
Then one step of the camera between two frames (every 20th scene, each move letter from the scenario's
start pose, and two zoom steps in one command, as the policy's edge guard sends for an object far out):
per group of moves (zoom, tilt, pan, two-zoom) the tracks kept, their reference points' median error and
their quality, with the camera's own motion measured (the default) and without
(``Tracker(camera_motion=False)``); and per group, and for the next frame with the camera still, the peak
response of the whole image's shift alone, below which the tracker tries zooms
(``tracking.ZOOM_BELOW``).

Part 2, the loop (``--part loop``): ``run_simulated`` on the transfer scenario from the demo's displaced
start (what ``make demo`` runs) with the shipped model (or ``--weights``), for each of ``--variants``
(settings as ``--set`` gives them: the stereo mode, the detector's proposals and working size),
latency-faithful (the scene on the clock, the detector in its worker on the newest frame, the tracker
in between), ``policy.stale_after_s`` at its default, for each ``--threads`` (torch threads of the
detector; OpenCV 1 thread in the loop) and, with ``--lockstep-steps N``, a lockstep run of N steps
beside it (today's demo, stale limit 3 s). Printed per run: its mode, decisions/s, detections/s,
frames skipped, the median age of the detection behind the objects, steps held for staleness after
the first detection, commands sent, and the share of frames with every object in view.

Run ``python bench/tracking.py --part tracker`` (about a minute) or ``--part loop [--frames 200]
[--threads 1,2] [--lockstep-steps 60] [--variants defaults 'perception.stereo=left+match']``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from ravencam.config import Settings
from ravencam.geometry.detections import Detection, StereoDetections
from ravencam.perception.tracking import ZOOM_BELOW, Tracker, image_shift_px
from ravencam.scene import truth_detections
from ravencam.scene.rle import encode_rle
from ravencam.sources.world import SimWorld


def _with_masks(dets: StereoDetections, render, truth) -> StereoDetections:
    """Truth detections with their visible masks (what a Mask R-CNN gives), matched by label and box."""
    out = []
    for eye, name in ((dets.left, "left"), (dets.right, "right")):
        emap = getattr(render, name).instance_map
        with_mask = []
        for d in eye:
            obj = next(o for o in truth.objects if o.label == d.label and o.eye(name).box == d.box)
            with_mask.append(Detection(d.label, d.score, d.box, d.point, encode_rle(emap == obj.instance_id)))
        out.append(tuple(with_mask))
    return StereoDetections(*out)


def _add_responses(out: list[float], before, after) -> None:
    """The peak response of the whole image's shift from render ``before`` to ``after``, each eye."""
    import cv2

    for eye in ("left", "right"):
        a, b = (cv2.cvtColor(getattr(r, eye).image, cv2.COLOR_RGB2GRAY) for r in (before, after))
        out.append(image_shift_px(a, b)[1])


def _ref(eye):
    return np.asarray(eye.tip_px if eye.tip_px is not None else eye.centre_px)


def _s(x) -> str:
    return "n/a" if x is None else f"{x:.2f} s"


def tracker_part(args) -> None:
    settings = Settings()
    if args.min_quality is not None:  # to see the errors of tracks the default would drop
        perception = settings.perception.model_copy(update={"track_min_quality": args.min_quality})
        settings = settings.model_copy(update={"perception": perception})
    world = SimWorld.scenario("transfer", frames=args.frames, seed=args.seed)
    pose = world.anchor_arm
    tracker = Tracker(settings)
    frames, pending = [], {}
    errors: dict[str, list[float]] = {"grasper": [], "block": [], "moving": []}
    previous: dict[int, np.ndarray] = {}  # true instance → its reference point in the previous frame
    speed, last_tip = [], None
    owner: dict[int, int] = {}  # track id → the true instance it started on
    ids_of: dict[int, set[int]] = {}  # true instance → the track ids it had
    swaps = 0
    t_track = []
    by_quality: list[tuple[float, float]] = []  # (quality, error px) of tracked points between detections
    for k in range(args.frames):
        render, truth = world.view(world.scene_at(k), pose, k)
        t_s = k / 10.0
        frames.append(t_s)
        if k % args.every == 0:
            pending[k + args.latency] = (_with_masks(truth_detections(truth), render, truth), t_s)
        new = pending.pop(k, None)
        t0 = time.perf_counter()
        dets, detected_s = new if new else (None, None)
        out = tracker.update(render.left.image, render.right.image, t_s, dets, detected_s=detected_s)
        t_track.append(time.perf_counter() - t0)
        grasper = next(o for o in truth.objects if o.label == "right_grasper")
        tip = _ref(grasper.left)
        if last_tip is not None:
            speed.append(float(np.linalg.norm(tip - last_tip)))
        last_tip = tip
        for track, det in zip(tracker.tracks, out.left):
            same = [o for o in truth.objects if o.label == det.label and o.left.in_view]
            if not same:
                continue
            point = np.asarray(det.point if det.point is not None else det.box_centre)
            nearest = min(same, key=lambda o: np.linalg.norm(_ref(o.left) - point))
            first = owner.setdefault(track.track_id, nearest.instance_id)
            ids_of.setdefault(first, set()).add(track.track_id)
            swaps += nearest.instance_id != first
            if new is None:  # between detections: how far the tracked point is from the truth
                group = "grasper" if "grasper" in det.label else "block"
                target = next(o for o in truth.objects if o.instance_id == first)
                err = float(np.linalg.norm(_ref(target.left) - point))
                errors[group].append(err)
                by_quality.append((track.quality, err))
                if first in previous and np.linalg.norm(_ref(target.left) - previous[first]) > 1.0:
                    errors["moving"].append(err)  # an object moving more than 1 px per frame
        previous = {o.instance_id: _ref(o.left) for o in truth.objects}
    print(
        f"tracker: transfer, {args.frames} frames at 10/s, detection every {args.every} frames arriving "
        f"{args.latency} frames ({args.latency / 10:.1f} s) late, perfect detector with masks"
    )
    print(
        f"right grasper tip speed in the image: median {np.median(speed):.1f} px/frame, max {np.max(speed):.1f}"
    )
    for group, e in errors.items():
        if e:
            print(
                f"tracked {group + ('s' if group != 'moving' else ' objects')} between detections: median {np.median(e):.2f} px, "
                f"p90 {np.percentile(e, 90):.2f} px over {len(e)} object-frames"
            )
    q, e = np.array(by_quality).reshape(-1, 2).T
    bands = [(0.0, 0.3), (0.3, 0.5), (0.5, 0.75), (0.75, 1.01)]
    print(
        "error by tracking quality: "
        + "; ".join(
            f"{a:.2f}–{min(b, 1.0):.2f}: median {np.median(e[m]):.2f} px, p90 {np.percentile(e[m], 90):.2f} px "
            f"({m.sum()})"
            for a, b in bands
            if (m := (q >= a) & (q < b)).any()
        )
    )
    per_object = {i: len(v) for i, v in sorted(ids_of.items())}
    print(f"identity: track ids per true object {per_object}; frames on another object of the class: {swaps}")
    print(f"tracker update: median {1000 * np.median(t_track):.1f} ms per frame (both eyes)")
    camera_steps(settings, args)


def camera_steps(settings: Settings, args) -> None:
    """Tracks through one step of the arm: a detection (truth, with masks) on a frame, the next frame
    seen after one move of the camera; per group of moves, the share of tracks kept and the error of
    their reference points, with the camera's motion measured (the default) and without."""
    from ravencam.ibis import kinematics as kin
    from ravencam.pipeline.frame import camera_pose_of
    from ravencam.sources.world import DEFAULT_START, anchor_joints

    geometry = settings.arm.geometry
    world = SimWorld.scenario(
        "transfer", frames=args.frames, seed=args.seed, geometry=geometry, mount=settings.mount
    )
    joints = anchor_joints(world.start or DEFAULT_START, geometry)
    pose = camera_pose_of(kin.pose_of_joints(joints, geometry), settings)
    groups = {"zoom": ("I", "O"), "tilt": ("U", "D"), "pan": ("L", "R"), "two-zoom": ("II", "OO")}
    figures: dict[tuple[str, bool], tuple[list[int], list[float], list[float]]] = {}
    by_quality: list[tuple[float, float]] = []  # (quality, error px) just after the step, measured
    responses: dict[str, list[float]] = {}  # the whole image's shift alone: its peak, per group and eye
    for k in range(0, args.frames - 1, 20):
        render0, truth0 = world.view(world.scene_at(k), pose, k)
        dets = _with_masks(truth_detections(truth0), render0, truth0)
        still, _ = world.view(world.scene_at(k + 1), pose, k + 1)
        _add_responses(responses.setdefault("still", []), render0, still)
        for move in ("I", "O", "U", "D", "L", "R", "II", "OO"):
            after = joints
            for letter in move:  # two letters: two steps in one command (the policy's far zoom out)
                after, _ = kin.step(after, letter, kin.RAVENCAM, geometry)
            render1, truth1 = world.view(
                world.scene_at(k + 1), camera_pose_of(kin.pose_of_joints(after, geometry), settings), k + 1
            )
            group = next(g for g, letters in groups.items() if move in letters)
            _add_responses(responses.setdefault(group, []), render0, render1)
            for measured in (True, False):
                tracker = Tracker(settings, camera_motion=measured)
                tracker.update(render0.left.image, render0.right.image, 0.0, dets, detected_s=0.0)
                seeded = {t.track_id: t.label for t in tracker.tracks}
                out = tracker.update(render1.left.image, render1.right.image, 0.1)
                kept, errors, qualities = figures.setdefault((group, measured), ([0, 0], [], []))
                kept[0] += len(out.left)
                kept[1] += len(seeded)
                qualities.extend(t.quality for t in tracker.tracks)
                for track, det in zip(tracker.tracks, out.left):
                    same = [o for o in truth1.objects if o.label == det.label and o.left.in_view]
                    if same:
                        point = np.asarray(det.point if det.point is not None else det.box_centre)
                        errors.append(min(float(np.linalg.norm(_ref(o.left) - point)) for o in same))
                        if measured and len(move) == 1:
                            by_quality.append((track.quality, errors[-1]))
    print(
        f"\none camera step between two frames (transfer, {len(range(0, args.frames - 1, 20))} scenes, truth with masks):"
    )
    for group in groups:
        parts = []
        for measured in (True, False):
            (n, total), errors, qualities = figures[(group, measured)]
            parts.append(
                f"{'camera motion measured' if measured else 'without'}: {n}/{total} tracks kept, median error "
                f"{np.median(errors):.2f} px, quality {np.median(qualities):.2f} median, "
                f"{sum(q < 0.5 for q in qualities)} below 0.5"
                if errors
                else f"{n}/{total} kept"
            )
        print(f"  {group} step{'s' if group == 'two-zoom' else ''}: " + "; ".join(parts))
    print(
        f"  the whole image's shift alone, its phase correlation's peak (both eyes; zooms are tried below "
        f"{ZOOM_BELOW}): "
        + "; ".join(
            f"{group} {np.median(r):.2f} ({np.min(r):.2f}–{np.max(r):.2f})" for group, r in responses.items()
        )
    )
    q, e = np.array(by_quality).reshape(-1, 2).T
    print(
        "  just after one step, by quality (the policy holds below 0.5 once the detection is old): "
        + "; ".join(
            f"{a:.2f}–{min(b, 1.0):.2f}: median {np.median(e[m]):.2f} px, p90 {np.percentile(e[m], 90):.2f} px ({m.sum()})"
            for a, b in ((0.0, 0.5), (0.5, 0.75), (0.75, 1.01))
            if (m := (q >= a) & (q < b)).any()
        )
    )


def loop_part(args) -> None:
    from ravencam.config.loader import settings_from_options
    from ravencam.perception.default_model import default_model_path
    from ravencam.pipeline.demo import DEMO_MODEL_STALE_S, run_simulated
    from ravencam.pipeline.perceiver import (
        AsyncPerceiver,
        detector_for_loop,
        loop_detect,
        set_threads,
        stereo_detect,
    )
    from ravencam.sources.world import DEMO_OFFSET

    load = os.getloadavg()
    weights = args.weights or default_model_path()

    def transfer(steps, settings, perceive, *, lockstep):  # the demo's run: transfer, displaced start
        return run_simulated(
            "transfer",
            steps=steps,
            seed=args.seed,
            settings=settings,
            perceive=perceive,
            perception="model",
            offset=DEMO_OFFSET,
            lockstep=lockstep,
        )

    rows = []
    for _ in range(args.repeats):  # repeat-major: a change in the machine's load hits every variant alike
        for variant in args.variants:
            assignments = [] if variant == "defaults" else variant.split()
            settings = settings_from_options(None, assignments, env={}).settings
            for threads in [int(t) for t in args.threads.split(",")]:
                set_threads(None, 1)
                detect, _, precision = loop_detect(weights, settings, lockstep=False, threads=threads)
                with AsyncPerceiver(detect, settings) as perceive:
                    run = transfer(args.frames, settings, perceive, lockstep=False)
                rows.append((f"{variant}: latency-faithful, {precision}, detector {threads} thread(s)", run))
    if args.lockstep_steps:
        settings = Settings()
        detect = stereo_detect(detector_for_loop(weights, settings, lockstep=True), settings, lockstep=True)
        set_threads(2, None)
        slow = settings.model_copy(
            update={"policy": settings.policy.model_copy(update={"stale_after_s": DEMO_MODEL_STALE_S})}
        )
        run = transfer(args.lockstep_steps, slow, detect, lockstep=True)
        rows.append(
            (f"defaults: lockstep, {args.lockstep_steps} steps, stale limit {DEMO_MODEL_STALE_S} s", run)
        )
    print(
        f"\nloop: transfer, model {weights.name}, seed {args.seed}; load average at the "
        f"start {load[0]:.1f}, at the end {os.getloadavg()[0]:.1f} (2 cores)"
    )
    for name, run in rows:
        t, m = run.timing, run.metrics
        acc = run.perception_metrics["accuracy"] if run.perception_metrics else None
        print(
            f"{name}: mode {t['mode']}; decisions {t['decisions_hz']:.1f} Hz; detections {t['detections_hz']:.2f} Hz "
            f"({t['detections']}, {t['dropped_frames']} frames skipped, each took {_s(t['detection_latency_median_s'])} "
            f"(median)); detection age median "
            f"{_s(t['detection_age_median_s'])}, p90 {_s(t['detection_age_p90_s'])}; stale holds after the first "
            f"detection {t['stale_holds_after_first_detection']} ({t.get('stale_holds_in_rate_wait')} within the "
            f"rate limit's wait); commands {m['commands']}; every object in "
            f"view {100 * m['in_view_share']:.1f} % of {m['steps']} frames; perception accuracy on the frames "
            f"{'n/a' if acc is None else f'{100 * acc:.1f} %'}",
            flush=True,
        )
    if args.repeats > 1:
        print(f"\nmedians over {args.repeats} runs (each run above)")
        for name in dict.fromkeys(n for n, _ in rows):
            runs = [r for n, r in rows if n == name]
            med = lambda f, runs=runs: float(np.median([f(r) for r in runs]))  # noqa: E731
            print(
                f"{name}: decisions {med(lambda r: r.timing['decisions_hz']):.1f} Hz; detections "
                f"{med(lambda r: r.timing['detections_hz']):.2f} Hz; detection age median "
                f"{med(lambda r: r.timing['detection_age_median_s']):.2f} s; stale holds "
                f"{med(lambda r: r.timing['stale_holds_after_first_detection']):.0f} "
                f"(runs: {[r.timing['stale_holds_after_first_detection'] for r in runs]}); every object in view "
                f"{100 * med(lambda r: r.metrics['in_view_share']):.1f} % "
                f"(runs: {[round(100 * r.metrics['in_view_share'], 1) for r in runs]})"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=("tracker", "loop"), default="tracker")
    ap.add_argument("--frames", type=int, default=200, help="script frames (10 per second)")
    ap.add_argument("--repeats", type=int, default=1, help="loop part: runs of each variant")
    ap.add_argument("--every", type=int, default=5, help="tracker part: a detection every N frames")
    ap.add_argument("--latency", type=int, default=5, help="tracker part: frames until a detection arrives")
    ap.add_argument(
        "--min-quality", type=float, default=None, help="tracker part: perception.track_min_quality"
    )
    ap.add_argument("--threads", default="1,2", help="loop part: torch threads of the detector to compare")
    ap.add_argument("--lockstep-steps", type=int, default=0, help="loop part: also a lockstep run of N steps")
    ap.add_argument(
        "--weights", type=Path, default=None, help="loop part: a checkpoint (default: the shipped model)"
    )
    ap.add_argument(
        "--variants",
        nargs="+",
        default=["defaults"],
        help="loop part: settings to compare, each 'defaults' or space-separated KEY=VALUE assignments "
        "(as --set takes them), e.g. 'perception.stereo=left+match perception.proposals=100'",
    )
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    (tracker_part if args.part == "tracker" else loop_part)(args)


if __name__ == "__main__":
    main()
