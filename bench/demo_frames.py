"""``ravencam demo`` with a model and chosen ``Detector`` options: the loop's figures and the model's accuracy on
the demo's own frames (issue 14).

The same run as ``ravencam demo --weights W`` (the transfer scenario from the demo's poorly placed camera,
the simulated arm on a pty, 200 steps, the stale-frame limit raised to 3 s because the simulated scene waits
for the model), with ``--native`` (run at the frames' 720p instead of the model's training size),
``--proposals N`` and ``--bf16`` passed to the ``Detector``. Prints the demo's summary lines.

Run: ``python bench/demo_frames.py [--weights W] [--native] [--proposals 300] [--steps 200]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ravencam.config.loader import load_settings
from ravencam.perception.default_model import default_model_path
from ravencam.pipeline.demo import run_simulated
from ravencam.pipeline.perceive import model_perceiver
from ravencam.pipeline.report import summary_lines
from ravencam.sources.world import demo_offset


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", type=Path, default=None)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scenario", default="transfer")
    ap.add_argument("--native", action="store_true")
    ap.add_argument("--proposals", type=int, default=None)
    ap.add_argument("--bf16", action="store_true")
    ap.add_argument("--out", type=Path, default=None, help="folder for the run log, frames and video")
    args = ap.parse_args()
    weights = args.weights or default_model_path()
    settings = load_settings(None, {}, {}).settings
    settings = settings.model_copy(
        update={"policy": settings.policy.model_copy(update={"stale_after_s": 3.0})}
    )
    perceive = model_perceiver(
        weights, native_resolution=True if args.native else None, proposals=args.proposals, bf16=args.bf16
    )
    label = (
        f"model {weights.name}"
        + (" native 720p" if args.native else "")
        + (f" {args.proposals} proposals" if args.proposals else "")
        + (" bf16" if args.bf16 else "")
    )
    offset = demo_offset(args.scenario)
    run = run_simulated(
        args.scenario,
        steps=args.steps,
        seed=args.seed,
        settings=settings,
        perceive=perceive,
        perception=label,
        out_dir=args.out,
        offset=offset,
    )
    for line in summary_lines(run.metrics, label, run.perception_metrics):
        print(line)


if __name__ == "__main__":
    main()
