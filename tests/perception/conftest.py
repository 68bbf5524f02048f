"""Shared fixtures: tiny synthetic datasets and one tiny model trained once per session."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest
import torch
from perception_shapes import tiny_config, write_dataset


@pytest.fixture(scope="session", autouse=True)
def _threads():
    torch.set_num_threads(2)  # the CI machine's cores; more threads only contend


@dataclass(frozen=True)
class TinyRun:
    train_file: Path
    val_file: Path
    out: Path
    result: object
    step_losses: tuple[float, ...]


@pytest.fixture(scope="session")
def shapes_data(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("shapes")
    return write_dataset(root / "train", 6, seed=1), write_dataset(root / "val", 2, seed=2)


@pytest.fixture(scope="session")
def tiny_run(shapes_data, tmp_path_factory) -> TinyRun:
    """16 steps of the tiny model (2 epochs of 8, batch 1) on 6 images, validated on 2: about 10 s on
    two idle cores."""
    from ravencam.perception.annotations import load_annotations
    from ravencam.perception.train import train

    train_file, val_file = shapes_data
    out = tmp_path_factory.mktemp("run")
    losses: list[float] = []
    result = train(
        tiny_config(epochs=2, steps_per_epoch=8, batch_size=1),
        load_annotations(train_file),
        load_annotations(val_file),
        out,
        progress=False,
        on_step=lambda step, values: losses.append(values["loss"]),
    )
    return TinyRun(train_file, val_file, out, result, tuple(losses))
