"""Perception benchmark: stereo-pair latency per builder, ours against the naive use, and training speed.

For each builder, one set of random weights (nothing is downloaded) serves both ways in the same run:

- ours: :class:`ravencam.perception.Detector` — both eyes in one batched forward pass at native
  resolution under ``torch.inference_mode``, weights in channels-last order, masks encoded as RLE, jaw
  tips taken from the masks;
- naive: two separate ``model([image])`` calls under ``torch.no_grad`` with torchvision's default resize
  (short side 800, long side at most 1333: 1280×720 becomes 1422×800).

Both use the same weights, score threshold (0.05, torchvision's default), NMS and cap on detections
per image (10: a dry-lab scene holds at most 8 objects; random weights would otherwise fill any cap
with junk whose mask pasting swamps the network), so their detection counts agree. Training speed is
images/s of SGD steps at torchvision's default resize, batch 1, heads trained (``ravencam train``'s
default).
Run ``python bench/perception.py --help``.
"""

from __future__ import annotations

import argparse
import copy
import time

import numpy as np
import torch

from ravencam.config import DEFAULT_CLASSES
from ravencam.perception.detector import Detector
from ravencam.perception.models import ARCHITECTURES, Preprocess, build_model, set_trainable_layers


def scene(width: int, height: int, seed: int) -> np.ndarray:
    """A BGR test image: textured background, a few bright blocks and two bars from the sides."""
    import cv2

    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.integers(40, 120, (height, width, 3), dtype=np.uint8), (0, 0), 3)
    for _ in range(5):
        x, y = int(rng.uniform(0.1, 0.9) * width), int(rng.uniform(0.5, 0.9) * height)
        s = int(0.04 * width)
        cv2.rectangle(img, (x, y), (x + s, y + s), (40, 40, 220) if rng.random() < 0.5 else (40, 200, 40), -1)
    for side in (0, width):
        cv2.line(
            img,
            (side, int(0.4 * height)),
            (width // 2 + (80 if side else -80), height // 2),
            (200, 200, 200),
            max(4, width // 60),
        )
    return img


def timed_pair(fn_a, fn_b, repeats: int) -> tuple[float, float]:
    """Fastest of ``repeats`` calls of each, after one warm-up call each, the two interleaved so that a
    change in the machine's load hits both alike (the CPU is shared: the minimum is the least disturbed)."""
    fn_a()
    fn_b()
    times_a, times_b = [], []
    for _ in range(repeats):
        for fn, times in ((fn_a, times_a), (fn_b, times_b)):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
    return min(times_a), min(times_b)


def timed(fn, repeats: int) -> float:
    """Fastest of ``repeats`` calls after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def bench_builder(
    arch: str,
    left: np.ndarray,
    right: np.ndarray,
    repeats: int,
    train_steps: int,
    score_thresh: float,
    max_detections: int,
) -> dict[str, float]:
    torch.manual_seed(0)
    model = build_model(arch, len(DEFAULT_CLASSES.ids) + 1, preprocess=Preprocess()).eval()
    plain = copy.deepcopy(model)  # the same weights for the naive use, in PyTorch's default layout
    detector = Detector(
        model, DEFAULT_CLASSES, device="cpu", score_thresh=score_thresh, max_detections=max_detections
    )
    counts = {}

    def ours() -> None:
        dets = detector.detect([left[:, :, ::-1].copy(), right[:, :, ::-1].copy()])
        counts["ours"] = sum(len(d) for d in dets)

    tensors = [
        torch.from_numpy(im[:, :, ::-1].copy()).permute(2, 0, 1).float().div(255) for im in (left, right)
    ]

    for name in ("score_thresh", "nms_thresh", "detections_per_img"):  # the same thresholds both ways
        setattr(plain.roi_heads, name, getattr(model.roi_heads, name))

    def naive() -> None:
        with torch.no_grad():  # torchvision's default resize: 800 px short side, 1333 at most
            counts["naive"] = sum(len(plain([t])[0]["boxes"]) for t in tensors)

    t_ours, t_naive = timed_pair(ours, naive, repeats)
    default_proposals = model.rpn._post_nms_top_n["testing"]
    model.rpn._post_nms_top_n["testing"] = 300  # what Detector(proposals=300) sets
    t_ours_300 = timed(ours, repeats)
    model.rpn._post_nms_top_n["testing"] = default_proposals

    model = plain.train()  # as ravencam train runs it
    set_trainable_layers(model, "heads")  # ravencam train's default, the paper's
    opt = torch.optim.SGD([p for p in model.parameters() if p.requires_grad], lr=1e-3, momentum=0.9)
    h, w = left.shape[:2]
    target = {
        "boxes": torch.tensor([[0.4 * w, 0.5 * h, 0.5 * w, 0.6 * h]]),
        "labels": torch.tensor([3]),
        "masks": torch.zeros((1, h, w), dtype=torch.uint8),
    }
    target["masks"][0, int(0.5 * h) : int(0.6 * h), int(0.4 * w) : int(0.5 * w)] = 1

    def step() -> None:
        loss = sum(model([tensors[0]], [target]).values())
        opt.zero_grad()
        loss.backward()
        opt.step()

    t_step = timed(step, train_steps)
    return {
        "ours_300_s": t_ours_300,
        "ours_s": t_ours,
        "naive_s": t_naive,
        "speedup": t_naive / t_ours,
        "train_img_s": 1.0 / t_step,
        "dets_ours": counts["ours"],
        "dets_naive": counts["naive"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--builders", nargs="+", default=list(ARCHITECTURES), choices=ARCHITECTURES)
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--height", type=int, default=720)
    ap.add_argument("--repeats", type=int, default=3, help="timed calls per measurement (after a warm-up)")
    ap.add_argument("--train-steps", type=int, default=2, help="timed training steps per builder")
    ap.add_argument("--score-thresh", type=float, default=0.05, help="both ways (torchvision's default)")
    ap.add_argument(
        "--max-detections", type=int, default=10, help="both ways; a dry-lab scene holds at most 8 objects"
    )
    ap.add_argument("--threads", type=int, default=torch.get_num_threads())
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    left, right = scene(args.width, args.height, 1), scene(args.width, args.height, 2)

    print(
        f"perception bench: stereo pair {args.width}×{args.height} per eye, CPU, {args.threads} threads, "
        f"torch {torch.__version__}, fastest of {args.repeats} (interleaved)"
    )
    header = (
        f"{'builder':<18} {'ours (s/pair)':>14} {'naive (s/pair)':>15} {'speed-up':>9} "
        f"{'ours, 300 proposals':>20} {'speed-up':>9} {'train img/s':>12} {'dets o/n':>9}"
    )
    print(header)
    print("-" * len(header))
    for arch in args.builders:
        r = bench_builder(
            arch, left, right, args.repeats, args.train_steps, args.score_thresh, args.max_detections
        )
        print(
            f"{arch:<18} {r['ours_s']:>14.3f} {r['naive_s']:>15.3f} {r['speedup']:>8.2f}× "
            f"{r['ours_300_s']:>20.3f} {r['naive_s'] / r['ours_300_s']:>8.2f}× "
            f"{r['train_img_s']:>12.3f} {r['dets_ours']:>4}/{r['dets_naive']:<4}",
            flush=True,
        )
    print(
        "ours: Detector, both eyes in one batch at native resolution, inference mode, channels-last, "
        "RLE masks and tips; "
        "naive: two model([image]) calls at torchvision's default resize (800 px short side)."
    )
    print(
        "ours, 300 proposals: the same with Detector(proposals=300) instead of torchvision's 1000 per image."
    )


if __name__ == "__main__":
    main()
