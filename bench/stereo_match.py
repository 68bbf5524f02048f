"""``perception.stereo``: ``left+match`` (detect in the left eye, find each object in the right by
matching) against ``both`` (detect in both eyes, recover one-eye objects by matching), the shipped model.

Same weights, same rendered pairs, the two ways interleaved on each pair (a change in load hits both
alike). The pairs (``--views``): ``test``, the test scenes' (seeds (``--seed``, i), the ranges of
recipes/model/test-scenes.toml when present: wider than the loop's views, nearer and farther); ``loop``,
the closed loop's own views (:func:`loop_pairs`: the demo's four scenarios run on the renderer's truth
from the scene of ``--seed``, ``--loop-steps`` steps each, frames taken at evenly spaced steps; their
poses kept in ``--views-file`` to compare two versions of the code on the same views). ``--seed`` may
list seeds (``0,1``): ``--pairs`` of each, pooled.

Printed: perception time per pair (median), their ratio and how much of it is matching; the paper's
accuracy on both eyes and on each eye alone, and the detections of nothing (boxes that hold no true
object's centre of their class); the stereo figures of ``evaluate perception`` (share of
true objects triangulated within 30 mm, median 3-D error); for ``left+match`` the matched disparity of
each paired object against the renderer's truth (its reference point's, the median over its visible
pixels, and the truth at the point the detection names) and where its right eye loses objects (not in
the left eye's view, missed by the left eye's detector, or not placed by matching) and the accuracy it
would have with every object its left eye's detector found placed (a perfect matcher: the most matching
can add); for ``both`` how
many one-eye detections the matcher completed in the other eye, and the figures without that recovery
(the paper's way: such objects are dropped).

First, the matcher alone on the renderer's objects (what a perfect detector would give it: box, jaw tip,
visible mask): its disparity against the truth of the pixels it compared and of the reference points
(a grasper's jaw tip, a block's centroid), and how many of the objects both eyes see it places in the
right eye, by band of true disparity (near objects look different to the two eyes), on ``--seed``'s
pairs and on those of ``--matcher-seeds`` (7 and 99), then pooled (``--matcher-only`` stops there; no
model is loaded).

Run ``python bench/stereo_match.py [--pairs 12] [--views test|loop] [--seed 77] [--loop-steps 60]
[--views-file F] [--threads 2] [--repeats 1] [--matcher-only] [--matcher-seeds 7,99] [--losses]
[--min-score [WAY=]SCORE,...] [--set KEY=VALUE ...]``. ``--min-score``: the detector's threshold of each
way, e.g. ``left+match=0.2`` (default ``perception.min_score``); ``left+match``'s graspers and blocks keep
``perception.one_look_min_score_grasper`` / ``_block`` where set, as the loop runs it (``--set
perception.one_look_min_score_block=0.5``: the blocks at 0.5 too). ``--losses``: each object
``left+match``'s right eye loses, with the reason. ``--repeats R``: each way is timed R times on each
pair, alternating, and its fastest time counts: the median over pairs of those. ``--set``: the settings
the model and the matcher run with, e.g. ``perception.precision=float32`` or
``perception.match_min_score=0.5``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import time
from pathlib import Path

import numpy as np
import torch
from loop_views import Observer  # bench/loop_views.py, beside this script: a loop observer of each step

from ravencam.config.loader import settings_from_options
from ravencam.geometry.detections import Detection, StereoDetections
from ravencam.geometry.pairing import pair_stereo
from ravencam.geometry.pose import CameraPose
from ravencam.perception.default_model import default_model_path
from ravencam.perception.metrics import PerceptionReport
from ravencam.perception.stereo import stereo_errors
from ravencam.perception.stereo_match import (
    complete_stereo,
    detection_mask,
    disparity_range_px,
    match_detections,
)
from ravencam.pipeline.demo import run_simulated, scenario_world
from ravencam.pipeline.perceiver import class_min_scores, detector_for_loop
from ravencam.scene import SceneConfig, load_scene_config, truth_detections
from ravencam.scene.dataset import render_pair
from ravencam.scene.render import Renderer
from ravencam.scene.rle import encode_rle
from ravencam.scene.truth import pair_truth
from ravencam.sources.world import SCENARIOS, SimWorld, demo_offset

# bands of true disparity px in which the matcher's figures are given (with the test scenes' camera:
# beyond 294 mm, 176–294 mm, within 176 mm)
BANDS_PX = ((-math.inf, 150.0), (150.0, 250.0), (250.0, math.inf))
WAYS = ("both", "left+match")  # perception.stereo's two ways, in the order of the printed rows
TEST_SCENES = Path(__file__).resolve().parents[1] / "recipes" / "model" / "test-scenes.toml"


def _ref(eye):
    return eye.tip_px if eye.tip_px is not None else eye.centre_px


def _centre_in(box, label: str, found) -> bool:
    """Whether the centre of the true ``box`` lies inside a box of ``label`` among ``found`` (the paper's
    test of a detection, as :func:`~ravencam.perception.metrics.centre_matches` applies it)."""
    cx, cy = 0.5 * (box[0] + box[2]), 0.5 * (box[1] + box[3])
    return any(d.label == label and d.box[0] <= cx <= d.box[2] and d.box[1] <= cy <= d.box[3] for d in found)


def _phantoms(truth, found) -> int:
    """How many of ``found`` hold no true object's centre of their class in their box (a detection of
    nothing, by the paper's test of a detection turned round)."""
    return sum(not any(_centre_in(t.box, t.label, [d]) for t in truth) for d in found)


def _min_scores(ap: argparse.ArgumentParser, spec: str, default: float) -> dict[str, float]:
    """Each way's detector threshold from ``--min-score`` (``[WAY=]SCORE,…``; a bare score sets both)."""
    min_score = dict.fromkeys(WAYS, default)
    for item in filter(None, (v.strip() for v in spec.split(","))):
        way, _, value = item.rpartition("=")
        if way and way not in WAYS:
            ap.error(f"--min-score {item}: the way is both or left+match, not {way!r}")
        try:
            score = float(value)
        except ValueError:
            score = math.nan
        if not 0.0 <= score <= 1.0:
            ap.error(f"--min-score {item}: the score is a number in [0, 1], not {value!r}")
        for w in [way] if way else WAYS:
            min_score[w] = score
    return min_score


def _thresholds_text(class_thresh: dict[str, float]) -> str:
    """``, red_block 0.2, green_block 0.2``: the classes whose threshold is their own."""
    return "".join(f", {label} {v:g}" for label, v in class_thresh.items())


def _band(lo: float, hi: float, fb: float) -> str:
    """A band of disparities px and the depths mm it spans (``fb`` = fx · baseline)."""
    if not math.isfinite(lo):
        return f"under {hi:.0f} px (beyond {fb / hi:.0f} mm)"
    if not math.isfinite(hi):
        return f"{lo:.0f} px and more (within {fb / lo:.0f} mm)"
    return f"{lo:.0f}–{hi:.0f} px ({fb / hi:.0f}–{fb / lo:.0f} mm)"


def scene_pairs(config: SceneConfig, renderer: Renderer, seed: int, n: int):
    """The rendered pairs ``(seed, 0 … n − 1)`` of ``config``: ``(render, truth)`` each."""
    for i in range(n):
        scene, render = render_pair(renderer, config, seed, i)
        yield render, pair_truth(scene, render)


_LOOP_VIEWS: dict[tuple[int, int, int], list[tuple[str, int, CameraPose]]] = {}  # one run per invocation


def _read_views(views_file: Path, key: dict[str, int]) -> list[tuple[str, int, CameraPose]]:
    """The views of ``key`` (``seed``, ``steps``, ``n``) in ``views_file``, each once, at most ``n``;
    lines of other keys, other frames or no JSON are passed over."""
    views: dict[tuple[str, int], CameraPose] = {}
    for line in views_file.read_text(encoding="utf-8").splitlines():
        try:
            v = json.loads(line)
            if v.get("frame") != "arm" or any(v.get(k) != key[k] for k in key):
                continue
            p = v["pose"]
            pose = CameraPose(
                np.asarray(p["position_mm"]),
                np.asarray(p["optical_axis"]),
                np.asarray(p["horizontal"]) if p.get("horizontal") else None,
            )
            views.setdefault((str(v["scenario"]), int(v["index"])), pose)
        except (ValueError, KeyError, TypeError, AttributeError):
            continue
    return [(scenario, index, pose) for (scenario, index), pose in views.items()][: key["n"]]


def loop_pairs(settings, seed: int, n: int, steps: int, views_file: Path | None = None):
    """``n`` views of the closed loop: each scenario of the demo (:data:`SCENARIOS`, from the demo's
    poorly placed camera; ``displaced`` from its own start) run on the scene of ``seed`` for ``steps``
    steps on the renderer's truth, in lockstep, on the simulated arm, ``ceil(n / 4)`` frames a scenario
    taken at evenly spaced steps (the last of every ``steps // ceil(n / 4)``), cut to ``n``: ``(render,
    truth)`` each, rendered again from the arm's pose the loop had there. These are the views
    ``left+match`` meets in the loop, where the test scenes range wider (nearer and farther, more cut
    by the border).

    The simulated arm moves on the host clock while the loop waits for its frames, so two runs' views
    differ a little (a slower machine's arm gets further between frames); within one invocation each
    ``(seed, steps, n)`` is run once. ``views_file``: JSON lines of the views' arm-frame poses
    (``frame`` ``"arm"``, ``seed``, ``steps``, ``n``, ``scenario``, ``index``, ``pose``); where it holds
    views of this ``(seed, steps, n)`` those are rendered again instead of running the loop (all or
    nothing), where it holds none the loop runs and they are added, so that two versions of the code
    are compared on the same views."""
    key = {"seed": seed, "steps": steps, "n": n}
    cache = (seed, steps, n)
    if cache not in _LOOP_VIEWS and views_file is not None and views_file.is_file():
        if found := _read_views(views_file, key):
            _LOOP_VIEWS[cache] = found
    if cache not in _LOOP_VIEWS:
        per = math.ceil(n / len(SCENARIOS))
        every = max(1, steps // per)
        views: list[tuple[str, int, CameraPose]] = []
        for scenario in SCENARIOS:
            poses: list[tuple[int, CameraPose]] = []

            def take(record, frame, poses=poses) -> None:
                if record.index % every == every - 1 and len(poses) < per:
                    poses.append((record.index, record.truth.pose))

            run_simulated(
                scenario,
                steps=steps,
                seed=seed,
                settings=settings,
                offset=demo_offset(scenario),
                observers=[Observer(take)],
            )
            views += [(scenario, index, pose) for index, pose in poses]
        _LOOP_VIEWS[cache] = views[:n]
        if views_file is not None:
            with open(views_file, "a", encoding="utf-8") as f:
                for scenario, index, pose in _LOOP_VIEWS[cache]:
                    line = {
                        "frame": "arm",
                        **key,
                        "scenario": scenario,
                        "index": index,
                        "pose": pose.to_json(),
                    }
                    f.write(json.dumps(line) + "\n")
    worlds: dict[str, SimWorld] = {}
    for scenario, index, pose in _LOOP_VIEWS[cache]:
        if scenario not in worlds:
            worlds[scenario] = scenario_world(
                scenario, steps=steps, seed=seed, settings=settings, offset=demo_offset(scenario)
            )
        yield worlds[scenario].render(index, pose)


def matcher_on_truth(
    pairs, label: str, settings
) -> tuple[list[float], dict[str, list[float]], dict[tuple[float, float], list]]:
    """The matcher alone: each object in view in the left eye given as the renderer draws it (its box,
    reference point and visible mask, as a perfect detector would), matched into the right eye as
    ``left+match`` does; its disparity against the truth of the pixels it compared (the median of
    ``fx · baseline / depth`` over the object's visible pixels inside the window) and of the reference
    point (a grasper's jaw tip; a block's centroid, whose disparity differs from its faces'); and per
    band of ``BANDS_PX`` ``[objects both eyes see, those placed, compared-pixel errors]``. ``pairs``:
    ``(render, truth)`` each; ``label`` names them in the printed line."""
    fb = settings.camera.fx * settings.camera.baseline_mm
    d_range = disparity_range_px(settings.camera, settings.pairing)
    err_window, err_ref, found, total = [], {"grasper": [], "block": []}, 0, 0
    # per band of true disparity: objects seen by both eyes, those placed within half their box's width
    # of their right-eye reference point (where the other eye's box still holds its true centre), and the
    # compared pixels' errors (banded by those pixels' true disparity)
    bands = {band: [0, 0, []] for band in BANDS_PX}
    n_pairs = 0
    for render, truth in pairs:
        n_pairs += 1
        height, width = render.left.image.shape[:2]
        objs = [o for o in truth.objects if o.left.in_view and o.left.box is not None]
        dets = []
        for o in objs:
            visible = render.left.instance_map == o.instance_id
            point = o.left.tip_px if o.left.tip_px is not None else None
            dets.append(Detection(o.label, 1.0, tuple(o.left.box), point, encode_rle(visible)))
        masks = [detection_mask(d, height, width) for d in dets]  # as drawn: match_detections grows them
        m = match_detections(
            dets, masks, render.left.image, render.right.image, d_range, settings.perception.match_min_score
        )
        for o, d, (x0, y0, x1, y1), (ax, ay), (sx, sy) in zip(
            objs, m.disparity_px, m.windows_px, m.at_px, m.slopes
        ):
            total += 1
            if o.right.in_view:
                d_true = _ref(o.left)[0] - _ref(o.right)[0]
                band = next(b for b in BANDS_PX if b[0] <= d_true < b[1])
                bands[band][0] += 1
                bands[band][1] += bool(abs(d - d_true) < 0.5 * (o.left.box[2] - o.left.box[0]))  # NaN: False
            if np.isnan(d):
                continue
            found += 1
            visible = render.left.instance_map == o.instance_id
            inside = np.zeros_like(visible)
            inside[int(y0) : int(np.ceil(y1)), int(x0) : int(np.ceil(x1))] = True
            pix = visible & inside
            # the matched plane at the compared pixels' median position, against their median truth
            rows, cols = np.nonzero(pix)
            d_pix = d + sx * (np.median(cols) - ax) + sy * (np.median(rows) - ay)
            d_pix_true = float(np.median(fb * render.left.inv_depth[pix]))
            err_window.append(abs(d_pix - d_pix_true))
            bands[next(b for b in BANDS_PX if b[0] <= d_pix_true < b[1])][2].append(err_window[-1])
            if o.right.in_view:
                group = "grasper" if o.left.tip_px is not None else "block"
                err_ref[group].append(abs(d - (_ref(o.left)[0] - _ref(o.right)[0])))
    print(
        f"matcher on the renderer's objects ({label}, {n_pairs} pairs, {total} objects in the left eye, {found} matched): "
        f"disparity error against the truth of the compared pixels median {np.median(err_window):.2f} px, "
        f"p90 {np.percentile(err_window, 90):.2f} px; against the reference point's: graspers' jaw tips "
        f"median {np.median(err_ref['grasper']):.2f} px, blocks' centroids {np.median(err_ref['block']):.2f} px"
    )
    _print_bands(bands, fb)
    return err_window, err_ref, bands


def _print_bands(bands: dict, fb: float) -> None:
    print(
        "  by true disparity: "
        + "; ".join(
            f"{_band(lo, hi, fb)}: placed {n_in} of the {n} both eyes see, error median "
            f"{np.median(errs) if errs else float('nan'):.2f} px over {len(errs)}"
            for (lo, hi), (n, n_in, errs) in bands.items()
        )
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0].replace("\n", " "))
    ap.add_argument(
        "--pairs",
        type=int,
        default=12,
        help="pairs a seed (with --views loop: ceil(n / 4) a scenario, cut to n)",
    )
    ap.add_argument(
        "--seed",
        default="77",
        help="the scene seed of the pairs (comma-separated: --pairs of each, pooled; with --views loop, e.g. 0,1)",
    )
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument(
        "--repeats",
        type=int,
        default=1,
        help="time each way this many times on each pair and keep the fastest (load spikes say nothing of the way)",
    )
    ap.add_argument("--weights", type=Path, default=None, help="a checkpoint (default: the shipped model)")
    ap.add_argument("--matcher-only", action="store_true", help="the matcher on the renderer's objects only")
    ap.add_argument(
        "--losses",
        action="store_true",
        help="list each object left+match's right eye loses (pair, class, true right box, why)",
    )
    ap.add_argument(
        "--matcher-seeds",
        default="7,99",
        help="more scene seeds for the matcher alone (scenes differ: one seed's figure can flatter it)",
    )
    ap.add_argument(
        "--views",
        choices=("test", "loop"),
        default="test",
        help="test: the test scenes' rendered pairs; loop: the closed loop's own views (loop_pairs)",
    )
    ap.add_argument("--loop-steps", type=int, default=60, help="with --views loop: each scenario's run")
    ap.add_argument(
        "--views-file",
        type=Path,
        default=None,
        help="with --views loop: the views' poses, read where there, written where not (the same views for two runs)",
    )
    ap.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="settings of the model's runs (perception.precision=float32, perception.compile=off, …)",
    )
    ap.add_argument(
        "--min-score",
        default="",
        metavar="[WAY=]SCORE,…",
        help="the detector's score threshold of each way (e.g. left+match=0.3; a bare number sets both ways; "
        "default: perception.min_score, as the loop runs it; left+match's blocks and graspers keep "
        "perception.one_look_min_score_block / _grasper where set)",
    )
    args = ap.parse_args()
    if args.views_file is not None and args.views != "loop":
        ap.error("--views-file keeps the loop's views: it goes with --views loop")
    torch.set_num_threads(args.threads)
    config = load_scene_config(TEST_SCENES) if TEST_SCENES.is_file() else SceneConfig()
    renderer = Renderer(config.camera)
    settings = settings_from_options(None, args.set, env={}).settings.model_copy(
        update={"camera": config.camera}
    )
    if args.views == "loop":  # the loop's own camera and settings (its scenes are its own)
        settings = settings_from_options(None, args.set, env={}).settings
        settings = settings.model_copy(
            update={"policy": settings.policy.model_copy(update={"stale_after_s": 3.0})}  # as loop_views.py
        )

    min_score = _min_scores(ap, args.min_score, settings.perception.min_score)  # refused before any work
    class_thresh = {
        w: class_min_scores(settings, w) for w in WAYS
    }  # classes with their own threshold, per way

    def pairs_of(seed: int):
        if args.views == "loop":
            return loop_pairs(settings, seed, args.pairs, args.loop_steps, args.views_file)
        return scene_pairs(config, renderer, seed, args.pairs)

    views = (
        "test scenes" if args.views == "test" else f"the loop's views, {args.loop_steps}-step runs on truth"
    )
    model_seeds = [int(s) for s in str(args.seed).split(",") if s.strip()]
    seeds = [*model_seeds, *(int(s) for s in args.matcher_seeds.split(",") if s.strip())]
    pooled, pooled_ref = [], {"grasper": [], "block": []}
    pooled_bands = {band: [0, 0, []] for band in BANDS_PX}
    for seed in seeds:
        window, ref, bands = matcher_on_truth(pairs_of(seed), f"{views}, seed {seed}", settings)
        pooled += window
        for group in pooled_ref:
            pooled_ref[group] += ref[group]
        for band, (n, n_in, errs) in bands.items():
            pooled_bands[band][0] += n
            pooled_bands[band][1] += n_in
            pooled_bands[band][2] += errs
    if len(seeds) > 1:
        print(
            f"matcher pooled over seeds {', '.join(map(str, seeds))}: compared pixels median {np.median(pooled):.3f} px "
            f"({len(pooled)} objects), jaw tips {np.median(pooled_ref['grasper']):.2f} px, blocks' centroids "
            f"{np.median(pooled_ref['block']):.2f} px"
        )
        _print_bands(pooled_bands, settings.camera.fx * settings.camera.baseline_mm)
    if args.matcher_only:
        return
    fb = settings.camera.fx * settings.camera.baseline_mm
    weights = args.weights or default_model_path()
    det = detector_for_loop(weights, settings)  # as the loop runs it (perception.proposals)
    ways = WAYS
    times: dict[str, list[float]] = {w: [] for w in ways}
    match_times: dict[str, list[float]] = {w: [] for w in ways}  # of which complete_stereo
    rows = ("both, no recovery", *ways)
    reports = {w: PerceptionReport(det.classes) for w in rows}
    # each eye on its own: left+match's left eye is both's, its right eye what matching made of it
    per_eye = {(w, eye): PerceptionReport(det.classes) for w in rows for eye in ("left", "right")}
    found: dict[str, list[StereoDetections]] = {w: [] for w in rows}
    phantoms = dict.fromkeys(rows, 0)  # detections of nothing, both eyes
    entries = []
    err_ref, err_surface, err_at = [], [], []
    recovered = 0
    outs: dict[str, tuple] = {}
    losses = dict.fromkeys(
        (
            "right eye's objects",
            "not in the left eye's view",
            "missed by the left eye's detector",
            "detected in the left eye, not placed by matching",
        ),
        0,
    )
    det.detect([np.zeros((settings.camera.height, settings.camera.width, 3), np.uint8)])  # warm-up
    for i, (render, truth) in enumerate(itertools.chain.from_iterable(map(pairs_of, model_seeds))):
        true = truth_detections(truth)
        entries.append(truth.to_json())
        left_rgb, right_rgb = render.left.image, render.right.image
        order = ways if i % 2 == 0 else ways[::-1]
        runs: dict[str, list[tuple[float, float]]] = {w: [] for w in ways}
        for _ in range(args.repeats):  # the ways alternate within each repeat too
            for way in order:
                det.score_thresh = min_score[way]
                det.class_score_thresh = class_thresh[way]
                t0 = time.perf_counter()
                if way == "both":
                    left, right = det.detect([left_rgb, right_rgb])
                    dets = StereoDetections(tuple(left), tuple(right))
                else:
                    (left,) = det.detect([left_rgb])
                    dets = StereoDetections(tuple(left), ())
                t1 = time.perf_counter()
                out, n = complete_stereo(
                    dets,
                    left_rgb,
                    right_rgb,
                    settings,
                    mode=way,
                    min_score=settings.perception.match_min_score,
                )
                runs[way].append((time.perf_counter() - t0, time.perf_counter() - t1))
                outs[way] = dets, out, n
        for way in order:
            total, matching = min(runs[way])  # the least load's: a repeat a spike of load hit says nothing
            times[way].append(total)
            match_times[way].append(matching)
            dets, out, n = outs[way]
            found[way].append(out)
            scored = [(way, out)]
            if way == "both":
                recovered += n
                found["both, no recovery"].append(dets)
                scored.append(("both, no recovery", dets))
            for name, seen in scored:
                for eye in ("left", "right"):
                    reports[name].add_detections(getattr(true, eye), getattr(seen, eye))
                    per_eye[name, eye].add_detections(getattr(true, eye), getattr(seen, eye))
                    phantoms[name] += _phantoms(getattr(true, eye), getattr(seen, eye))
        # where left+match's right eye loses objects: those the left eye does not see, those its
        # detector missed, those the matcher did not place on the right eye's centre
        out = found["left+match"][-1]
        for o in truth.objects:
            if o.right.box is None or o.right.visible_px < 20:
                continue
            losses["right eye's objects"] += 1
            if _centre_in(o.right.box, o.label, out.right):
                continue
            if o.left.box is None or o.left.visible_px < 20:
                why = "not in the left eye's view"
            elif not _centre_in(o.left.box, o.label, out.left):
                why = "missed by the left eye's detector"
            else:
                why = "detected in the left eye, not placed by matching"
            losses[why] += 1
            if args.losses:
                box = ", ".join(f"{v:.0f}" for v in o.right.box)
                print(f"  lost: pair {i}, {o.label}, right box ({box}): {why}")
        # the matched disparity of each paired object against the truth of the nearest true object
        result = pair_stereo(out.left, out.right, settings.camera, settings.classes, settings.pairing)
        for p in result.pairs:
            cands = [o for o in truth.objects if o.label == p.label and o.left.in_view]
            if not cands:
                continue
            o = min(cands, key=lambda o: np.hypot(*(np.subtract(_ref(o.left), p.left_px))))
            if np.hypot(*(np.subtract(_ref(o.left), p.left_px))) > 20.0:
                continue
            d = p.left_px[0] - p.right_px[0]
            err_ref.append(abs(d - (_ref(o.left)[0] - _ref(o.right)[0])))
            # the truth at the point the detection names (its tip or box centre), where that lies on it
            px, py = (int(round(v)) for v in p.left_px)
            if 0 <= py < render.left.instance_map.shape[0] and 0 <= px < render.left.instance_map.shape[1]:
                if render.left.instance_map[py, px] == o.instance_id:
                    err_at.append(abs(d - fb * float(render.left.inv_depth[py, px])))
            visible = render.left.instance_map == o.instance_id
            err_surface.append(abs(d - float(np.median(fb * render.left.inv_depth[visible]))))
        print(
            f"pair {i}: both {times['both'][-1]:.2f} s, left+match {times['left+match'][-1]:.2f} s",
            flush=True,
        )
    med = {w: float(np.median(times[w])) for w in ways}
    print(f"load average {os.getloadavg()[0]:.1f} on 2 cores")
    print(
        f"\n{len(times['both'])} pairs {settings.camera.width}×{settings.camera.height} ({views}, seed{'s' if len(model_seeds) > 1 else ''} {args.seed}), "
        f"torch threads {args.threads}, "
        f"model {weights.name}, {settings.perception.proposals} proposals, {det.precision}"
        f"{', compiled' if det.compiled else ''}"
        + (f" ({' '.join(args.set)})" if args.set else "")
        + (f", the fastest of {args.repeats} timings a pair" if args.repeats > 1 else "")
    )
    for w in rows:
        acc = reports[w].summary()["accuracy"]
        st = stereo_errors(entries, found[w], settings).summary()
        e = st["error_mm"]
        print(
            f"{w:<17} {f'perception {med[w]:.3f} s/pair (median)' if w in med else '':<35}  accuracy (paper's, both eyes) {100 * acc:.1f} %  "
            f"(left eye {100 * per_eye[w, 'left'].accuracy():.1f} %, right eye "
            f"{100 * per_eye[w, 'right'].accuracy():.1f} %)  "
            f"stereo found {100 * (st['found'] or 0):.1f} % of {st['expected']}, 3-D error median "
            f"{e['median'] if e['median'] is None else round(e['median'], 2)} mm  "
            f"detections of nothing {phantoms[w]}"
            + (f"  (min score {min_score[w]:g}{_thresholds_text(class_thresh[w])})" if w in min_score else "")
        )
    print(f"speed-up left+match / both: {med['both'] / med['left+match']:.2f}×")
    print(
        "of which matching (complete_stereo; the rest is the network): "
        + ", ".join(f"{w} {float(np.median(match_times[w])):.3f} s/pair (median)" for w in ways)
    )
    if err_ref:
        print(
            f"left+match matched disparity error: median {np.median(err_ref):.2f} px against the reference "
            f"point's truth, {np.median(err_surface):.2f} px against the visible surface's "
            f"(median per-pixel truth), over {len(err_ref)} paired objects; {np.median(err_at):.2f} px against "
            f"the truth at the point the detection names, over the {len(err_at)} whose point lies on the object"
        )
    print(f"both: {recovered} one-eye detections completed in the other eye by matching")
    total, *why = losses.items()
    print(
        f"left+match's right eye: of the {total[1]} objects it sees, not found "
        f"{sum(n for _, n in why)}: " + ", ".join(f"{name} {n}" for name, n in why)
    )
    # what matching could add at most: every object the left eye's detector found placed in the right
    # eye; the rest of the gap to both is the detector's (and the eye it did not look with)
    unplaced = losses["detected in the left eye, not placed by matching"]
    eyes = [per_eye["left+match", eye] for eye in ("left", "right")]
    found_n = [sum(r.found.values()) for r in eyes]
    total_n = [sum(r.total.values()) for r in eyes]
    print(
        "left+match with every object its left eye's detector found placed in the right eye (a perfect "
        f"matcher): right eye {100 * (found_n[1] + unplaced) / max(1, total_n[1]):.1f} %, both eyes "
        f"{100 * (sum(found_n) + unplaced) / max(1, sum(total_n)):.1f} % (both: "
        f"{100 * reports['both'].summary()['accuracy']:.1f} %)"
    )


if __name__ == "__main__":
    main()
