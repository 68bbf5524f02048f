"""Closed-loop benchmark (issue 7): the paper's rules against ravencam's defaults, same scenarios, same run.

Each scenario runs with the simulated arm (our firmware's personality) on a pty, the rendered scene and
perception from the renderer's ground truth, once with ``preset = paper`` (single-frame rules, no
temporal policy) and once with the defaults, over several scene seeds (one scene is one draw; the
figures move a lot from scene to scene). Printed per scenario and rules, over the seeds: mean share of
frames with every object in view and the worst seed's, mean centring error (× h_visible, median per run),
mean moves per minute, reversals (within 2 s) in all and after settling, steps to settle (median over
seeds; how many never settled), and frame-to-command latency (median and p99 of the per-run values).

Targets for the defaults: every object in view in ≥ 99 % of block-transfer frames, no reversals once
settled, settled from the displaced start within 60 steps.

By default the scene runs on the clock while the loop works (latency-faithful: ``steps`` script frames
at 10 frames/s, however many loop steps that makes); ``--lockstep`` makes step k show script frame k,
waiting for perception (reproducible figures). The mode heads the output.

Run: ``.venv/bin/python bench/closed_loop.py [--steps 200] [--seeds 0,1,2] [--scenarios displaced,transfer]
[--lockstep]``.
"""

from __future__ import annotations

import argparse
import statistics

from ravencam.config.loader import load_settings
from ravencam.pipeline.demo import run_simulated
from ravencam.sources.world import SCENARIOS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--lockstep", action="store_true", help="the scene waits for perception")
    args = ap.parse_args()
    mode = "lockstep" if args.lockstep else "latency-faithful"
    seeds = [int(s) for s in args.seeds.split(",")]
    presets = {
        "paper": load_settings(None, {}, {"preset": "paper"}).settings,
        "ravencam": load_settings(None, {}, {}).settings,
    }
    header = (
        f"{'scenario':<12} {'rules':<9} {'in view mean/worst':>19} {'centring':>8} {'moves/min':>9} "
        f"{'reversals (after settle)':>24} {'settle med (never)':>18} {'latency ms med/p99':>19}"
    )
    print(
        f"mode {mode}: {args.steps} {'steps' if args.lockstep else 'script frames (10 per s)'} per run, "
        f"seeds {seeds}, perception: renderer ground truth"
    )
    print(header)
    print("-" * len(header))
    for scenario in args.scenarios.split(","):
        for name, settings in presets.items():
            runs = [
                run_simulated(
                    scenario, steps=args.steps, seed=seed, settings=settings, lockstep=args.lockstep
                ).metrics
                for seed in seeds
            ]
            in_view = [m["in_view_share"] for m in runs]
            settles = [m["settle_step"] for m in runs if m["settle_step"] is not None]
            never = sum(m["settle_step"] is None for m in runs)
            settle = f"{statistics.median(settles):.0f}" if settles else "-"
            print(
                f"{scenario:<12} {name:<9} {100 * statistics.mean(in_view):9.1f}% / {100 * min(in_view):5.1f}% "
                f"{statistics.mean(m['centring_error_median'] for m in runs):8.2f} "
                f"{statistics.mean(m['moves_per_minute'] for m in runs):9.1f} "
                f"{sum(m['reversals'] for m in runs):>15d} ({sum(m['reversals_after_settle'] for m in runs):d}) "
                f"{settle:>13} ({never}) "
                f"{statistics.median(m['latency']['total']['median_ms'] for m in runs):9.1f} / "
                f"{max(m['latency']['total']['p99_ms'] for m in runs):6.1f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
