"""Geometry and rules benchmark (issue 2).

1. One frame of 20 detections per eye, pairing → triangulation → rules (``analyze_frame``): median
   latency (target ≤ 200 µs).
2. The replay case: 10,000 recorded frames of paired points. The batch form (``triangulate_batch`` +
   ``propose_batch``) against calling the per-frame functions (``triangulate`` + ``propose``) in a loop,
   same run (target ≥ 10×).

Run: ``.venv/bin/python bench/geometry.py [--frames N]``.
"""

from __future__ import annotations

import argparse
import gc
import statistics
import time

import numpy as np

from ravencam.config import Settings, StereoCamera
from ravencam.control import propose, propose_batch
from ravencam.geometry import (
    CameraPose,
    Detection,
    StereoDetections,
    stack_bases,
    triangulate,
    triangulate_batch,
)
from ravencam.pipeline import analyze_frame


def scene(rng: np.random.Generator, n: int, camera: StereoCamera) -> StereoDetections:
    labels = ["left_grasper", "right_grasper", "red_block", "green_block"]
    left, right = [], []
    for k in range(n):
        x, y, disp = rng.uniform(420, 1130), rng.uniform(80, 640), rng.uniform(110, 300)
        lab, w, h = labels[k % 4], rng.uniform(20, 60), rng.uniform(20, 60)
        left.append(Detection(lab, 0.9, (x - w, y - h, x + w, y + h)))
        xr, yr = x - disp, y + rng.normal(0, 2)
        right.append(Detection(lab, 0.9, (xr - w, yr - h, xr + w, yr + h)))
    rng.shuffle(right)
    return StereoDetections(tuple(left), tuple(right))


def per_frame_latency(repeats: int) -> tuple[float, int]:
    rng = np.random.default_rng(0)
    settings = Settings()
    pose = CameraPose(np.array([0.0, 100, 0]), np.array([1.0, -0.5, 0]))
    frames = [scene(rng, 20, settings.camera) for _ in range(50)]
    for f in frames[:5]:
        analyze_frame(f, pose, settings)  # warm up
    times, paired = [], 0
    gc.disable()  # as timeit does: collector pauses are not the function's cost
    for k in range(repeats):
        f = frames[k % len(frames)]
        t0 = time.perf_counter()
        a = analyze_frame(f, pose, settings)
        times.append(time.perf_counter() - t0)
        paired += len(a.pairing.pairs)
    gc.enable()
    return statistics.median(times), paired // repeats


def replay(frames: int) -> tuple[float, float, int]:
    rng = np.random.default_rng(1)
    camera = StereoCamera()
    n = 8
    poses = [
        CameraPose(rng.normal(size=3) * 20, [1, rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5)])
        for _ in range(frames)
    ]
    left = np.stack([rng.uniform([200, 100], [1100, 600], (n, 2)) for _ in range(frames)])
    right = left - np.stack([rng.uniform(110, 300, (frames, n)), rng.normal(0, 1, (frames, n))], axis=-1)
    right[rng.random((frames, n)) < 0.2] = np.nan  # unpaired slots
    positions, bases = stack_bases(poses)

    t0 = time.perf_counter()
    tri = triangulate_batch(left, right, camera, positions, bases)
    batch = propose_batch(tri.points_arm, tri.valid, positions, bases, camera=camera)
    t_batch = time.perf_counter() - t0

    t0 = time.perf_counter()
    loop = []
    for f in range(frames):
        t = triangulate(left[f], right[f], camera, poses[f])
        loop.append(propose(t.points_arm[t.valid], poses[f], camera=camera))
    t_loop = time.perf_counter() - t0

    mismatches = sum(batch.axes(f) != (p.zoom, p.tilt, p.pan) for f, p in enumerate(loop))
    return frames / t_batch, frames / t_loop, mismatches


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=10_000)
    ap.add_argument("--repeats", type=int, default=2000)
    args = ap.parse_args()
    median_s, paired = per_frame_latency(args.repeats)
    batch_fps, loop_fps, mismatches = replay(args.frames)
    rows = [
        ("per-frame median (20 dets/eye, pairing → rules)", f"{median_s * 1e6:.0f} µs", "≤ 200 µs"),
        ("  pairs found per frame", f"{paired}", "20"),
        (f"batch replay ({args.frames} frames)", f"{batch_fps:,.0f} frames/s", ""),
        ("loop replay (per-frame functions)", f"{loop_fps:,.0f} frames/s", ""),
        ("batch / loop", f"{batch_fps / loop_fps:.1f}×", "≥ 10×"),
        ("batch ≠ loop decisions", f"{mismatches}", "0"),
    ]
    width = max(len(r[0]) for r in rows)
    print(f"{'measure':<{width}}  {'value':>18}  target")
    for name, value, target in rows:
        print(f"{name:<{width}}  {value:>18}  {target}")


if __name__ == "__main__":
    main()
