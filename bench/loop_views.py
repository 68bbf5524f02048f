"""The views the closed loop produces (issue 14): what the camera sees, run by run, beside what the training
scenes draw.

Runs each scenario in closed loop on the simulated arm (perception: the renderer's ground truth, or a model
with ``--weights``) and measures every frame in the scene's own frame, the frame ``SceneConfig``'s ranges
are drawn in: distance from the camera to the board point on the optical axis (``distance_mm``), elevation
of the optical axis below the horizontal (``elevation_deg``), its azimuth (``azimuth_deg``), roll (the
camera's horizontal out of the board plane), where the axis meets the board relative to its centre
(``target_spread_mm``), the camera-to-object distances, the share of objects cut by the image border, of
grasper tips outside the image, and the graspers' visible length in the image (their box diagonal, px).
Prints p5 / median / p95 and the range of each, and with ``--poses-out`` writes every frame's scene-frame
pose as JSON lines (``ravencam synth --poses FILE --run-scenario none`` renders fresh scenes from them).
The policy's stale-frame limit is raised to 3 s, as ``ravencam demo`` does with a model: the simulated
scene waits for each frame, and on a loaded machine rendering alone can exceed the 0.5 s default.

Run: ``python bench/loop_views.py [--steps 80] [--seeds 0,1] [--scenarios ...] [--weights W]``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ravencam.config.loader import load_settings
from ravencam.pipeline.demo import run_simulated
from ravencam.scene.onpolicy import view_of_pose
from ravencam.sources.world import SCENARIOS, SimWorld, demo_offset

FIELDS = (
    "distance_mm",
    "elevation_deg",
    "azimuth_deg",
    "roll_deg",
    "target_offset_mm",
    "object_distance_mm",
    "cut_by_border",
    "tip_out_of_view",
    "grasper_length_px",
)


def frame_figures(truth, world: SimWorld) -> dict[str, list[float]]:
    """One frame's figures (lists: per-object figures have one entry per object)."""
    pose = world.scene_pose(truth.pose)
    view = view_of_pose(pose)
    out: dict[str, list[float]] = {k: [] for k in FIELDS}
    for k in ("distance_mm", "elevation_deg", "azimuth_deg", "roll_deg", "target_offset_mm"):
        out[k].append(view[k])
    cam = truth.camera
    for obj in truth.objects:
        out["object_distance_mm"].append(float(obj.depth_mm))
        et = obj.left
        out["cut_by_border"].append(float(et.truncated))
        if obj.tip_mm is not None:
            x, y = et.tip_px
            out["tip_out_of_view"].append(float(not (0 <= x <= cam.width and 0 <= y <= cam.height)))
            if et.box is not None:
                x1, y1, x2, y2 = et.box
                out["grasper_length_px"].append(float(np.hypot(x2 - x1, y2 - y1)))
    return out


class Observer:
    """A loop observer that hands each step to ``on_step(step, frame)``."""

    def __init__(self, on_step) -> None:
        self.on_step = on_step

    def on_start(self, info) -> None:
        pass

    def on_end(self, summary) -> None:
        pass


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=80)
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--weights", type=Path, default=None, help="a model's checkpoint (default: truth)")
    ap.add_argument("--poses-out", type=Path, default=None)
    args = ap.parse_args()
    settings = load_settings(None, {}, {}).settings
    # The simulated scene waits for perception (and rendering): on a loaded machine a frame takes longer than
    # the policy's 0.5 s stale limit, and a loop that holds on every frame records no views (the demo does so).
    settings = settings.model_copy(
        update={"policy": settings.policy.model_copy(update={"stale_after_s": 3.0})}
    )
    perceive = None
    if args.weights is not None:
        from ravencam.pipeline.perceive import model_perceiver

        perceive = model_perceiver(args.weights)
    totals: dict[str, list[float]] = {k: [] for k in FIELDS}
    poses = open(args.poses_out, "w", encoding="utf-8") if args.poses_out else None
    for scenario in args.scenarios.split(","):
        offset = demo_offset(scenario)  # the demo's start: poorly placed
        for seed in (int(s) for s in args.seeds.split(",")):
            world = SimWorld.scenario(
                scenario,
                seed=seed,
                frames=args.steps,
                camera=settings.camera,
                offset=offset,
                geometry=settings.arm.geometry,
            )
            per_run: dict[str, list[float]] = {k: [] for k in FIELDS}

            def on_step(record, frame, world=world, per_run=per_run, scenario=scenario, seed=seed):
                for k, v in frame_figures(record.truth, world).items():
                    per_run[k].extend(v)
                if poses is not None:
                    p = world.scene_pose(record.truth.pose)
                    poses.write(
                        json.dumps(
                            {"scenario": scenario, "seed": seed, "index": record.index, "pose": p.to_json()}
                        )
                        + "\n"
                    )

            run_simulated(
                scenario,
                steps=args.steps,
                seed=seed,
                settings=settings,
                perceive=perceive,
                offset=offset,
                observers=[Observer(on_step)],
            )
            d, e = np.array(per_run["distance_mm"]), np.array(per_run["elevation_deg"])
            print(
                f"{scenario:<12} seed {seed}: distance {d.min():.0f}–{d.max():.0f} mm, elevation "
                f"{e.min():.0f}–{e.max():.0f}°, cut {100 * np.mean(per_run['cut_by_border']):.0f} %, tips out "
                f"{100 * np.mean(per_run['tip_out_of_view'] or [0]):.0f} %",
                flush=True,
            )
            for k in FIELDS:
                totals[k].extend(per_run[k])
    if poses is not None:
        poses.close()
    print(
        f"\n{'figure':<20} {'p5':>8} {'median':>8} {'p95':>8} {'min':>8} {'max':>8}  (perception: "
        f"{args.weights or 'truth'}, {args.steps} steps, seeds {args.seeds})"
    )
    for k in FIELDS:
        v = np.array(totals[k])
        if k in ("cut_by_border", "tip_out_of_view"):
            print(f"{k:<20} {100 * v.mean():7.1f}% of {len(v)}")
            continue
        print(
            f"{k:<20} {np.percentile(v, 5):8.1f} {np.median(v):8.1f} {np.percentile(v, 95):8.1f} "
            f"{v.min():8.1f} {v.max():8.1f}"
        )


if __name__ == "__main__":
    main()
