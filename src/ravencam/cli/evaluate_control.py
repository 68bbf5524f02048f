"""``ravencam evaluate control``: the paper's survey evaluation (Fig. 5) of the control rules."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from ravencam.cli.app import fail
from ravencam.cli.config_cmd import CONFIG_OPTION_HELP, SET_OPTION_HELP
from ravencam.cli.evaluate import evaluate_app

__all__ = ["control"]


@evaluate_app.command("control")
def control(
    votes: Path | None = typer.Option(
        None,
        "--votes",
        help="Raters' choices, CSV with pair_id,rater,zoom,tilt,pan (docs/formats.md).",
        show_default=False,
    ),
    truth: Path | None = typer.Option(
        None,
        "--truth",
        help="The pairs' dataset folder written by `ravencam synth` (its truth.jsonl).",
        show_default=False,
    ),
    detections: Path | None = typer.Option(
        None,
        "--detections",
        "-d",
        help="Perception's detections: a folder with one JSON per pair (000012.json).",
        show_default=False,
    ),
    weights: Path | None = typer.Option(
        None,
        "--weights",
        "-w",
        help="Or detect in the truth set's images with this checkpoint.",
        show_default=False,
    ),
    as_json: bool = typer.Option(
        False, "--json", help="Print every figure and each pair's votes as one JSON object."
    ),
    plot: Path | None = typer.Option(
        None, "--plot", help="Write the confusion matrices as a PNG (Fig. 5).", show_default=False
    ),
    device: str = typer.Option("auto", "--device", help="With --weights: auto, cpu, cuda…"),
    score_thresh: float = typer.Option(
        0.5, "--score-thresh", help="With --weights: drop detections scoring below."
    ),
    config: Path | None = typer.Option(None, "--config", "-c", help=CONFIG_OPTION_HELP),
    set_: list[str] | None = typer.Option(None, "--set", "-s", help=SET_OPTION_HELP),
) -> None:
    """Compare the proposed camera moves with the majority of raters' choices: confusion matrices of zoom,
    tilt and pan (rows desired, columns proposed), agreement and Cohen's kappa, from ground truth and,
    with --detections or --weights, from perception."""
    from ravencam.config.loader import settings_from_options
    from ravencam.evaluation import survey

    if votes is None or truth is None:
        fail("give the raters' votes with --votes VOTES.csv and the pairs with --truth DATASET")
    if detections is not None and weights is not None:
        fail("give perception as --detections DIR or as --weights CKPT, not both")
    settings, _ = settings_from_options(config, set_ or ())
    all_votes = survey.load_votes(votes)
    desired = survey.desired_moves(all_votes)
    pairs = survey.load_truth_set(truth, settings.classes)
    survey.check_voted_pairs(desired, pairs, str(votes), str(truth))

    sources = {}
    if detections is not None:
        sources["perception"] = survey.load_detection_folder(detections, pairs, desired, settings.classes)
    elif weights is not None:
        from ravencam.perception.detector import Detector

        detector = Detector.from_checkpoint(
            weights, classes=settings.classes, device=device, score_thresh=score_thresh
        )
        sources["perception"] = survey.detect_pairs(detector, pairs, desired)
    sources["truth"] = {pid: pairs[pid].detections for pid in desired}
    proposals = {name: survey.propose_pairs(dets, pairs, settings) for name, dets in sources.items()}
    result = survey.evaluate_survey(desired, proposals, (v.rater for v in all_votes))

    if plot is not None:
        from ravencam.evaluation.plot import write_confusion_figure

        write_confusion_figure(result, plot)
    if as_json:
        typer.echo(json.dumps(result.to_json(), indent=2))
        return
    _print_tables(result)
    if plot is not None:
        typer.echo(f"confusion matrices drawn in {plot}")


def _print_tables(result) -> None:
    from rich.console import Console
    from rich.table import Table

    from ravencam.evaluation.plot import SOURCE_TITLES
    from ravencam.evaluation.survey import AXES, format_share

    def kappa(v) -> str:
        return "–" if v is None else f"{v:.2f}"

    console = Console()
    sources = sorted(result.results, key=lambda s: (s != "perception", s))
    for axis in AXES:
        for src in sources:
            r = result.results[src][axis]
            table = Table(title=f"{axis} {SOURCE_TITLES[src]}")
            table.add_column("desired \\ proposed")
            for label in r.labels:
                table.add_column(label, justify="right")
            for label, row in zip(r.labels, r.matrix, strict=True):
                table.add_row(label, *(str(int(v)) for v in row))
            console.print(table)
    n_pairs, n_raters = len(result.desired), len(result.raters)
    summary = Table(
        title=f"Agreement with the raters' majority: {n_pairs} pair{'s' * (n_pairs != 1)}, "
        f"{n_raters} rater{'s' * (n_raters != 1)}"
    )
    summary.add_column("axis")
    summary.add_column("pairs", justify="right")
    summary.add_column("ties left out", justify="right")
    summary.add_column("raters' Fleiss κ", justify="right")
    for src in sources:
        summary.add_column(f"agreement {SOURCE_TITLES[src]}", justify="right")
        summary.add_column(f"κ {SOURCE_TITLES[src]}", justify="right")
    for axis in AXES:
        first = result.results[sources[0]][axis]
        cells = [axis, str(first.pairs), str(first.excluded_ties), kappa(result.inter_rater_kappa[axis])]
        for src in sources:
            r = result.results[src][axis]
            cells += [format_share(r.agreement), kappa(r.kappa)]
        summary.add_row(*cells)
    console.print(summary)
