"""Closed-loop benchmark (issue 7): the paper's rules against ravencam's defaults, same scenarios, same run.

Each scenario runs with the simulated arm (our firmware's personality) on a pty, the rendered scene and
perception from the renderer's ground truth, once with ``preset = paper`` (single-frame rules, no
temporal policy) and once with the defaults. Printed per row: share of frames with every object in
view, centring error (× h_visible, median / p90), moves per minute, reversals (within 2 s), steps to
settle, and frame-to-command latency (median / p99).

Targets for the defaults: every object in view in ≥ 99 % of block-transfer frames, no reversals once
settled, settled from the displaced start within 60 steps.

Run: ``.venv/bin/python bench/closed_loop.py [--steps 200] [--seed 0] [--scenarios displaced,transfer]``.
"""

from __future__ import annotations

import argparse

from ravencam.config.loader import load_settings
from ravencam.pipeline.simrun import run_simulated
from ravencam.pipeline.world import SCENARIOS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    args = ap.parse_args()
    presets = {"paper": load_settings(None, {}, {"preset": "paper"}).settings, "ravencam": load_settings(None, {}, {}).settings}
    header = f"{'scenario':<12} {'rules':<9} {'in view':>8} {'centring med/p90':>17} {'moves/min':>9} {'reversals':>9} {'settle':>7} {'latency ms med/p99':>19}"
    print(header)
    print("-" * len(header))
    for scenario in args.scenarios.split(","):
        for name, settings in presets.items():
            run = run_simulated(scenario, steps=args.steps, seed=args.seed, settings=settings)
            m = run.metrics
            lat = m["latency"]["total"]
            settle = "never" if m["settle_step"] is None else str(m["settle_step"])
            print(
                f"{scenario:<12} {name:<9} {100 * m['in_view_share']:7.1f}% "
                f"{m['centring_error_median']:8.2f} / {m['centring_error_p90']:4.2f} "
                f"{m['moves_per_minute']:9.1f} {m['reversals']:>4d} ({m['reversals_after_settle']:d}) {settle:>7} "
                f"{lat['median_ms']:9.1f} / {lat['p99_ms']:6.1f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
