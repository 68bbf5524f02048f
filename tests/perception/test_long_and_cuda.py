"""Long training (slow) and the CUDA-only paths (mixed precision; skipped where no CUDA device is)."""

from __future__ import annotations

import pytest
import torch
from perception_shapes import tiny_config, write_dataset

from ravencam.perception.annotations import load_annotations
from ravencam.perception.detector import Detector
from ravencam.perception.evaluate import evaluate_detector
from ravencam.perception.train import train


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_tiny_model_learns_laterality_from_flips_that_swap_labels(tmp_path):
    """600 steps from random weights on 24 images, flips swapping left and right: on 8 unseen images
    the graspers are found (paper's accuracy ≥ 80 % as a group and ≥ 75 % each; the paper had 80.77 %
    for graspers as a group) and told apart: at most one left/right swap, where the paper swapped them
    consistently. (Blocks need far more steps from random weights; they are not asserted here.)"""
    train_file = write_dataset(tmp_path / "train", 24, seed=11, block_px=(18, 28))
    val_file = write_dataset(tmp_path / "val", 8, seed=12, block_px=(18, 28))
    cfg = tiny_config(epochs=20, steps_per_epoch=30, batch_size=2, augment=True, patience=0)
    result = train(
        cfg, load_annotations(train_file), load_annotations(val_file), tmp_path / "run", progress=False
    )
    detector = Detector.from_checkpoint(result.best, device="cpu")
    summary = evaluate_detector(detector, load_annotations(val_file)).report.summary()
    assert summary["per_group"]["grasper"]["accuracy"] >= 0.8, summary  # observed: 15 of 16
    assert min(summary["per_class"][c]["accuracy"] for c in ("left_grasper", "right_grasper")) >= 0.75
    confusion = summary["confusion"]["rows_true_cols_predicted"]
    assert confusion[0][1] + confusion[1][0] <= 1, confusion  # left/right swaps
    assert result.history[-1]["loss"] < 0.75 * result.history[0]["loss"]


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_mixed_precision_training_on_cuda(shapes_data, tmp_path):  # CUDA only
    cfg = tiny_config(epochs=1, steps_per_epoch=2, batch_size=2, amp=True, device="cuda")
    result = train(
        cfg, load_annotations(shapes_data[0]), load_annotations(shapes_data[1]), tmp_path, progress=False
    )
    assert result.steps == 2 and result.history[0]["val_loss"] > 0
    detector = Detector.from_checkpoint(result.last, device="cuda", score_thresh=0.0)
    assert detector.device.type == "cuda"
