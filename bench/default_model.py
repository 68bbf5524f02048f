"""The shipped model (or ``--weights``) on rendered pairs: latency and accuracy of the inference options,
each as a ratio against native 720p in the same run.

The shipped model was trained at 540 px (short side). ``Detector`` runs it at that size on 1280×720
frames (``native_resolution=None``, auto) instead of at the frames' own size (``True``, what a model
trained near 720 px gets). Every way but one folds the BatchNorms into the convolutions
(``fuse_bn``, the default); "BatchNorm not folded" shows what that saves. The other ways (issue 14): bfloat16 autocast (``Detector(bf16=True)``), fewer
RPN proposals for the box head (``proposals``; torchvision's default keeps 1000), a smaller working size
(``short_side_px``: 480 and 432 px), int8 from the activation ranges recorded for the weights
(``Detector.quantize``, ``ravencam.perception.int8``), the backbone through torch.compile as well
(``Detector.compile``, compiled on the way's first pair, which is not timed), nested parts kept
(``nested_inside=None``; every other way drops them). All use the same weights, in the same run, on the same rendered pairs (seeds (``--seed``, i),
test-scene ranges of recipes/model/test-scenes.toml when present): stereo-pair latency (median of
``--repeats`` per pair, the ways interleaved), the paper's accuracy on both eyes, the RMS error of the
matched boxes' centres, the median error of the graspers' jaw tips (px) and the detections that match
no object (the confusion matrix's background row).
Run ``python bench/default_model.py --help``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from ravencam.perception.default_model import default_model_path
from ravencam.perception.detector import Detector
from ravencam.perception.int8 import ranges_for_weights
from ravencam.perception.metrics import PerceptionReport
from ravencam.scene import SceneConfig, load_scene_config, truth_detections
from ravencam.scene.dataset import render_pair
from ravencam.scene.render import Renderer
from ravencam.scene.truth import pair_truth

TEST_SCENES = Path(__file__).resolve().parents[1] / "recipes" / "model" / "test-scenes.toml"


def _int8(detector: Detector, weights: Path) -> Detector:
    """``detector`` in int8, from the ranges beside ``weights`` (the shipped model's) or calibrated now."""
    ranges, source = ranges_for_weights(detector, weights, log=print)
    detector.quantize(ranges, source=str(source))
    return detector


def _compiled(detector: Detector) -> Detector:
    """``detector`` with its backbone through torch.compile (compiled on its first, untimed, pair)."""
    detector.compile(log=print)
    return detector


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=6, help="rendered pairs")
    ap.add_argument("--repeats", type=int, default=3, help="timed calls per pair and way")
    ap.add_argument("--seed", type=int, default=77)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--weights", type=Path, default=None, help="a checkpoint (default: the shipped model)")
    ap.add_argument("--ways", default=None, help="comma-separated subset of the ways")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    config = load_scene_config(TEST_SCENES) if TEST_SCENES.is_file() else SceneConfig()
    renderer = Renderer(config.camera)
    weights = args.weights or default_model_path()

    makers = {
        "native 720p": lambda: Detector.from_checkpoint(weights, native_resolution=True),
        "training size (auto)": lambda: Detector.from_checkpoint(weights),
        "BatchNorm not folded": lambda: Detector.from_checkpoint(weights, fuse_bn=False),
        "bf16": lambda: Detector.from_checkpoint(weights, bf16=True),
        "300 proposals": lambda: Detector.from_checkpoint(weights, proposals=300),
        "100 proposals": lambda: Detector.from_checkpoint(weights, proposals=100),
        "50 proposals": lambda: Detector.from_checkpoint(weights, proposals=50),
        "480 px": lambda: Detector.from_checkpoint(weights, short_side_px=480),
        "432 px": lambda: Detector.from_checkpoint(weights, short_side_px=432),
        "100 proposals + 480 px": lambda: Detector.from_checkpoint(weights, proposals=100, short_side_px=480),
        "100 proposals + 432 px": lambda: Detector.from_checkpoint(weights, proposals=100, short_side_px=432),
        "100 proposals + bf16": lambda: Detector.from_checkpoint(weights, bf16=True, proposals=100),
        "bf16 + 300 proposals": lambda: Detector.from_checkpoint(weights, bf16=True, proposals=300),
        "native + 300 proposals": lambda: Detector.from_checkpoint(
            weights, native_resolution=True, proposals=300
        ),
        "native + bf16 + 300 proposals": lambda: Detector.from_checkpoint(
            weights, native_resolution=True, bf16=True, proposals=300
        ),
        "100 proposals (nested kept)": lambda: Detector.from_checkpoint(
            weights, proposals=100, nested_inside=None
        ),
        "int8": lambda: _int8(Detector.from_checkpoint(weights), weights),
        "100 proposals + int8": lambda: _int8(Detector.from_checkpoint(weights, proposals=100), weights),
        "100 proposals + int8 + compiled": lambda: _compiled(
            _int8(Detector.from_checkpoint(weights, proposals=100), weights)
        ),
        "100 proposals + bf16 + compiled": lambda: _compiled(
            Detector.from_checkpoint(weights, bf16=True, proposals=100)
        ),
    }
    chosen = args.ways.split(",") if args.ways else list(makers)
    ways = {k: makers[k]() for k in makers if k in chosen or k == "native 720p"}
    times = {k: [] for k in ways}
    reports = {k: PerceptionReport(next(iter(ways.values())).classes) for k in ways}
    for i in range(args.pairs):
        scene, render = render_pair(renderer, config, args.seed, i)
        truth = truth_detections(pair_truth(scene, render))
        images = [render.left.image, render.right.image]
        for name, det in ways.items():  # warm-up, and the detections scored
            left, right = det.detect(images)
            reports[name].add_detections(truth.left, left)
            reports[name].add_detections(truth.right, right)
        for _ in range(args.repeats):
            for name, det in ways.items():  # interleaved: a change in load hits both alike
                t0 = time.perf_counter()
                det.detect(images)
                times[name].append(time.perf_counter() - t0)
    base = float(np.median(times["native 720p"]))
    print(
        f"{weights.name} on {args.pairs} rendered 1280×720 pairs, {args.threads} threads, "
        f"median of {args.repeats} calls per pair"
    )
    print(
        f"{'way':<32} {'s/pair':>8} {'speed-up':>9} {'accuracy':>9} {'graspers':>9} {'blocks':>8} "
        f"{'centre RMS px (h/v)':>20} {'tip px':>7} {'unmatched':>9}"
    )
    for name in ways:
        t = float(np.median(times[name]))
        s = reports[name].summary()
        g, rms, tip = s["per_group"], s["rms_centre_error_px"], s["tip_error_px"]
        centre = f"{rms['horizontal']:.2f} / {rms['vertical']:.2f}" if rms["matches"] else "-"
        tip_px = f"{tip['median']:.2f}" if tip["count"] else "-"
        unmatched = int(np.sum(np.asarray(s["confusion"]["rows_true_cols_predicted"])[-1, :-1]))
        print(
            f"{name:<32} {t:8.3f} {base / t:8.2f}× {100 * s['accuracy']:8.1f}% "
            f"{100 * g['grasper']['accuracy']:8.1f}% {100 * g['block']['accuracy']:7.1f}% {centre:>20} {tip_px:>7} {unmatched:>9}"
        )


if __name__ == "__main__":
    main()
