"""``ravencam evaluate …``: measure a layer against annotated data (``perception`` lives here)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from ravencam.cli.app import app

__all__ = ["evaluate_app", "perception"]

evaluate_app = typer.Typer(
    name="evaluate", help="Measure a layer against annotated data.", no_args_is_help=True
)
app.add_typer(evaluate_app, name="evaluate")


@evaluate_app.command("perception")
def perception(
    data: Path = typer.Argument(..., help="A COCO or VIA annotation file, or a dataset folder with one."),
    weights: Path | None = typer.Option(
        None, "--weights", "-w", help="A ravencam checkpoint (best.pt of a run); default: the shipped model."
    ),
    stereo: bool = typer.Option(
        True,
        "--stereo/--no-stereo",
        help="Also the 3-D error of triangulated pairs, where DATA is a `ravencam synth` folder.",
    ),
    as_json: bool = typer.Option(False, "--json", help="Print every figure as one JSON object."),
    png: Path | None = typer.Option(None, "--png", help="Write a PNG of the first images' predictions."),
    score_thresh: float = typer.Option(0.5, "--score-thresh", help="Drop detections scoring below."),
    nms_iou: float = typer.Option(0.5, "--nms-iou", help="Per-class NMS IoU threshold."),
    proposals: int | None = typer.Option(
        None, "--proposals", help="RPN proposals per image (default: the model's, torchvision's 1000)."
    ),
    device: str = typer.Option("auto", "--device", help="auto, cpu, cuda…"),
    tips: str = typer.Option(
        "auto",
        "--tips",
        help="Where grasper tips come from: auto (the keypoint branch if any), keypoint, mask.",
    ),
    class_attribute: str = typer.Option(
        "class", "--class-attribute", help="VIA region attribute with the class."
    ),
    skip_bad: bool = typer.Option(False, "--skip-bad", help="Leave bad images out with a warning."),
    config: Path | None = typer.Option(None, "--config", "-c", help="TOML config file (the class list)."),
) -> None:
    """The paper's accuracy (per class and group), centre RMS errors, grasper tip error, the class
    confusion matrix, left/right and red/green confusion and COCO box / mask mAP of a model on
    annotated images; on a `ravencam synth` folder also the 3-D error of its stereo pairs."""
    import warnings

    from ravencam.config.loader import settings_from_options
    from ravencam.perception.annotations import DatasetWarning, load_annotations
    from ravencam.perception.detector import Detector
    from ravencam.perception.evaluate import evaluate_detector, prediction_sheet

    settings = settings_from_options(config).settings
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DatasetWarning)
        annotations = load_annotations(
            data, classes=settings.classes, class_attribute=class_attribute, skip_bad=skip_bad
        )
    for w in caught:
        typer.echo(f"warning: {w.message}", err=True)
    if weights is None:
        from ravencam.perception.default_model import default_model_path

        weights = default_model_path()
        typer.echo(
            f"using the shipped model {weights.name} (synthetic scenes; --weights W for yours)", err=True
        )
    detector = Detector.from_checkpoint(
        weights,
        classes=settings.classes,
        device=device,
        score_thresh=score_thresh,
        nms_iou=nms_iou,
        proposals=proposals,
        tips=tips,
    )
    evaluation = evaluate_detector(detector, annotations)
    summary = evaluation.report.summary()
    summary["skipped_images"] = len(annotations.skipped)
    summary["weights"] = str(weights)
    truth_file = (data if data.is_dir() else data.parent) / "truth.jsonl"
    if stereo and truth_file.is_file():
        summary["stereo"] = _stereo_summary(truth_file, evaluation.by_file, settings)
    if png is not None:
        prediction_sheet(evaluation, annotations.classes, png)
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
    else:
        _print_tables(summary, annotations.classes)
        if png is not None:
            typer.echo(f"predictions drawn in {png}")


def _stereo_summary(truth_file: Path, by_file: dict, settings) -> dict:
    """3-D errors of the model's pairs and, as the floor geometry leaves, of the truth's own detections."""
    from ravencam.geometry.detections import StereoDetections
    from ravencam.perception.stereo import stereo_errors
    from ravencam.scene.dataset import read_truth
    from ravencam.scene.truth import truth_detections

    entries = [
        e for e in read_truth(truth_file) if e["left_image"] in by_file and e["right_image"] in by_file
    ]
    model = [StereoDetections(by_file[e["left_image"]], by_file[e["right_image"]]) for e in entries]
    return {
        "pairs": len(entries),
        "model": stereo_errors(entries, model, settings).summary(),
        "truth_detections": stereo_errors(
            entries, [truth_detections(e, block_points=False) for e in entries], settings
        ).summary(),
    }


def _print_tables(summary: dict, classes) -> None:
    from rich.console import Console
    from rich.table import Table

    def pct(v: float | None) -> str:
        return "–" if v is None else f"{100 * v:.2f}%"

    def px(v: float | None) -> str:
        return "–" if v is None else f"{v:.2f}"

    console = Console()
    acc = Table(
        title=f"Accuracy (the paper's: true centre inside a predicted box of its class), "
        f"{summary['images']} images"
    )
    for col in ("class", "found", "total", "accuracy"):
        acc.add_column(col, justify="left" if col == "class" else "right")
    for cid, row in summary["per_class"].items():
        acc.add_row(classes.name_of(cid), str(row["found"]), str(row["total"]), pct(row["accuracy"]))
    for g, row in summary["per_group"].items():
        acc.add_row(f"[b]{g}s[/b]", str(row["found"]), str(row["total"]), pct(row["accuracy"]))
    total_found = sum(r["found"] for r in summary["per_class"].values())
    total = sum(r["total"] for r in summary["per_class"].values())
    acc.add_row("[b]all[/b]", str(total_found), str(total), pct(summary["accuracy"]))
    console.print(acc)

    err = Table(title="Errors and COCO mAP")
    err.add_column("measure")
    err.add_column("value", justify="right")
    rms, tip, coco = summary["rms_centre_error_px"], summary["tip_error_px"], summary["coco"]
    err.add_row("centre RMS error, horizontal (px)", px(rms["horizontal"]))
    err.add_row("centre RMS error, vertical (px)", px(rms["vertical"]))
    err.add_row(
        f"grasper tip error, median / RMS (px), {tip['count']} tips",
        f"{px(tip['median'])} / {px(tip['rms'])}",
    )
    for row in summary.get("group_confusion", {}).values():
        names = " / ".join(classes.name_of(c) for c in row["classes"])
        err.add_row(f"{names} confused, of {row['matched']} matched", pct(row["rate"]))
    for key in ("bbox_AP", "bbox_AP50", "segm_AP", "segm_AP50"):
        err.add_row(f"COCO {key.replace('_', ' ')}", px(coco.get(key)))
    st = summary.get("stereo")
    if st is not None:
        for who, label in (("model", "model"), ("truth_detections", "truth's detections")):
            e = st[who]
            lo, hi = e["depth_range_mm"]
            err.add_row(
                f"3-D error of paired objects at {lo:.0f}–{hi:.0f} mm, {label}: median / p90 (mm)",
                f"{px(e['error_mm']['median'])} / {px(e['error_mm']['p90'])}",
            )
            err.add_row(f"  objects triangulated, {label}", f"{e['error_mm']['count']} of {e['expected']}")
    console.print(err)

    conf = summary["confusion"]
    names = [classes.name_of(c) if c != "background" else "(missed / none)" for c in conf["labels"]]
    cm = Table(title="Confusion (rows: true class, columns: predicted; IoU ≥ 0.5)")
    cm.add_column("true \\ predicted")
    for n in names:
        cm.add_column(n, justify="right")
    for n, row in zip(names, conf["rows_true_cols_predicted"]):
        cm.add_row(n, *(str(v) for v in row))
    console.print(cm)
