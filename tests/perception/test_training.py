"""Training really learns, writes resumable checkpoints, survives Ctrl-C and resumes where it stopped."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from perception_shapes import tiny_config

from ravencam.errors import CheckpointError, ConfigError, PerceptionError
from ravencam.perception.annotations import load_annotations
from ravencam.perception.checkpoint import load_checkpoint
from ravencam.perception.train import METRICS_FILE, TrainingInterrupted, early_stopping, train


def read_metrics(run):
    with open(run / METRICS_FILE, newline="") as f:
        return list(csv.DictReader(f))


LOSS_FACTOR = 1.5  # the tiny model's loss falls at least this much in 16 steps (observed: about 1.9)


def test_loss_falls_by_the_stated_factor(tiny_run):
    losses = np.array(tiny_run.step_losses)
    assert len(losses) == 16 and np.all(np.isfinite(losses))
    start, end = losses[:3].mean(), losses[-5:].mean()
    assert start / end >= LOSS_FACTOR, f"loss {start:.3f} → {end:.3f}"


def test_run_folder_holds_checkpoints_and_metrics(tiny_run):
    result = tiny_run.result
    assert result.epochs == 2 and result.steps == 16 and not result.stopped_early
    assert (tiny_run.out / "last.pt").is_file() and result.best == tiny_run.out / "best.pt"
    rows = read_metrics(tiny_run.out)
    assert [int(r["epoch"]) for r in rows] == [1, 2] and [int(r["step"]) for r in rows] == [8, 16]
    assert all(float(r["val_loss"]) > 0 and float(r["images_per_s"]) > 0 for r in rows)
    assert float(rows[0]["loss"]) > float(rows[-1]["loss"])
    ckpt = load_checkpoint(tiny_run.out / "last.pt")
    assert ckpt["train"]["step"] == 16 and ckpt["train"]["epoch"] == 2 and ckpt["arch"] == "mobilenet_v3_fpn"
    best = load_checkpoint(tiny_run.out / "best.pt")
    assert best["train"]["best_val_loss"] == pytest.approx(min(float(r["val_loss"]) for r in rows))
    assert "optimizer" in ckpt["train"] and "optimizer" not in best["train"]  # best.pt: weights to use


def test_ctrl_c_saves_and_resume_continues_the_step_count(shapes_data, tmp_path):
    data = load_annotations(shapes_data[0])
    cfg = tiny_config(epochs=1, steps_per_epoch=2, batch_size=1)

    def interrupt(step, _):
        if step == 1:
            raise KeyboardInterrupt

    with pytest.raises(TrainingInterrupted, match=r"interrupted at step 1; progress saved in .*last.pt"):
        train(cfg, data, None, tmp_path, progress=False, on_step=interrupt)
    ckpt = load_checkpoint(tmp_path / "last.pt")
    assert (ckpt["train"]["step"], ckpt["train"]["epoch"], ckpt["train"]["epoch_step"]) == (1, 0, 1)
    steps = []
    result = train(
        cfg, data, None, tmp_path, resume=True, progress=False, on_step=lambda s, _: steps.append(s)
    )
    assert steps == [2] and (result.steps, result.epochs) == (2, 1)
    more = train(
        tiny_config(lr=123.0),  # ignored: the stored settings continue
        data,
        None,
        tmp_path,
        resume=True,
        resume_epochs=2,
        progress=False,
        on_step=lambda s, _: steps.append(s),
    )
    assert steps == [2, 3, 4] and (more.steps, more.epochs) == (4, 2)
    rows = read_metrics(tmp_path)
    assert [int(r["step"]) for r in rows] == [2, 4]


def test_sigterm_saves_like_ctrl_c(shapes_data, tmp_path):
    import os
    import signal

    data = load_annotations(shapes_data[0])
    cfg = tiny_config(epochs=1, steps_per_epoch=3, batch_size=1)

    def terminate(step, _):
        if step == 2:
            os.kill(os.getpid(), signal.SIGTERM)

    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(TrainingInterrupted, match=r"interrupted at step 2; progress saved"):
        train(cfg, data, None, tmp_path, progress=False, on_step=terminate)
    assert load_checkpoint(tmp_path / "last.pt")["train"]["step"] == 2
    assert signal.getsignal(signal.SIGTERM) is before  # the handler is put back


def test_refusals(shapes_data, tmp_path):
    data = load_annotations(shapes_data[0])
    (tmp_path / "last.pt").write_bytes(b"")
    with pytest.raises(
        CheckpointError, match=r"already holds a run .*last.pt\); use --resume or another --out"
    ):
        train(tiny_config(), data, None, tmp_path, progress=False)
    with pytest.raises(CheckpointError, match=r"empty/last.pt: no such checkpoint file"):
        train(tiny_config(), data, None, tmp_path / "empty", resume=True, progress=False)
    with pytest.raises(ConfigError, match=r"--amp \(mixed precision\) needs a CUDA device"):
        train(tiny_config(amp=True, device="cpu"), data, None, tmp_path / "amp", progress=False)
    with pytest.raises(ConfigError, match=r"--steps-per-epoch = 0 must be ≥ 1"):
        tiny_config(steps_per_epoch=0)


def test_diverging_loss_is_reported(shapes_data, tmp_path):
    data = load_annotations(shapes_data[0])
    with pytest.raises(
        PerceptionError, match=r"the training loss became (nan|inf) at step \d+ .*lower --lr \(now 1e\+06\)"
    ):
        train(
            tiny_config(lr=1e6, steps_per_epoch=8, batch_size=1, epochs=1),
            data,
            None,
            tmp_path,
            progress=False,
        )


def test_early_stopping_rule():
    inf, nan = float("inf"), float("nan")
    assert early_stopping(2.0, inf, 0, 3) == (True, 2.0, 0, False)
    assert early_stopping(2.5, 2.0, 0, 3) == (False, 2.0, 1, False)
    assert early_stopping(2.0, 2.0, 1, 3) == (False, 2.0, 2, False)  # equal is not better
    assert early_stopping(2.1, 2.0, 2, 3) == (False, 2.0, 3, True)  # the third bad epoch in a row stops
    assert early_stopping(1.9, 2.0, 2, 3) == (True, 1.9, 0, False)
    assert early_stopping(9.0, 2.0, 50, 0) == (False, 2.0, 51, False)  # patience 0: never stop
    improved, best, bad, stop = early_stopping(nan, inf, 0, 3)
    assert (improved, best, bad, stop) == (True, inf, 0, False)  # no validation data


def test_the_keypoint_loss_weight_scales_its_term_and_keeps_the_graph():
    import torch

    from ravencam.perception.train import _weighted_total

    a = torch.tensor(2.0, requires_grad=True)
    b = torch.tensor(3.0, requires_grad=True)
    total = _weighted_total({"loss_classifier": a * 1.0, "loss_keypoint": b * 1.0}, 0.2)
    assert total.requires_grad and float(total.detach()) == pytest.approx(2.6)
    total.backward()
    assert float(a.grad) == 1.0 and float(b.grad) == pytest.approx(0.2)
    with pytest.raises(ConfigError, match=r"--keypoint-loss-weight = 0.0 must lie in \(0, 100\]"):
        tiny_config(keypoint_loss_weight=0.0)
