"""``ravencam train`` and ``ravencam evaluate perception`` in-process, including their error paths."""

from __future__ import annotations

import json
import shutil

import pytest
from typer.testing import CliRunner

from ravencam.cli import app

runner = CliRunner()
TINY = [
    "--arch",
    "mobilenet_v3_fpn",
    "--init",
    "none",
    "--train-layers",
    "all",
    "--min-size",
    "120",
    "--max-size",
    "160",
    "--rois-per-image",
    "32",
    "--proposals",
    "64",
    "--no-progress",
]


def test_train_then_evaluate(shapes_data, tmp_path):
    train_file, val_file = shapes_data
    out = tmp_path / "run"
    res = runner.invoke(
        app,
        [
            "train",
            str(train_file.parent),
            "--val",
            str(val_file),
            "--out",
            str(out),
            "--epochs",
            "1",
            "--steps-per-epoch",
            "2",
            *TINY,
        ],
    )
    assert res.exit_code == 0, res.output
    assert "trained 1 epochs, 2 steps, best val loss" in res.output and str(out / "best.pt") in res.output
    resumed = ["train", str(train_file), "--out", str(out), "--resume", "--no-progress"]
    res = runner.invoke(app, resumed)  # nothing left to do: the run's own 1 epoch is done
    assert res.exit_code == 0 and "trained 1 epochs, 2 steps" in res.output, res.output
    res = runner.invoke(app, [*resumed, "--epochs", "2"])
    assert res.exit_code == 0 and "trained 2 epochs, 4 steps" in res.output, res.output
    png = tmp_path / "pred.png"
    res = runner.invoke(
        app,
        [
            "evaluate",
            "perception",
            str(val_file),
            "--weights",
            str(out / "best.pt"),
            "--json",
            "--png",
            str(png),
            "--score-thresh",
            "0.0",
        ],
    )
    assert res.exit_code == 0, res.output
    summary = json.loads(res.output)
    assert summary["images"] == 2 and set(summary["per_group"]) == {"grasper", "block"}
    assert summary["per_class"]["left_grasper"]["total"] == 2  # one per image
    assert set(summary["coco"]) == {"bbox_AP", "bbox_AP50", "segm_AP", "segm_AP50"}
    assert len(summary["confusion"]["rows_true_cols_predicted"]) == 5
    assert png.stat().st_size > 1000


def test_evaluate_table(tiny_run):
    res = runner.invoke(
        app,
        [
            "evaluate",
            "perception",
            str(tiny_run.val_file),
            "-w",
            str(tiny_run.out / "best.pt"),
            "--proposals",
            "50",
        ],
    )
    assert res.exit_code == 0, res.output
    for text in (
        "Left Grasper",
        "graspers",
        "blocks",
        "centre RMS error, horizontal (px)",
        "COCO segm AP",
        "Confusion (rows: true class",
    ):
        assert text in res.output


@pytest.mark.parametrize(
    "args, message",
    [
        (
            ["train", "{tmp}/nowhere", "--out", "{tmp}/r"],
            "nowhere: no such annotation file or dataset folder",
        ),
        (
            ["train", "{data}", "--out", "{tmp}/r", "--train-layers", "some"],
            "--train-layers 'some': use heads, all, tip or a number of backbone stages",
        ),
        (
            ["train", "{data}", "--out", "{tmp}/r", "--keypoint-loss-weight", "0"],
            "--keypoint-loss-weight = 0.0 must lie in (0, 100]",
        ),
        (
            ["train", "{data}", "--out", "{tmp}/r", "--train-layers", "tip", "--init", "none"],
            "--train-layers tip: the model has no jaw-tip keypoint branch; add --tip-keypoint",
        ),
        (
            ["train", "{data}", "--out", "{tmp}/r", "--arch", "vgg16", "--init", "none"],
            "unknown architecture 'vgg16'; known: resnet50_fpn, resnet50_fpn_v2, mobilenet_v3_fpn",
        ),
        (
            ["train", "{data}", "--out", "{tmp}/r", "--init", "coco"],
            "COCO weights for resnet50_fpn are not on this machine: torchvision's file maskrcnn_resnet50_fpn_coco-bf2d0c1e.pth",
        ),
        (
            ["train", "{data}", "--out", "{tmp}/r", "--amp", "--device", "cpu", "--init", "none"],
            "--amp (mixed precision) needs a CUDA device",
        ),
        (
            ["train", "{data}", "--out", "{tmp}/r", "--device", "cuda:3", "--init", "none"],
            "--device cuda:3: no CUDA device is available here",
        ),
        (["train", "{data}", "--out", "{tmp}/r", "--epochs", "0"], "--epochs = 0 must be ≥ 1"),
        (
            ["train", "{data}", "--out", "{tmp}/r", "--lr-schedule", "step"],
            "--lr-schedule 'step': use constant or cosine",
        ),
        (
            [
                "train",
                "{data}",
                "--out",
                "{tmp}/r",
                "--arch",
                "resnet50_fpn_v2",
                "--init",
                "none",
                "--box-head-size",
                "256",
            ],
            "box_head_size: resnet50_fpn_v2 has a convolutional box head of fixed width",
        ),
        (["export", "{tmp}/none.pt", "{tmp}/out.pt"], "none.pt: no such checkpoint file"),
        (["export", "{data}", "{tmp}/out.pt", "--provenance", "{tmp}/none.json"], "cannot read --provenance"),
        (["evaluate", "perception", "{data}", "-w", "{data}"], "not a weights-only torch checkpoint"),
    ],
)
def test_errors_are_one_line(args, message, shapes_data, tmp_path, monkeypatch):
    import torch

    if "cuda:3" in args and torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch-home"))
    data = shapes_data[0]
    args = [a.format(tmp=tmp_path, data=data) for a in args]
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    assert message in res.output and "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1


def test_existing_run_and_skip_bad(shapes_data, tmp_path, tiny_run):
    res = runner.invoke(app, ["train", str(shapes_data[0]), "--out", str(tiny_run.out), *TINY])
    assert res.exit_code == 2 and "already holds a run" in res.output and "use --resume" in res.output
    data = tmp_path / "data"
    shutil.copytree(shapes_data[1].parent, data)
    coco = json.loads((data / "coco.json").read_text())
    coco["images"][0]["file_name"] = "images/missing.png"
    (data / "coco.json").write_text(json.dumps(coco))
    res = runner.invoke(
        app, ["evaluate", "perception", str(data), "-w", str(tiny_run.out / "best.pt"), "--json"]
    )
    assert res.exit_code == 2 and "image 'images/missing.png': image file" in res.output
    res = runner.invoke(
        app,
        ["evaluate", "perception", str(data), "-w", str(tiny_run.out / "best.pt"), "--json", "--skip-bad"],
    )
    assert res.exit_code == 0, res.output
    assert "warning: skipped:" in res.output and "missing.png" in res.output


def test_evaluate_tips_from_masks_or_refused(shapes_data, tiny_run):
    w = str(tiny_run.out / "best.pt")
    res = runner.invoke(app, ["evaluate", "perception", str(shapes_data[1]), "-w", w, "--tips", "sideways"])
    assert res.exit_code == 2 and "tips = 'sideways': use auto, keypoint or mask" in res.output
    res = runner.invoke(app, ["evaluate", "perception", str(shapes_data[1]), "-w", w, "--tips", "keypoint"])
    assert res.exit_code == 2 and "this model has no jaw-tip keypoint branch" in res.output
    res = runner.invoke(
        app, ["evaluate", "perception", str(shapes_data[1]), "-w", w, "--tips", "mask", "--json"]
    )
    assert res.exit_code == 0, res.output


@pytest.mark.parametrize(
    "out, message",
    [
        ("{tmp}/" + "r" * 300, "cannot write the run folder '"),
        ("/proc/ravencam-run", "cannot write the run folder '/proc/ravencam-run': "),
    ],
)
def test_train_out_that_cannot_be_written_is_one_line(out, message, shapes_data, tmp_path):
    out = out.format(tmp=tmp_path)
    res = runner.invoke(app, ["train", str(shapes_data[0]), "--out", out, *TINY, "--epochs", "1"])
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: " + message), res.output
    assert "Traceback" not in res.output and "Errno" not in res.output
    if "r" * 300 in out:
        assert "its name is 300 bytes long, more than the 255 the file system allows" in lines[0]
