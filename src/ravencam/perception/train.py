"""Fine-tuning: SGD with the paper's defaults, early stopping on validation loss, resumable checkpoints.

One process trains on the CPU or one CUDA device (auto). Under ``torchrun`` (``WORLD_SIZE`` > 1) the model
is wrapped in DistributedDataParallel (gloo on the CPU, nccl on CUDA); each rank takes its share of every
step's images and rank 0 alone writes checkpoints and logs. A run folder holds ``last.pt`` (every epoch and
on Ctrl-C), ``best.pt`` (lowest validation loss) and ``metrics.csv`` (one row per epoch).
"""

from __future__ import annotations

import csv
import math
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ravencam.config import ClassList
from ravencam.errors import CheckpointError, ConfigError, PerceptionError
from ravencam.perception.annotations import Annotations
from ravencam.perception.augment import Augment
from ravencam.perception.checkpoint import (
    checkpoint_classes,
    load_checkpoint,
    model_from_checkpoint,
    save_checkpoint,
)
from ravencam.perception.dataset import DetectionDataset, collate
from ravencam.perception.models import (
    Preprocess,
    TrainLayers,
    create_model,
    has_tip_keypoint,
    set_trainable_layers,
)

__all__ = [
    "LOSS_TERMS",
    "METRICS_FILE",
    "TrainConfig",
    "TrainResult",
    "TrainingInterrupted",
    "early_stopping",
    "join_annotations",
    "learning_rate",
    "train",
]

LOSS_TERMS = (
    "loss_classifier",
    "loss_box_reg",
    "loss_mask",
    "loss_objectness",
    "loss_rpn_box_reg",
    "loss_keypoint",
)
METRICS_FILE = "metrics.csv"
LR_SCHEDULES = ("constant", "cosine")


class TrainingInterrupted(PerceptionError, KeyboardInterrupt):
    """Training was interrupted (Ctrl-C); the checkpoint named in the message holds the progress."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run is configured by; defaults are the paper's (lr 0.01, 20 epochs of 50
    steps, batch 1, heads only) with early stopping after ``patience`` epochs without improvement."""

    arch: str = "resnet50_fpn"
    init: str = "coco"
    train_layers: TrainLayers = "heads"
    epochs: int = 20
    steps_per_epoch: int = 50
    batch_size: int = 1
    lr: float = 0.01
    momentum: float = 0.9
    weight_decay: float = 1e-4
    warmup_steps: int = 0
    lr_schedule: str = "constant"
    patience: int = 3
    val_images: int | None = None
    augment: bool = True
    seed: int = 0
    device: str = "auto"
    amp: bool = False
    bf16: bool = False
    freeze_bn: bool = False
    channels_last: bool = False
    clip_grad_norm: float | None = None
    keypoint_loss_weight: float = 1.0
    min_size: int = 800
    max_size: int = 1333
    model_kwargs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("epochs", "steps_per_epoch", "batch_size"):
            if getattr(self, name) < 1:
                raise ConfigError(f"--{name.replace('_', '-')} = {getattr(self, name)} must be ≥ 1")
        if not self.lr > 0:
            raise ConfigError(f"--lr = {self.lr} must be > 0")
        if self.patience < 0 or self.warmup_steps < 0:
            raise ConfigError("--patience and --warmup-steps must be ≥ 0")
        if self.clip_grad_norm is not None and not self.clip_grad_norm > 0:
            raise ConfigError(f"--clip-grad-norm = {self.clip_grad_norm} must be > 0")
        if not 0 < self.keypoint_loss_weight <= 100:
            raise ConfigError(f"--keypoint-loss-weight = {self.keypoint_loss_weight} must lie in (0, 100]")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ConfigError(f"--lr-schedule {self.lr_schedule!r}: use {' or '.join(LR_SCHEDULES)}")


def join_annotations(parts: list[Annotations]) -> Annotations:
    """Several loaded datasets as one training set (their images in order; each one's share of the
    training is its share of the images). They must use one class list."""
    if not parts:
        raise ConfigError("no training data given")
    first = parts[0]
    for p in parts[1:]:
        if p.classes.ids != first.classes.ids:
            raise ConfigError(
                f"{p.source} uses classes {list(p.classes.ids)}, {first.source} {list(first.classes.ids)}"
            )
    if len(parts) == 1:
        return first
    return replace(
        first,
        images=tuple(im for p in parts for im in p.images),
        skipped=tuple(s for p in parts for s in p.skipped),
    )


def learning_rate(config: TrainConfig, step: int) -> float:
    """The learning rate of (0-based) ``step``: linear warm-up over ``warmup_steps``, then constant or a
    cosine decay to zero at the last step of ``epochs × steps_per_epoch``."""
    lr = config.lr
    if config.warmup_steps:
        lr *= min(1.0, (step + 1) / config.warmup_steps)
    if config.lr_schedule == "cosine":
        total = config.epochs * config.steps_per_epoch
        lr *= 0.5 * (1.0 + math.cos(math.pi * min(step, total) / total))
    return lr


@dataclass(frozen=True)
class TrainResult:
    """How a run ended: epochs and steps done, the best validation loss, the files written, and the
    trained model (unwrapped from DistributedDataParallel; its weights are those of ``last``)."""

    epochs: int
    steps: int
    best_val_loss: float
    stopped_early: bool
    last: Path
    best: Path | None
    history: tuple[dict[str, float], ...]
    model: nn.Module


def early_stopping(
    val_loss: float, best_val_loss: float, bad_epochs: int, patience: int
) -> tuple[bool, float, int, bool]:
    """One epoch's early-stopping step: ``(improved, best_val_loss, bad_epochs, stop)``.

    An epoch improves when its validation loss is below the best so far; training stops once
    ``patience`` epochs in a row have not improved (``patience`` 0: never). Without validation
    (``val_loss`` NaN) every epoch counts as the best so far and nothing stops.
    """
    if math.isnan(val_loss):
        return True, best_val_loss, 0, False
    if val_loss < best_val_loss:
        return True, val_loss, 0, False
    return False, best_val_loss, bad_epochs + 1, 0 < patience <= bad_epochs + 1


def _pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"--device {name}: no CUDA device is available here (use cpu or auto)")
    return dev


def _distributed() -> tuple[int, int, int]:
    """(rank, local rank, world size) from torchrun's environment; (0, 0, 1) outside it."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0")), world


def _batchnorm_eval(model: nn.Module) -> None:
    # Validation losses need train mode (torchvision returns losses only then); BatchNorm must not learn
    # running statistics from the validation images.
    for m in model.modules():
        if isinstance(m, nn.modules.batchnorm._BatchNorm):
            m.eval()


@contextmanager
def _sigterm_interrupts() -> Iterator[None]:
    # A batch scheduler, `kill` or a session's end sends SIGTERM: save last.pt as on Ctrl-C.
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _order(n: int, seed: int, epoch: int, count: int) -> np.ndarray:
    """``count`` dataset indices for one epoch: shuffled passes over ``n`` images, repeated as needed."""
    rng = np.random.default_rng((seed, epoch))
    reps = -(-count // n)
    return np.concatenate([rng.permutation(n) for _ in range(reps)])[:count]


def _to(device: torch.device, images: list, targets: list) -> tuple[list, list]:
    return (
        [im.to(device, non_blocking=True) for im in images],
        [{k: v.to(device, non_blocking=True) for k, v in t.items()} for t in targets],
    )


def _model_targets(targets: list, images: list | None = None, tip_labels: set[int] | None = None) -> list:
    """torchvision's targets; with ``tip_labels`` (model labels of the graspers) also ``keypoints``
    ``(N, 1, 3)``: the jaw tip ``(x, y)`` px and its visibility, 1 where the tip is known and inside the
    image, 0 otherwise (blocks, tips out of view: no keypoint loss)."""
    out = [{k: t[k] for k in ("boxes", "labels", "masks")} for t in targets]
    if tip_labels is None or images is None:
        return out
    for o, t, im in zip(out, targets, images):
        o["keypoints"] = tip_keypoints(t["points"], t["labels"], tip_labels, im.shape[-2], im.shape[-1])
    return out


def tip_keypoints(
    points: torch.Tensor, labels: torch.Tensor, tip_labels: set[int], height: int, width: int
) -> torch.Tensor:
    """Keypoint targets ``(N, 1, 3)`` float32 from reference points ``(N, 2)`` px (NaN: none) and labels
    ``(N,)``: visibility 1 for a grasper's tip inside the ``height`` × ``width`` image, else 0."""
    pts = points.reshape(-1, 2).to(torch.float32)
    x, y = pts[:, 0], pts[:, 1]
    is_tip = torch.tensor([int(v) in tip_labels for v in labels.tolist()], dtype=torch.bool)
    vis = is_tip & torch.isfinite(x) & torch.isfinite(y) & (x >= 0) & (x <= width) & (y >= 0) & (y <= height)
    kp = torch.zeros((len(pts), 1, 3), dtype=torch.float32, device=points.device)
    kp[:, 0, 0] = torch.where(vis, x, torch.zeros_like(x))
    kp[:, 0, 1] = torch.where(vis, y, torch.zeros_like(y))
    kp[:, 0, 2] = vis.to(torch.float32)
    return kp


def _freeze_batchnorm(model: nn.Module) -> None:
    # BatchNorm in eval mode (running statistics fixed; scale and shift still learn): batches of two
    # images give noisy statistics, and a model fine-tuned from trained weights keeps its own.
    for m in model.modules():
        if isinstance(m, nn.modules.batchnorm._BatchNorm):
            m.eval()


def _autocast(device: torch.device, config: TrainConfig):
    if config.amp and device.type == "cuda":
        return torch.autocast("cuda")
    if config.bf16:
        return torch.autocast(device.type, dtype=torch.bfloat16)
    return nullcontext()


def train(
    config: TrainConfig,
    train_data: Annotations,
    val_data: Annotations | None,
    out: str | Path,
    *,
    resume: bool = False,
    resume_epochs: int | None = None,
    progress: bool = True,
    clock: Callable[[], float] = time.monotonic,
    on_step: Callable[[int, dict[str, float]], None] | None = None,
) -> TrainResult:
    """Train a Mask R-CNN on ``train_data``, validating on ``val_data`` after every epoch.

    Args:
        config: the run's settings (when resuming only its ``device`` is used: the checkpoint's own
            settings continue).
        out: the run folder. A new run refuses a folder that already holds ``last.pt``.
        resume: continue from ``out/last.pt`` (its epoch, step, optimiser state and settings).
        resume_epochs: when resuming, the total number of epochs to reach (default: the stored one).
        progress: show a rich progress bar (rank 0).
        clock: time source for the images/s figures.
        on_step: called as ``on_step(global_step, losses)`` after each step (rank 0).

    Raises:
        TrainingInterrupted: on Ctrl-C or SIGTERM, after writing ``last.pt``.
    """
    out = Path(out)
    last_path, best_path = out / "last.pt", out / "best.pt"
    rank, local_rank, world = _distributed()
    classes: ClassList = train_data.classes
    ckpt: dict[str, Any] | None = None
    if resume:
        ckpt = load_checkpoint(last_path)
        stored = ckpt["train"].get("config")
        if not stored or "optimizer" not in ckpt["train"]:
            raise CheckpointError(f"{last_path}: holds no training state to resume")
        epochs = stored["epochs"] if resume_epochs is None else resume_epochs
        config = TrainConfig(**{**stored, "epochs": epochs, "device": config.device})
        if checkpoint_classes(ckpt).ids != classes.ids:
            raise CheckpointError(
                f"{last_path}: trained on classes {list(checkpoint_classes(ckpt).ids)}, the data "
                f"uses {list(classes.ids)}"
            )
    elif last_path.exists():
        raise CheckpointError(f"{out} already holds a run ({last_path}); use --resume or another --out")
    if len(train_data) == 0:
        raise ConfigError(f"{train_data.source}: no training images")

    device = _pick_device(config.device)
    if world > 1 and device.type == "cuda":  # CUDA only
        device = torch.device("cuda", local_rank)
        torch.cuda.set_device(device)
    if config.amp and device.type != "cuda":
        raise ConfigError("--amp (mixed precision) needs a CUDA device; on a CPU use --bf16")
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")

    torch.manual_seed(config.seed)  # every rank starts from the same weights
    preprocess = Preprocess(min_size=config.min_size, max_size=config.max_size)
    if ckpt is not None:
        model, _, preprocess = model_from_checkpoint(ckpt)
    else:
        model = create_model(
            config.arch,
            len(classes.ids) + 1,
            init=config.init,
            preprocess=preprocess,
            class_ids=classes.ids,
            **config.model_kwargs,
        )
    set_trainable_layers(model, config.train_layers)
    model.to(device)
    if config.channels_last:
        model.to(memory_format=torch.channels_last)
    tip_labels = (
        set(classes.index_of(c) for c in classes.members("grasper")) if has_tip_keypoint(model) else None
    )
    params = [p for p in model.parameters() if p.requires_grad]
    optimizer = torch.optim.SGD(
        params, lr=config.lr, momentum=config.momentum, weight_decay=config.weight_decay
    )
    scaler = torch.amp.GradScaler("cuda") if config.amp else None  # CUDA only
    state = {"epoch": 0, "epoch_step": 0, "step": 0, "best_val_loss": math.inf, "bad_epochs": 0}
    if ckpt is not None:
        optimizer.load_state_dict(ckpt["train"]["optimizer"])
        state.update({k: ckpt["train"][k] for k in state})
    net: nn.Module = model
    if world > 1:
        net = nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None, find_unused_parameters=True
        )

    augment = Augment(classes) if config.augment else None
    train_set = DetectionDataset(train_data, augment=augment, seed=config.seed)
    val_set = DetectionDataset(val_data) if val_data is not None and len(val_data) else None
    per_step = config.batch_size * world

    def checkpoint(path: Path, resumable: bool = True) -> None:
        # best.pt is the deliverable: without the optimiser's momenta it is half the size
        if rank == 0:
            train_state = {**state, "config": asdict(config)}
            if resumable:
                train_state["optimizer"] = optimizer.state_dict()
            save_checkpoint(
                path,
                model,
                arch=config.arch,
                classes=classes,
                preprocess=preprocess,
                model_kwargs=config.model_kwargs,
                train=train_state,
            )

    log = _Log(out, enabled=rank == 0, append=resume)
    history: list[dict[str, float]] = []
    stopped_early = False
    bar = _Progress(enabled=progress and rank == 0)
    try:
        with bar, _sigterm_interrupts():
            while state["epoch"] < config.epochs and not stopped_early:
                epoch = state["epoch"]
                train_set.set_epoch(epoch)
                order = _order(len(train_set), config.seed, epoch, config.steps_per_epoch * per_step)
                bar.start_epoch(epoch, config.epochs, config.steps_per_epoch, state["epoch_step"])
                sums = dict.fromkeys(("loss",) + LOSS_TERMS, 0.0)
                t0, steps_now = clock(), 0
                net.train()
                if config.freeze_bn or config.train_layers == "tip":
                    # training the tip branch alone must not move the statistics of the frozen layers
                    _freeze_batchnorm(model)
                for s in range(state["epoch_step"], config.steps_per_epoch):
                    lr = learning_rate(config, state["step"])
                    for g in optimizer.param_groups:
                        g["lr"] = lr
                    idx = order[s * per_step + rank * config.batch_size :][: config.batch_size]
                    images, targets = _to(device, *collate([train_set[int(i)] for i in idx]))
                    with _autocast(device, config):
                        losses = net(images, _model_targets(targets, images, tip_labels))
                        total = _weighted_total(losses, config.keypoint_loss_weight)
                    if not torch.isfinite(total):
                        raise PerceptionError(
                            f"the training loss became {float(total.detach())} at step "
                            f"{state['step'] + 1} (epoch {epoch + 1}); lower --lr (now "
                            f"{config.lr:g}) or use --warmup-steps"
                        )
                    optimizer.zero_grad(set_to_none=True)
                    if scaler is not None:  # CUDA only
                        scaler.scale(total).backward()
                        scaler.step(optimizer)
                        scaler.update()
                    else:
                        total.backward()
                        if config.clip_grad_norm is not None:
                            # a fresh head (the tip keypoint's loss starts near ln(56²) ≈ 8) must not
                            # throw trained weights off in its first steps
                            nn.utils.clip_grad_norm_(params, config.clip_grad_norm)
                        optimizer.step()
                    values = {
                        "loss": float(total.detach()),
                        **{k: float(v.detach()) for k, v in losses.items()},
                    }
                    for k in sums:
                        sums[k] += values.get(k, 0.0)
                    state["step"] += 1
                    state["epoch_step"] = s + 1
                    steps_now += 1
                    bar.advance(values)
                    if on_step is not None and rank == 0:
                        on_step(state["step"], values)
                elapsed = max(clock() - t0, 1e-9)
                val_loss = _validate(
                    model,
                    val_set,
                    device,
                    config.val_images,
                    world,
                    rank,
                    tip_labels,
                    config.keypoint_loss_weight,
                )
                row = {
                    "epoch": epoch + 1,
                    "step": state["step"],
                    **{k: v / max(steps_now, 1) for k, v in sums.items()},
                    "val_loss": val_loss,
                    "lr": optimizer.param_groups[0]["lr"],
                    "images_per_s": steps_now * per_step / elapsed,
                }
                history.append(row)
                state["epoch"], state["epoch_step"] = epoch + 1, 0
                improved, state["best_val_loss"], state["bad_epochs"], stopped_early = early_stopping(
                    val_loss, state["best_val_loss"], state["bad_epochs"], config.patience
                )
                checkpoint(last_path)
                if improved:
                    checkpoint(best_path, resumable=False)
                log.write(row)
                bar.end_epoch(row)
    except KeyboardInterrupt as err:
        checkpoint(last_path)
        raise TrainingInterrupted(
            f"interrupted at step {state['step']}; progress saved in {last_path} (continue with --resume)"
        ) from err
    finally:
        log.close()
    if world > 1:
        torch.distributed.barrier()
    return TrainResult(
        epochs=state["epoch"],
        steps=state["step"],
        best_val_loss=state["best_val_loss"],
        stopped_early=stopped_early,
        last=last_path,
        best=best_path if best_path.exists() else None,
        history=tuple(history),
        model=model,
    )


def _weighted_total(losses: dict[str, torch.Tensor], keypoint_loss_weight: float) -> torch.Tensor:
    """The loss that is minimised: the sum of the terms, the jaw-tip keypoint's times its weight (its
    cross-entropy over a 56 × 56 heatmap is 4–8 against the others' 0.1–0.5, and its gradient through
    the shared layers 4–5 × theirs; docs/model-card.md)."""
    return sum(v * keypoint_loss_weight if k == "loss_keypoint" else v for k, v in losses.items())


@torch.no_grad()
def _validate(
    model: nn.Module,
    val_set: DetectionDataset | None,
    device: torch.device,
    limit: int | None,
    world: int,
    rank: int,
    tip_labels: set[int] | None = None,
    keypoint_loss_weight: float = 1.0,
) -> float:
    """Mean total loss (weighted as in training) over the validation images (each rank its share,
    averaged over ranks)."""
    if val_set is None:
        return math.nan
    model.train()
    _batchnorm_eval(model)
    n = len(val_set) if limit is None else min(limit, len(val_set))
    total, count = 0.0, 0
    for i in range(rank, n, world):
        images, targets = _to(device, *collate([val_set[i]]))
        losses = model(images, _model_targets(targets, images, tip_labels))
        total += float(_weighted_total(losses, keypoint_loss_weight))
        count += 1
    if world > 1:
        t = torch.tensor([total, count], dtype=torch.float64, device=device)
        torch.distributed.all_reduce(t)
        total, count = float(t[0]), int(t[1])
    model.train()
    return total / max(count, 1)


class _Log:
    """metrics.csv (and TensorBoard event files when ``tensorboard`` is installed), rank 0 only."""

    FIELDS = ("epoch", "step", "loss") + LOSS_TERMS + ("val_loss", "lr", "images_per_s")

    def __init__(self, out: Path, enabled: bool, append: bool) -> None:
        self.enabled, self.writer, self.tb = enabled, None, None
        if not enabled:
            return
        out.mkdir(parents=True, exist_ok=True)
        path = out / METRICS_FILE
        new = not (append and path.exists())
        self.file = open(path, "w" if new else "a", newline="", encoding="utf-8")
        self.writer = csv.DictWriter(self.file, fieldnames=self.FIELDS)
        if new:
            self.writer.writeheader()
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:  # tensorboard is optional
            self.tb = None
        else:
            self.tb = SummaryWriter(str(out / "tensorboard"))

    def write(self, row: dict[str, float]) -> None:
        if not self.enabled:
            return
        self.writer.writerow({k: row.get(k, "") for k in self.FIELDS})
        self.file.flush()
        if self.tb is not None:
            for k, v in row.items():
                if k not in ("epoch", "step") and math.isfinite(v):
                    self.tb.add_scalar(k, v, int(row["step"]))

    def close(self) -> None:
        if self.enabled:
            self.file.close()
            if self.tb is not None:
                self.tb.close()


class _Progress:
    """A rich progress bar with the loss terms, on stderr; silent when disabled."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        if enabled:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self.progress = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeRemainingColumn(),
                TextColumn("{task.fields[losses]}"),
                console=Console(stderr=True),
            )
            self.task = None

    def __enter__(self) -> _Progress:
        if self.enabled:
            self.progress.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.enabled:
            self.progress.__exit__(*exc)

    def start_epoch(self, epoch: int, epochs: int, steps: int, done: int) -> None:
        if self.enabled:
            self.task = self.progress.add_task(
                f"epoch {epoch + 1}/{epochs}", total=steps, completed=done, losses=""
            )

    def advance(self, values: dict[str, float]) -> None:
        if self.enabled:
            short = {
                "loss": "loss",
                "loss_classifier": "cls",
                "loss_box_reg": "box",
                "loss_mask": "mask",
                "loss_objectness": "obj",
                "loss_rpn_box_reg": "rpn",
                "loss_keypoint": "tip",
            }
            text = " ".join(f"{short[k]} {v:.3f}" for k, v in values.items() if k in short)
            self.progress.update(self.task, advance=1, losses=text)

    def end_epoch(self, row: dict[str, float]) -> None:
        if self.enabled:
            self.progress.update(
                self.task,
                losses=f"loss {row['loss']:.3f}  val {row['val_loss']:.3f}  {row['images_per_s']:.2f} img/s",
            )
