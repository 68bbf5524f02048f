"""``ravencam synth`` in-process: it writes, previews, and turns each bad input into one clear line."""

import json

import cv2
import pytest
from typer.testing import CliRunner

from ravencam.cli import app

SMALL_TOML = "[camera]\nwidth = 320\nheight = 180\nfx = 175.0\nfy = 175.0\ncx = 160.0\ncy = 90.0\n"


@pytest.fixture
def small_config(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(SMALL_TOML)
    return path


def run(*args):
    return CliRunner().invoke(app, ["synth", *map(str, args)])


def test_synth_writes_a_dataset_and_a_preview(tmp_path, small_config):
    out, preview = tmp_path / "ds", tmp_path / "look" / "preview.png"
    result = run(
        out, "--pairs", 2, "--seed", 4, "--config", small_config, "--preview", preview, "--no-progress"
    )
    assert result.exit_code == 0, result.output
    assert "wrote 2 pairs" in result.output
    coco = json.loads((out / "coco.json").read_text())
    assert len(coco["images"]) == 4 and coco["images"][0]["width"] == 320
    sheet = cv2.imread(str(preview))
    assert sheet is not None and sheet.shape[1] == 1280 and sheet.shape[0] == 2 * 360


def test_preview_alone(tmp_path, small_config):
    preview = tmp_path / "p.png"
    result = run("--preview", preview, "--preview-pairs", 1, "--config", small_config)
    assert result.exit_code == 0, result.output
    assert cv2.imread(str(preview)).shape == (360, 1280, 3)


@pytest.mark.parametrize("pairs", [0, -3])
def test_non_positive_pairs_fail(tmp_path, pairs):
    result = run(tmp_path / "ds", "--pairs", pairs)
    assert result.exit_code == 2
    assert f"error: --pairs must be ≥ 1, got {pairs}" in result.output
    assert not (tmp_path / "ds").exists()


def test_an_unwritable_output_fails_with_its_path(tmp_path, small_config):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    result = run(blocker / "ds", "--pairs", 1, "--config", small_config, "--no-progress")
    assert result.exit_code == 2
    assert (
        f"error: cannot write the dataset folder '{blocker / 'ds'}': a part of its path is not a folder"
        in (result.output)
    )


def test_unknown_config_keys_fail_with_the_key(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("blocks = [1, 2]\npegs = 3\n")
    result = run(tmp_path / "ds", "--pairs", 1, "--config", path)
    assert result.exit_code == 2
    assert "unknown key 'pegs'" in result.output and str(path) in result.output
    assert len(result.output.strip().splitlines()) == 1


def test_nothing_to_do_is_an_error():
    result = run("--pairs", 3)
    assert result.exit_code == 2 and "give an output folder OUT, --preview OUT.png, or both" in result.output


def test_a_negative_seed_fails(tmp_path):
    result = run(tmp_path / "ds", "--pairs", 1, "--seed", -4)
    assert result.exit_code == 2 and "error: seed must be ≥ 0, got -4" in result.output


def test_an_unwritable_preview_fails_with_its_path(tmp_path, small_config):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    result = run("--preview", blocker / "p.png", "--preview-pairs", 1, "--config", small_config)
    assert result.exit_code == 2
    assert f"error: cannot write the preview '{blocker / 'p.png'}': a part of its path is not a folder" in (
        result.output
    )
