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

``--perception truth,model`` adds a row per scenario on a model (the shipped one, or ``--weights``) with
the default rules, its perception accuracy on the run's frames beside it: latency-faithful, the model
detects in its worker while the scene moves on (``perception.*`` settings apply, ``--set`` style
``--model-set``); in lockstep the scene waits for it (and the stale limit is the demo's 3 s).

By default the scene runs on the clock while the loop works (latency-faithful: ``steps`` script frames
at 10 frames/s, however many loop steps that makes); ``--lockstep`` makes step k show script frame k,
waiting for perception (reproducible figures). The mode heads the output.

Run: ``.venv/bin/python bench/closed_loop.py [--steps 200] [--seeds 0,1,2] [--scenarios displaced,transfer]
[--lockstep] [--perception truth,model] [--weights W] [--model-set KEY=VALUE ...]``.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from ravencam.config.loader import load_settings, settings_from_options
from ravencam.pipeline.demo import demo_settings, run_simulated
from ravencam.sources.world import SCENARIOS


def _run(scenario: str, seed: int, settings, args, weights: Path | None, sources: dict[str, str]):
    if weights is None:
        return run_simulated(scenario, steps=args.steps, seed=seed, settings=settings, lockstep=args.lockstep)
    from ravencam.pipeline.perceiver import loop_perceiver

    settings, _ = demo_settings(settings, sources, model=args.lockstep)  # lockstep: the demo's stale limit
    perceive, label = loop_perceiver(weights, settings, lockstep=args.lockstep)
    try:
        return run_simulated(
            scenario,
            steps=args.steps,
            seed=seed,
            settings=settings,
            perceive=perceive,
            perception=label,
            lockstep=args.lockstep,
        )
    finally:
        getattr(perceive, "close", lambda: None)()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--lockstep", action="store_true", help="the scene waits for perception")
    ap.add_argument("--perception", default="truth", help="truth, model or truth,model")
    ap.add_argument("--weights", type=Path, default=None, help="the model (default: the shipped one)")
    ap.add_argument("--model-set", nargs="*", default=[], help="KEY=VALUE settings of the model rows")
    args = ap.parse_args()
    kinds = args.perception.split(",")
    if not set(kinds) <= {"truth", "model"}:
        ap.error(f"--perception {args.perception!r}: use truth, model or truth,model")
    weights = None
    if "model" in kinds:
        from ravencam.perception.default_model import default_model_path

        weights = args.weights or default_model_path()
    mode = "lockstep" if args.lockstep else "latency-faithful"
    seeds = [int(s) for s in args.seeds.split(",")]
    rows = []  # (rules label, settings, weights, where each setting came from)
    if "truth" in kinds:
        rows += [
            ("paper", load_settings(None, {}, {"preset": "paper"}).settings, None, {}),
            ("ravencam", load_settings(None, {}, {}).settings, None, {}),
        ]
    if weights is not None:
        loaded = settings_from_options(None, args.model_set, env={})
        rows.append(("ravencam", loaded.settings, weights, loaded.sources))
    header = (
        f"{'scenario':<12} {'rules':<9} {'in view mean/worst':>19} {'centring':>8} {'moves/min':>9} "
        f"{'reversals (after settle)':>24} {'settle med (never)':>18} {'latency ms med/p99':>19} "
        f"{'perception':>10} {'accuracy':>8}"
    )
    print(
        f"mode {mode}: {args.steps} {'steps' if args.lockstep else 'script frames (10 per s)'} per run, "
        f"seeds {seeds}, perception: {' and '.join('renderer ground truth' if k == 'truth' else f'model {weights.name}' for k in kinds)}"
        + (f" ({' '.join(args.model_set)})" if args.model_set and weights else "")
    )
    print(header)
    print("-" * len(header))
    for scenario in args.scenarios.split(","):
        for name, settings, w, sources in rows:
            sims = [_run(scenario, seed, settings, args, w, sources) for seed in seeds]
            runs = [r.metrics for r in sims]
            accs = [r.perception_metrics["accuracy"] for r in sims if r.perception_metrics]
            acc = f"{100 * statistics.mean(accs):7.1f}%" if accs else f"{'-':>8}"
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
                f"{max(m['latency']['total']['p99_ms'] for m in runs):6.1f} "
                f"{'truth' if w is None else 'model':>10} {acc}",
                flush=True,
            )


if __name__ == "__main__":
    main()
