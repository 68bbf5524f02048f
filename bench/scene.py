"""Benchmark of ravencam.scene: stereo pairs per second at 1280×720 and the time per stage.

    .venv/bin/python bench/scene.py [--pairs 30] [--width 1280 --height 720]

Rows: the renderer on random scenes (the figure the issue asks ≥ 10 pairs/s of), the same with truth,
the whole dataset path (scene draw, render, truth with RLE masks, image encoding), and, as the
baseline of the same run, the board alone (no objects), which is what every pair pays regardless.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import cv2
import numpy as np

from ravencam.config import StereoCamera
from ravencam.scene import Renderer, SceneConfig, pair_truth, random_scene
from ravencam.scene.model import Scene

CPU = {}  # seconds of CPU (all threads) per item, by the wall time it was measured with


def _timed(fn, items):
    """Wall seconds per item; the CPU seconds per item go to ``CPU`` (the machine is shared: a busy
    neighbour inflates wall time, hardly CPU time)."""
    start, cpu = time.perf_counter(), time.process_time()
    for item in items:
        fn(item)
    wall = (time.perf_counter() - start) / len(items)
    CPU[wall] = (time.process_time() - cpu) / len(items)
    return wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=30)
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=720)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    camera = StereoCamera().scaled(args.width, args.height)
    cfg = SceneConfig(camera=camera)
    renderer = Renderer(camera)
    seeds = [[args.seed, i] for i in range(args.pairs)]
    t_draw = _timed(lambda s: random_scene(cfg, s), seeds)
    scenes = [random_scene(cfg, s) for s in seeds]
    renderer.render(*scenes[0])  # warm caches and OpenCV's thread pool

    stages: dict[str, float] = {}

    def render(item):
        pair = renderer.render(*item)
        for k, v in pair.timings_s.items():
            stages[k] = stages.get(k, 0.0) + v
        return pair

    t_render = _timed(render, scenes)
    t_render_only = _timed(lambda item: renderer.render(*item, want_coverage=False), scenes)
    pairs = [renderer.render(*item) for item in scenes]
    t_truth = _timed(lambda i: pair_truth(scenes[i][0], pairs[i]), range(len(scenes)))
    t_truth_json = _timed(
        lambda i: json.dumps(pair_truth(scenes[i][0], pairs[i]).to_json(pairs[i])), range(len(scenes))
    )
    t_jpg = _timed(
        lambda p: [
            cv2.imencode(".jpg", cv2.cvtColor(e.image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
            for e in (p.left, p.right)
        ],
        pairs,
    )
    t_png = _timed(
        lambda p: [
            cv2.imencode(".png", cv2.cvtColor(e.image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 1])
            for e in (p.left, p.right)
        ],
        pairs,
    )
    boards = [(Scene(s.board, lighting=s.lighting, imaging=s.imaging), pose) for s, pose in scenes]
    t_board = _timed(lambda item: renderer.render(*item), boards)
    t_dataset = t_draw + t_render + t_truth_json + t_jpg
    CPU[t_dataset] = sum(CPU[t] for t in (t_draw, t_render, t_truth_json, t_jpg))

    n_obj = np.mean([len(s.render_parts()) for s, _ in scenes])
    print(
        f"ravencam.scene benchmark: {args.pairs} random scenes at {args.width}×{args.height}, "
        f"{n_obj:.0f} convex parts per scene on average"
    )
    print()
    print(
        f"{'what':<44}{'ms / pair':>11}{'pairs / s':>11}{'CPU ms':>9}{'CPU pairs/s':>13}{'× board only':>14}"
    )
    rows = [
        ("board only (baseline: no objects)", t_board),
        ("render (images, masks, depth, coverage)", t_render),
        ("render without coverage (closed loop)", t_render_only),
        ("truth (flags, boxes, fractions)", t_truth),
        ("truth + RLE masks + JSON", t_truth_json),
        ("scene draw (random_scene)", t_draw),
        ("encode two JPEG (q 95)", t_jpg),
        ("encode two PNG (level 1)", t_png),
        ("dataset pair: draw + render + truth + JPEG", t_dataset),
    ]
    for name, t in rows:
        cpu = CPU.get(t, float("nan"))
        print(
            f"{name:<44}{t * 1e3:>11.1f}{1.0 / t:>11.1f}{cpu * 1e3:>9.1f}{1.0 / cpu:>13.1f}{t / t_board:>14.2f}"
        )
    print()
    print("render stages, both eyes together:")
    print(f"{'stage':<44}{'ms / pair':>11}{'share':>11}")
    total = sum(stages.values())
    for k, v in stages.items():
        print(f"{k:<44}{v / len(scenes) * 1e3:>11.1f}{v / total:>11.0%}")
    verdict = "meets" if 1.0 / t_render >= 10 else "misses"
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print()
    print(
        f"renderer: {1.0 / t_render:.1f} pairs/s wall ({1.0 / CPU[t_render]:.1f} per CPU second), "
        f"{verdict} the 10 pairs/s target; load average {load:.1f} on {os.cpu_count()} cores"
    )


if __name__ == "__main__":
    main()
