"""``ravencam train DATA --val VAL --out RUN``: fine-tune a Mask R-CNN (torch is imported inside)."""

from __future__ import annotations

from pathlib import Path

import typer

from ravencam.cli.app import app, fail

__all__ = ["ANNOTATION_HELP", "train_command"]

ANNOTATION_HELP = "A COCO or VIA annotation file, or a dataset folder holding coco.json or via.json."


@app.command("train")
def train_command(
    data: list[Path] = typer.Argument(
        ...,
        help="Training data, one or more (joined: each one's share is its share of the images). "
        + ANNOTATION_HELP,
    ),
    val: Path | None = typer.Option(
        None, "--val", help="Validation data (early stopping). " + ANNOTATION_HELP
    ),
    out: Path = typer.Option(..., "--out", "-o", help="Run folder: last.pt, best.pt, metrics.csv."),
    arch: str = typer.Option(
        "resnet50_fpn",
        "--arch",
        help="resnet50_fpn (the paper's), resnet50_fpn_v2 or mobilenet_v3_fpn (CPU).",
    ),
    init: str = typer.Option(
        "coco",
        "--init",
        help="coco (torchvision's cached COCO weights), none, or a torchvision-format checkpoint PATH.",
    ),
    train_layers: str = typer.Option(
        "heads",
        "--train-layers",
        help="heads (the paper's), all, N: the heads and the last N backbone stages, or tip: the jaw-tip "
        "keypoint branch alone (a warm-up for a fresh branch; needs --tip-keypoint).",
    ),
    epochs: int | None = typer.Option(
        None, "--epochs", help="Most epochs (default 20, the paper's; with --resume: the run's own)."
    ),
    steps_per_epoch: int = typer.Option(50, "--steps-per-epoch", help="Steps per epoch (the paper: 50)."),
    batch_size: int = typer.Option(1, "--batch-size", help="Images per step and process (the paper: 1)."),
    lr: float = typer.Option(0.01, "--lr", help="SGD learning rate (the paper: 0.01)."),
    momentum: float = typer.Option(0.9, "--momentum", help="SGD momentum."),
    weight_decay: float = typer.Option(1e-4, "--weight-decay", help="SGD weight decay."),
    warmup_steps: int = typer.Option(0, "--warmup-steps", help="Linear learning-rate warm-up steps."),
    lr_schedule: str = typer.Option(
        "constant", "--lr-schedule", help="constant, or cosine: decay to 0 over all epochs' steps."
    ),
    patience: int = typer.Option(
        3, "--patience", help="Stop after this many epochs in a row without a lower val loss (0: never)."
    ),
    val_images: int | None = typer.Option(None, "--val-images", help="Validate on the first N images only."),
    augment: bool = typer.Option(
        True,
        "--augment/--no-augment",
        help="Flip (with left/right swap), Canny blend, colour jitter, scale, rotation.",
    ),
    min_size: int = typer.Option(800, "--min-size", help="Training resize: short side, px."),
    max_size: int = typer.Option(1333, "--max-size", help="Training resize: longest side at most, px."),
    rois_per_image: int = typer.Option(
        512, "--rois-per-image", help="Sampled regions per image for the box and mask heads."
    ),
    proposals: int = typer.Option(2000, "--proposals", help="RPN proposals kept per image in training."),
    box_head_size: int | None = typer.Option(
        None, "--box-head-size", help="Width of the box head's layers (default 1024; 256: a smaller file)."
    ),
    seed: int = typer.Option(0, "--seed", help="Seed of weights, order and augmentation."),
    device: str = typer.Option("auto", "--device", help="auto (CUDA when present), cpu, cuda, cuda:1…"),
    amp: bool = typer.Option(False, "--amp", help="Mixed precision (CUDA only)."),
    bf16: bool = typer.Option(
        False, "--bf16", help="bfloat16 autocast (CPUs with AVX512-BF16 or AMX; CUDA)."
    ),
    freeze_bn: bool = typer.Option(
        False, "--freeze-bn", help="BatchNorm statistics fixed (for fine-tuning from trained weights)."
    ),
    channels_last: bool = typer.Option(False, "--channels-last", help="Channels-last memory order."),
    clip_grad_norm: float | None = typer.Option(
        None, "--clip-grad-norm", help="Clip the gradients' total norm to this (CPU and --bf16 runs)."
    ),
    tip_keypoint: bool = typer.Option(
        False, "--tip-keypoint", help="Add the jaw-tip keypoint branch (trained on the annotations' points)."
    ),
    keypoint_loss_weight: float = typer.Option(
        1.0,
        "--keypoint-loss-weight",
        help="Weight of the jaw-tip keypoint loss in the total (its gradient outweighs the others' 4–5×).",
    ),
    resume: bool = typer.Option(False, "--resume", help="Continue the run in --out from its last.pt."),
    class_attribute: str = typer.Option(
        "class", "--class-attribute", help="VIA region attribute with the class."
    ),
    skip_bad: bool = typer.Option(False, "--skip-bad", help="Leave bad images out with a warning."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show the progress bar."),
    config: Path | None = typer.Option(None, "--config", "-c", help="TOML config file (the class list)."),
) -> None:
    """Fine-tune a Mask R-CNN on annotated images; torchrun runs it data-parallel."""
    import warnings

    from ravencam.config.loader import settings_from_options
    from ravencam.outputs import output_dir
    from ravencam.perception.annotations import DatasetWarning, load_annotations
    from ravencam.perception.models import parse_train_layers
    from ravencam.perception.train import TrainConfig, TrainingInterrupted, join_annotations, train

    settings = settings_from_options(config).settings
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DatasetWarning)
        kw = dict(
            classes=settings.classes,
            class_attribute=class_attribute,
            skip_bad=skip_bad,
            limits=settings.limits,
        )
        train_data = join_annotations([load_annotations(d, **kw) for d in data])
        val_data = load_annotations(val, **kw) if val is not None else None
    for w in caught:
        typer.echo(f"warning: {w.message}", err=True)
    skipped = len(train_data.skipped) + (len(val_data.skipped) if val_data else 0)
    if skipped:
        typer.echo(f"warning: {skipped} bad image(s) skipped", err=True)
    output_dir(out, what="run folder")  # a name too long, an unwritable place: one sentence, before training
    cfg = TrainConfig(
        arch=arch,
        init=init,
        train_layers=parse_train_layers(train_layers),
        epochs=20 if epochs is None else epochs,
        steps_per_epoch=steps_per_epoch,
        batch_size=batch_size,
        lr=lr,
        momentum=momentum,
        weight_decay=weight_decay,
        warmup_steps=warmup_steps,
        lr_schedule=lr_schedule,
        patience=patience,
        val_images=val_images,
        augment=augment,
        seed=seed,
        device=device,
        amp=amp,
        bf16=bf16,
        freeze_bn=freeze_bn,
        channels_last=channels_last,
        clip_grad_norm=clip_grad_norm,
        keypoint_loss_weight=keypoint_loss_weight,
        min_size=min_size,
        max_size=max_size,
        model_kwargs={
            "box_batch_size_per_image": rois_per_image,
            "rpn_post_nms_top_n_train": proposals,
            **({"box_head_size": box_head_size} if box_head_size is not None else {}),
            **({"tip_keypoint": True} if tip_keypoint else {}),
        },
    )
    try:
        result = train(cfg, train_data, val_data, out, resume=resume, resume_epochs=epochs, progress=progress)
    except TrainingInterrupted as err:
        fail(str(err), code=130)
    best = f", best val loss {result.best_val_loss:.4f}" if val_data is not None else ""
    stop = " (stopped early)" if result.stopped_early else ""
    typer.echo(
        f"trained {result.epochs} epochs, {result.steps} steps{best}{stop}; weights in "
        f"{result.best or result.last}"
    )


@app.command("export")
def export_command(
    source: Path = typer.Argument(..., help="A ravencam checkpoint (best.pt of a run)."),
    target: Path = typer.Argument(..., help="The file to write."),
    half: bool = typer.Option(True, "--half/--full", help="Half-precision weights (half the size)."),
    provenance: Path | None = typer.Option(
        None, "--provenance", help="A JSON file stored in the checkpoint (data, recipe, figures)."
    ),
) -> None:
    """Write a deployable copy of a checkpoint: weights and what using them needs, no optimiser state."""
    import json

    from ravencam.perception.default_model import export_checkpoint

    info = None
    if provenance is not None:
        try:
            info = json.loads(provenance.read_text(encoding="utf-8"))
        except OSError as err:
            fail(f"cannot read --provenance {provenance}: {err.strerror or err}")
        except json.JSONDecodeError as err:
            fail(f"--provenance {provenance} is not valid JSON: {err}")
    path = export_checkpoint(source, target, half=half, provenance=info)
    typer.echo(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB, {'half' if half else 'full'} precision)")
